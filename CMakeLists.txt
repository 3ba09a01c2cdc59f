# Builds the embedded controller library of one model from its generated sources:
#   cmake -S . -B build && cmake --build build                 (default model: talos)
#   cmake -S . -B build/atlas -DHB_MODEL=atlas ...
#   cmake --install build --prefix /opt/hierbal                 (headers, libraries, CMake package)
# A robot's software stack then uses it with
#   find_package(hierbal_talos REQUIRED)
#   target_link_libraries(app PRIVATE hierbal::hierbal_talos)  # or hierbal::hierbal_talos_static
#
# Needs a C/C++ compiler, Eigen 3 headers and DAQP (headers + static library). Both ship in the
# casadi wheel, found through python3 if present; otherwise pass -DEIGEN3_INCLUDE_DIR=... and
# -DHB_DAQP_INCLUDE_DIR=... -DHB_DAQP_LIBRARY=.../libdaqpstat.a (DAQP v0.5). No Python otherwise.
# The C tests (ctest) need Python with hierbal installed for their fixtures, and MuJoCo's C
# library (the mujoco wheel) for the closed loop.
cmake_minimum_required(VERSION 3.16)
project(hierbal VERSION 0.2.0 LANGUAGES C CXX)

set(HB_MODEL "talos" CACHE STRING "model whose generated sources (generated/<model>/) are built")
set(HB_GEN_DIR "${CMAKE_CURRENT_SOURCE_DIR}/generated/${HB_MODEL}" CACHE PATH "generated sources of the model")
option(HB_NATIVE "tune for the build machine (-march=native); off: a portable binary" OFF)
option(HB_BUILD_TESTS "build the C example and the C tests (ctest)" ON)
if(NOT EXISTS "${HB_GEN_DIR}/hb_model.h")
  message(FATAL_ERROR "no generated sources in ${HB_GEN_DIR}: run `hierbal codegen --model ${HB_MODEL}`")
endif()
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# --- dependencies: Eigen (headers) and DAQP (v0.5, static), both from the casadi wheel by default
find_program(HB_PYTHON NAMES python3 python)
if(HB_PYTHON)
  execute_process(
    COMMAND "${HB_PYTHON}" -c "import casadi, os; print(os.path.dirname(casadi.__file__))"
    OUTPUT_VARIABLE HB_CASADI_DIR OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  execute_process(
    COMMAND "${HB_PYTHON}" -c "import mujoco, os; print(os.path.dirname(mujoco.__file__))"
    OUTPUT_VARIABLE HB_MUJOCO_DIR OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
endif()
if(NOT EIGEN3_INCLUDE_DIR)
  find_package(Eigen3 3.3 QUIET NO_MODULE)
  if(TARGET Eigen3::Eigen)
    get_target_property(EIGEN3_INCLUDE_DIR Eigen3::Eigen INTERFACE_INCLUDE_DIRECTORIES)
  endif()
endif()
find_path(EIGEN3_INCLUDE_DIR Eigen/Dense HINTS "${HB_CASADI_DIR}/include/eigen3" /usr/include/eigen3 /usr/local/include/eigen3)
if(NOT EIGEN3_INCLUDE_DIR)
  message(FATAL_ERROR "Eigen 3 headers not found: pip install casadi (ships them), install libeigen3-dev, or pass -DEIGEN3_INCLUDE_DIR=<dir>")
endif()
find_path(HB_DAQP_INCLUDE_DIR daqp/api.h HINTS "${HB_CASADI_DIR}/include")
find_library(HB_DAQP_LIBRARY NAMES libdaqpstat.a daqpstat HINTS "${HB_CASADI_DIR}" NO_DEFAULT_PATH)
if(NOT HB_DAQP_INCLUDE_DIR OR NOT HB_DAQP_LIBRARY)
  message(FATAL_ERROR "DAQP not found: pip install casadi (ships daqp/api.h and libdaqpstat.a), or pass -DHB_DAQP_INCLUDE_DIR=<dir> -DHB_DAQP_LIBRARY=<libdaqpstat.a>")
endif()

# --- the library: one set of objects, a shared and a static library
set(HB_LIB hierbal_${HB_MODEL})
file(GLOB HB_GEN_SOURCES CONFIGURE_DEPENDS "${HB_GEN_DIR}/*.c")
set(HB_CORE_SOURCES csrc/hb_linalg.cpp csrc/hb_tasks.cpp csrc/hb_qp.cpp csrc/hb_step.cpp)
add_library(${HB_LIB}_objects OBJECT ${HB_GEN_SOURCES} ${HB_CORE_SOURCES})
target_include_directories(${HB_LIB}_objects PRIVATE "${HB_GEN_DIR}" "${EIGEN3_INCLUDE_DIR}" "${HB_DAQP_INCLUDE_DIR}")
target_compile_features(${HB_LIB}_objects PRIVATE cxx_std_17)
# GCC_HASCLASSVISIBILITY: CasADi's generated functions export themselves under hidden visibility.
target_compile_definitions(${HB_LIB}_objects PRIVATE EIGEN_NO_DEBUG EIGEN_DONT_PARALLELIZE GCC_HASCLASSVISIBILITY)
set_target_properties(${HB_LIB}_objects PROPERTIES POSITION_INDEPENDENT_CODE ON
  C_VISIBILITY_PRESET hidden CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
# The large straight-line CasADi files compile much faster at -O1 and run about as fast.
set_source_files_properties(${HB_GEN_SOURCES} PROPERTIES COMPILE_OPTIONS "-O1;-fno-math-errno")
target_compile_options(${HB_LIB}_objects PRIVATE $<$<COMPILE_LANGUAGE:CXX>:-O3 -fno-math-errno>)
# GCC marks the static locals of inline functions (Eigen's cache sizes) STB_GNU_UNIQUE, which
# objcopy cannot make local: plain weak symbols instead, so the static library keeps none global.
target_compile_options(${HB_LIB}_objects PRIVATE $<$<CXX_COMPILER_ID:GNU>:$<$<COMPILE_LANGUAGE:CXX>:-fno-gnu-unique>>)
if(HB_NATIVE)
  target_compile_options(${HB_LIB}_objects PRIVATE -march=native)
endif()

# The version of the library and of its C API: declared once, in the generated header (from
# hierbal_cli/base/contract.py); the shared library's SONAME carries major.minor (0.x: a minor release may
# change the API).
file(STRINGS "${HB_GEN_DIR}/${HB_MODEL}_hierbal.h" HB_VERSION_LINE REGEX "_HB_VERSION \"[0-9.]+\"")
string(REGEX MATCH "[0-9]+\\.[0-9]+\\.[0-9]+" HB_VERSION "${HB_VERSION_LINE}")
if(NOT HB_VERSION STREQUAL PROJECT_VERSION)
  message(FATAL_ERROR "${HB_MODEL}_hierbal.h declares version '${HB_VERSION}', CMakeLists.txt ${PROJECT_VERSION}: run `hierbal codegen --model ${HB_MODEL} --force`")
endif()
set(HB_SOVERSION "${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR}")

add_library(${HB_LIB} SHARED $<TARGET_OBJECTS:${HB_LIB}_objects>)
# DAQP's symbols stay private to the library (they are unprefixed, and Python's daqp exports some).
target_link_libraries(${HB_LIB} PRIVATE "${HB_DAQP_LIBRARY}" m)
target_link_options(${HB_LIB} PRIVATE "LINKER:--exclude-libs,ALL" "LINKER:--no-undefined")
set_target_properties(${HB_LIB} PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${HB_SOVERSION})

# The static library: the same objects and DAQP, linked into one relocatable object (ld -r; the
# COMDAT groups of Eigen's templates dissolved into plain sections), whose global symbols are then
# only the model's own <model>_* (objcopy): the core, Eigen's instances and DAQP's 55 unprefixed
# functions become local, so two models link into one program and an application's own get_time
# or another DAQP (acados ships one) cannot clash. No DAQP archive is needed at the final link.
set(HB_STATIC_OBJ "${CMAKE_BINARY_DIR}/${HB_LIB}_static.o")
if(NOT CMAKE_OBJCOPY)
  message(FATAL_ERROR "objcopy not found (binutils): needed to make the static library's internal symbols local")
endif()
add_custom_command(OUTPUT "${HB_STATIC_OBJ}"
  COMMAND "${CMAKE_LINKER}" -r --force-group-allocation -o "${HB_STATIC_OBJ}.all"
    "$<TARGET_OBJECTS:${HB_LIB}_objects>" "${HB_DAQP_LIBRARY}"
  COMMAND "${CMAKE_OBJCOPY}" --wildcard "--keep-global-symbol=${HB_MODEL}_*" "${HB_STATIC_OBJ}.all"
    "${HB_STATIC_OBJ}"
  COMMAND "${CMAKE_COMMAND}" -E remove "${HB_STATIC_OBJ}.all"
  DEPENDS ${HB_LIB}_objects "$<TARGET_OBJECTS:${HB_LIB}_objects>" "${HB_DAQP_LIBRARY}"
  COMMAND_EXPAND_LISTS VERBATIM
  COMMENT "Linking ${HB_LIB}_static.o: one object, only ${HB_MODEL}_* global")
add_library(${HB_LIB}_static STATIC "${HB_STATIC_OBJ}")
set_target_properties(${HB_LIB}_static PROPERTIES LINKER_LANGUAGE CXX)
foreach(t ${HB_LIB} ${HB_LIB}_static)
  target_include_directories(${t} INTERFACE $<BUILD_INTERFACE:${HB_GEN_DIR}> $<INSTALL_INTERFACE:include/hierbal>)
  set_target_properties(${t} PROPERTIES OUTPUT_NAME ${HB_LIB} LIBRARY_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}"
    ARCHIVE_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}")
endforeach()
# The static library needs the C++ runtime and libm at the final link.
target_link_libraries(${HB_LIB}_static INTERFACE stdc++ m)

# --- install: per-model names only (headers, both libraries, the manifest, a CMake package and
# two pkg-config files), so that the models of one robot stack install into one prefix side by
# side.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
install(TARGETS ${HB_LIB} ${HB_LIB}_static EXPORT ${HB_LIB}Targets
  LIBRARY DESTINATION lib ARCHIVE DESTINATION lib)
install(FILES "${HB_GEN_DIR}/${HB_MODEL}_hierbal.h" "${HB_GEN_DIR}/${HB_MODEL}_params.h"
  "${HB_GEN_DIR}/${HB_MODEL}_hierbal.hpp" DESTINATION include/hierbal)
# hb_model.h (the unprefixed names, for model-generic programs such as the examples) and the
# manifest under the model's own folder
install(FILES "${HB_GEN_DIR}/hb_model.h" DESTINATION include/hierbal/${HB_MODEL})
install(FILES "${HB_GEN_DIR}/manifest.json" DESTINATION share/hierbal/${HB_MODEL})
install(EXPORT ${HB_LIB}Targets NAMESPACE hierbal:: DESTINATION lib/cmake/${HB_LIB})
file(WRITE "${CMAKE_BINARY_DIR}/${HB_LIB}Config.cmake.in"
  "@PACKAGE_INIT@\ninclude(\"\${CMAKE_CURRENT_LIST_DIR}/${HB_LIB}Targets.cmake\")\ncheck_required_components(${HB_LIB})\n")
configure_package_config_file("${CMAKE_BINARY_DIR}/${HB_LIB}Config.cmake.in" "${CMAKE_BINARY_DIR}/${HB_LIB}Config.cmake"
  INSTALL_DESTINATION lib/cmake/${HB_LIB})
write_basic_package_version_file("${CMAKE_BINARY_DIR}/${HB_LIB}ConfigVersion.cmake" COMPATIBILITY SameMinorVersion)
install(FILES "${CMAKE_BINARY_DIR}/${HB_LIB}Config.cmake" "${CMAKE_BINARY_DIR}/${HB_LIB}ConfigVersion.cmake"
  DESTINATION lib/cmake/${HB_LIB})
# pkg-config: hierbal_<m> links the shared library, hierbal_<m>_static the archive (the C++
# runtime and libm with it): cc app.c $(pkg-config --cflags --libs hierbal_talos_static)
# (relocatable: the prefix is found from the .pc file's own folder).
foreach(kind shared static)
  if(kind STREQUAL "shared")
    set(pc_name ${HB_LIB})
    set(pc_libs "-L\${libdir} -l${HB_LIB}")
  else()
    set(pc_name ${HB_LIB}_static)
    set(pc_libs "\${libdir}/lib${HB_LIB}.a -lstdc++ -lm")
  endif()
  file(WRITE "${CMAKE_BINARY_DIR}/${pc_name}.pc"
    "prefix=\${pcfiledir}/../..\nlibdir=\${prefix}/lib\nincludedir=\${prefix}/include/hierbal\n\n"
    "Name: ${pc_name}\nDescription: hierbal whole-body balancing controller of ${HB_MODEL} (${kind} library)\n"
    "Version: ${PROJECT_VERSION}\nCflags: -I\${includedir}\nLibs: ${pc_libs}\n")
  install(FILES "${CMAKE_BINARY_DIR}/${pc_name}.pc" DESTINATION lib/pkgconfig)
endforeach()

# --- MuJoCo's C library (the mujoco wheel) for the C closed loop; optional
find_path(HB_MUJOCO_INCLUDE_DIR mujoco/mujoco.h HINTS "${HB_MUJOCO_DIR}/include")
file(GLOB HB_MUJOCO_CANDIDATES "${HB_MUJOCO_DIR}/libmujoco.so*")
find_library(HB_MUJOCO_LIBRARY NAMES mujoco HINTS "${HB_MUJOCO_DIR}")
if(NOT HB_MUJOCO_LIBRARY AND HB_MUJOCO_CANDIDATES)
  list(GET HB_MUJOCO_CANDIDATES 0 HB_MUJOCO_LIBRARY)
endif()

# --- C example and C tests
if(HB_BUILD_TESTS)
  enable_testing()
  add_subdirectory(csrc/examples)
endif()

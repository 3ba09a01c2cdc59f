# The C example and the C tests of the generated library (ctest). The programs include only the
# generated headers and link only the library. The fixtures of the replay and timing tests are
# written by the Python reference controller (tests/c/fixtures.py), so those tests need the
# Python of a hierbal install (HB_PYTHON).
add_executable(hb_example hb_example.c)
target_link_libraries(hb_example PRIVATE ${HB_LIB} m)
add_test(NAME example COMMAND hb_example)
add_executable(hb_hostile hb_hostile.c)
target_link_libraries(hb_hostile PRIVATE ${HB_LIB} m ${CMAKE_DL_LIBS})  # dlsym: the wrappers by name
add_test(NAME hostile_calls COMMAND hb_hostile)

# the C++ wrapper (<model>_hierbal.hpp), strict C++17, against the C API
add_executable(hb_example_cpp hb_example.cpp)
target_compile_definitions(hb_example_cpp PRIVATE HB_MODEL_ID=${HB_MODEL})
target_include_directories(hb_example_cpp PRIVATE "${EIGEN3_INCLUDE_DIR}")
target_compile_features(hb_example_cpp PRIVATE cxx_std_17)
set_target_properties(hb_example_cpp PROPERTIES CXX_EXTENSIONS OFF)
target_compile_options(hb_example_cpp PRIVATE -Wall -Wextra -Werror -pedantic)
target_link_libraries(hb_example_cpp PRIVATE ${HB_LIB})
add_test(NAME cpp_wrapper COMMAND hb_example_cpp)
# the watchdog: held steps, then the safe output (pure joint damping), its end and its range
add_executable(hb_watchdog hb_watchdog.c)
target_link_libraries(hb_watchdog PRIVATE ${HB_LIB} m)
add_test(NAME watchdog COMMAND hb_watchdog)
# an application with its own get_time and add_constraint (names of DAQP's) links the static library
add_executable(hb_symbol_clash hb_symbol_clash.c)
target_link_libraries(hb_symbol_clash PRIVATE ${HB_LIB}_static m)
add_test(NAME static_symbol_clash COMMAND hb_symbol_clash)
# nm: only <model>_* global symbols in the shared and the static library
add_test(NAME exported_symbols COMMAND "${CMAKE_COMMAND}" -DHB_NM=${CMAKE_NM} -DHB_MODEL=${HB_MODEL}
  "-DHB_LIBS=$<TARGET_FILE:${HB_LIB}>;$<TARGET_FILE:${HB_LIB}_static>" -P "${CMAKE_CURRENT_SOURCE_DIR}/exported_symbols.cmake")

add_executable(hb_replay hb_replay.c)
target_link_libraries(hb_replay PRIVATE ${HB_LIB} m)
add_executable(hb_bench hb_bench.c)
target_link_libraries(hb_bench PRIVATE ${HB_LIB} m)

set(HB_FIXTURES "${CMAKE_SOURCE_DIR}/tests/c/fixtures.py")
add_test(NAME fixture_replay COMMAND "${HB_PYTHON}" "${HB_FIXTURES}" replay "${CMAKE_BINARY_DIR}/replay.bin"
  --model "${HB_MODEL}")
add_test(NAME fixture_states COMMAND "${HB_PYTHON}" "${HB_FIXTURES}" states "${CMAKE_BINARY_DIR}/states.bin"
  --model "${HB_MODEL}")
set_tests_properties(fixture_replay PROPERTIES FIXTURES_SETUP replay)
set_tests_properties(fixture_states PROPERTIES FIXTURES_SETUP states)
# tau, F_bal, s and the status of every replayed step against the Python DAQP path
add_test(NAME replay COMMAND hb_replay "${CMAKE_BINARY_DIR}/replay.bin")
set_tests_properties(replay PROPERTIES FIXTURES_REQUIRED replay)
# no heap allocation in 10,000 steps of each variant (hb_bench exits 1 otherwise)
foreach(variant 0 1 2)
  add_test(NAME no_allocation_variant_${variant} COMMAND hb_bench "${CMAKE_BINARY_DIR}/states.bin" 10000 ${variant})
  set_tests_properties(no_allocation_variant_${variant} PROPERTIES FIXTURES_REQUIRED states)
endforeach()

# cmake --install, then a separate project finds the package and links the shared and the static
# library
add_test(NAME install_find_package COMMAND "${CMAKE_COMMAND}" -DHB_BUILD=${CMAKE_BINARY_DIR}
  -DHB_SOURCE=${CMAKE_SOURCE_DIR} -DHB_MODEL=${HB_MODEL} -P "${CMAKE_CURRENT_SOURCE_DIR}/install_test.cmake")

# The closed loop in C on MuJoCo's C API (com-step and hand-load, each against the Python run)
if(HB_MUJOCO_INCLUDE_DIR AND HB_MUJOCO_LIBRARY)
  add_executable(hb_mujoco_loop hb_mujoco_loop.c)
  target_include_directories(hb_mujoco_loop PRIVATE "${HB_MUJOCO_INCLUDE_DIR}")
  target_link_libraries(hb_mujoco_loop PRIVATE ${HB_LIB} "${HB_MUJOCO_LIBRARY}" m)
  get_filename_component(HB_MUJOCO_LIBDIR "${HB_MUJOCO_LIBRARY}" DIRECTORY)
  set_target_properties(hb_mujoco_loop PROPERTIES BUILD_RPATH "${HB_MUJOCO_LIBDIR};${CMAKE_BINARY_DIR}")
  foreach(exp com-step hand-load)
    add_test(NAME fixture_mujoco_${exp} COMMAND "${HB_PYTHON}" "${HB_FIXTURES}" mujoco "${CMAKE_BINARY_DIR}/${exp}"
      --experiment ${exp} --model "${HB_MODEL}")
    set_tests_properties(fixture_mujoco_${exp} PROPERTIES FIXTURES_SETUP mujoco_${exp})
    add_test(NAME mujoco_closed_loop_${exp} COMMAND hb_mujoco_loop "${CMAKE_BINARY_DIR}/${exp}.mjb"
      "${CMAKE_BINARY_DIR}/${exp}.bin" 0.01)
    set_tests_properties(mujoco_closed_loop_${exp} PROPERTIES FIXTURES_REQUIRED mujoco_${exp})
  endforeach()
else()
  message(STATUS "MuJoCo's C library not found (pip install mujoco): the C closed-loop tests are not built")
endif()

# Two models: another shipped model's library is built from its committed sources (kept between
# runs), both are installed into one prefix and linked into one program, static and shared, with
# find_package and with pkg-config (two_models_test.cmake).
file(GLOB HB_OTHER_MODELS RELATIVE "${CMAKE_SOURCE_DIR}/generated" "${CMAKE_SOURCE_DIR}/generated/*")
list(REMOVE_ITEM HB_OTHER_MODELS ${HB_MODEL})
find_program(HB_PKG_CONFIG NAMES pkg-config pkgconf)
if(HB_OTHER_MODELS AND HB_PKG_CONFIG)
  list(SORT HB_OTHER_MODELS)
  list(GET HB_OTHER_MODELS 0 HB_OTHER)
  # the dependencies and compilers of this build, for the other model's (read by the test)
  file(WRITE "${CMAKE_BINARY_DIR}/two_models_args.cmake"
    "set(HB_CACHE_ARGS [[-DEIGEN3_INCLUDE_DIR=${EIGEN3_INCLUDE_DIR}]] [[-DHB_DAQP_INCLUDE_DIR=${HB_DAQP_INCLUDE_DIR}]]\n"
    "  [[-DHB_DAQP_LIBRARY=${HB_DAQP_LIBRARY}]] [[-DHB_PYTHON=${HB_PYTHON}]] [[-DHB_NATIVE=${HB_NATIVE}]]\n"
    "  [[-DCMAKE_C_COMPILER=${CMAKE_C_COMPILER}]] [[-DCMAKE_CXX_COMPILER=${CMAKE_CXX_COMPILER}]])\n")
  add_test(NAME two_models COMMAND "${CMAKE_COMMAND}" -DHB_BUILD=${CMAKE_BINARY_DIR} -DHB_SOURCE=${CMAKE_SOURCE_DIR}
    -DHB_MODEL=${HB_MODEL} -DHB_OTHER=${HB_OTHER} -DHB_CC=${CMAKE_C_COMPILER} -DHB_PKG_CONFIG=${HB_PKG_CONFIG}
    -P "${CMAKE_CURRENT_SOURCE_DIR}/two_models_test.cmake")
  set_tests_properties(two_models PROPERTIES TIMEOUT 1200)
endif()

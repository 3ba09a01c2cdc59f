# A robot software stack's own project: finds the installed library with find_package and builds
# the example against the shared and the static library (the install test of ctest).
cmake_minimum_required(VERSION 3.16)
project(hierbal_consumer LANGUAGES C CXX)
set(HB_MODEL "talos" CACHE STRING "model")
find_package(hierbal_${HB_MODEL} REQUIRED)
# hb_example.c is model-generic through hb_model.h, installed under include/hierbal/<model>/
get_target_property(inc hierbal::hierbal_${HB_MODEL} INTERFACE_INCLUDE_DIRECTORIES)
include_directories(${inc}/${HB_MODEL})
add_executable(example_shared ../hb_example.c)
target_link_libraries(example_shared PRIVATE hierbal::hierbal_${HB_MODEL} m)
add_executable(example_static ../hb_example.c)
target_link_libraries(example_static PRIVATE hierbal::hierbal_${HB_MODEL}_static m)

cmake_minimum_required(VERSION 3.18...3.30)
project(overseg LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(Threads REQUIRED)

# Eigen: system/CMake package first, then the cmeel-eigen wheel from PyPI.
find_package(Eigen3 3.4 CONFIG QUIET)
if(NOT Eigen3_FOUND)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
    OUTPUT_VARIABLE _cmeel_prefix OUTPUT_STRIP_TRAILING_WHITESPACE
    RESULT_VARIABLE _cmeel_rc ERROR_QUIET)
  if(_cmeel_rc EQUAL 0 AND _cmeel_prefix)
    list(APPEND CMAKE_PREFIX_PATH "${_cmeel_prefix}")
  endif()
  find_package(Eigen3 3.4 CONFIG REQUIRED)
endif()

execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE)
find_package(nanobind CONFIG REQUIRED)

file(GLOB OVERSEG_KERNEL_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/*.cpp")
add_library(overseg_kernels STATIC ${OVERSEG_KERNEL_SOURCES})
target_include_directories(overseg_kernels PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}/cpp/include")
target_link_libraries(overseg_kernels PUBLIC Eigen3::Eigen Threads::Threads)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(overseg_kernels PRIVATE -O3 -Wall -Wextra -Wno-unused-parameter)
endif()

# Only the binding files include nanobind: one per kernel family, plus module.cpp.
file(GLOB OVERSEG_BINDING_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/cpp/bindings/*.cpp")
nanobind_add_module(_core NB_STATIC ${OVERSEG_BINDING_SOURCES})
target_link_libraries(_core PRIVATE overseg_kernels)

install(TARGETS _core LIBRARY DESTINATION overseg)

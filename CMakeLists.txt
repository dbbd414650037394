cmake_minimum_required(VERSION 3.18)
project(d3vo VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(D3VO_BUILD_TESTS "Build the unit tests" ON)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(Dependencies)

add_compile_options(-Wall -Wextra -Wno-unused-parameter)

# Every library includes headers as "folder/file.h" from the project root.
set(D3VO_ROOT "${CMAKE_CURRENT_SOURCE_DIR}")

add_subdirectory(common)
add_subdirectory(infer)
add_subdirectory(train)
add_subdirectory(vo)
add_subdirectory(predictors)
add_subdirectory(tools)

if(D3VO_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

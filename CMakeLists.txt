cmake_minimum_required(VERSION 3.25)
project(fwvr VERSION 0.1.0 LANGUAGES C CXX)  # C: ITK's FindHDF5 try_compiles C

# Options --------------------------------------------------------------------
option(FWVR_BUILD_TESTS "Build the Catch2 tests" ON)
option(FWVR_BUILD_BENCH "Build the benchmark programs (never run by ctest)" ON)
option(FWVR_BUILD_VIEWER "Build the GLFW viewer" ON)
set(FWVR_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH
    "Folder with the real CT/MR volumes used by tests and benchmarks")

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# Flags as INTERFACE targets ---------------------------------------------------
add_library(fwvr_warnings INTERFACE)
target_compile_options(fwvr_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow
                       -Wnon-virtual-dtor -Wcast-align -Wunused -Woverloaded-virtual)
add_library(fwvr_optimise INTERFACE)
target_compile_options(fwvr_optimise INTERFACE $<$<CONFIG:Release>:-O3 -march=x86-64-v2>)

# Dependencies (Debian 12 packages; see docs/operations.md) --------------------
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
# FFTW ships no CMake config on Debian: pkg-config for fftw3f, the threads
# library by hand (fftw3f.pc links only -lfftw3f).
pkg_check_modules(FFTW3F REQUIRED IMPORTED_TARGET fftw3f)
find_library(FFTW3F_THREADS_LIB fftw3f_threads REQUIRED HINTS ${FFTW3F_LIBRARY_DIRS})
find_package(ZLIB REQUIRED)
find_package(PNG 1.6 REQUIRED)  # libpng: the PNG writer (common/image_io)
# spdlog 1.10 on Debian is a compiled shared library over the packaged fmt 9
# (spdlog::spdlog defines SPDLOG_COMPILED_LIB, SPDLOG_FMT_EXTERNAL).
find_package(spdlog 1.10 CONFIG REQUIRED)
find_package(Imath 3.1 CONFIG REQUIRED)
find_package(OpenEXR 3.1 CONFIG REQUIRED)
find_package(ITK 5.2 REQUIRED COMPONENTS ITKCommon ITKIOImageBase ITKIONRRD ITKIONIFTI ITKIOMeta ITKIOGDCM)
include(${ITK_USE_FILE})   # registers the IO factories named above

# Streaming: protobuf 3.21 has no CMake config on Debian (FindProtobuf module
# mode); Boost.Asio 1.74 is header-only (Boost::headers, no Boost::system).
find_package(Protobuf 3.21 REQUIRED)
find_package(Boost 1.74 REQUIRED)
if(FWVR_BUILD_VIEWER)
  find_package(glfw3 3.3 REQUIRED)
  find_package(OpenGL REQUIRED)
endif()

include_directories(${CMAKE_SOURCE_DIR})

if(FWVR_BUILD_TESTS)
  enable_testing()
  include(CTest)
  find_package(Catch2 2.13 REQUIRED)
  include(Catch)
endif()

add_subdirectory(proto)
add_subdirectory(common)
add_subdirectory(server)
add_subdirectory(client)
add_subdirectory(render)

if(FWVR_BUILD_BENCH)
  add_subdirectory(bench)
endif()

if(FWVR_BUILD_TESTS)
  add_subdirectory(tests)
endif()

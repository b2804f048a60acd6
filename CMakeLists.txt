cmake_minimum_required(VERSION 3.25)
project(fwvr VERSION 0.1.0 LANGUAGES C CXX)  # C: ITK's FindHDF5 try_compiles C

# Options --------------------------------------------------------------------
option(FWVR_BUILD_TESTS "Build the Catch2 tests" ON)
option(FWVR_BUILD_BENCH "Build the benchmark programs (never run by ctest)" ON)
option(FWVR_BUILD_VIEWER "Build the GLFW viewer" ON)
# libFuzzer harnesses (tests/fuzz/, docs/testing.md): clang only, in a build
# folder of their own (scripts/fuzz.sh uses build-fuzz/ with FWVR_BUILD_TESTS,
# FWVR_BUILD_BENCH and FWVR_BUILD_VIEWER off). Every target is compiled with
# coverage for the fuzzer plus ASan and UBSan.
option(FWVR_FUZZ "Build the libFuzzer harnesses (clang)" OFF)
# The whole build under AddressSanitizer + UBSan (gcc or clang), for the
# suite's sanitizer pass (scripts/test.sh: build-asan/, docs/testing.md).
option(FWVR_SANITIZE "Build everything with -fsanitize=address,undefined" OFF)
set(FWVR_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH
    "Folder with the real CT/MR volumes used by tests and benchmarks")

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

if(FWVR_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "FWVR_FUZZ needs clang (libFuzzer): -DCMAKE_CXX_COMPILER=clang++-14 -DCMAKE_C_COMPILER=clang-14")
  endif()
  # -O1 with assertions (a Debug build type adds only -g). -fno-sanitize=function:
  # clang 14 cannot emit its prologue data in coroutine frames ("Cannot
  # represent a difference across sections" in session.cpp). Boost 1.74 Asio
  # looks for co_await support in clang only through <experimental/coroutine>,
  # which libstdc++ 12 does not have; clang 14 has C++20 coroutines.
  # -gline-tables-only: file:line in every report, without the full debug
  # info that made the build slower (this build also holds the sanitized suite).
  add_compile_options(-O1 -gline-tables-only -fno-omit-frame-pointer -fsanitize=fuzzer-no-link,address,undefined
                      -fno-sanitize=function -fno-sanitize-recover=undefined)
  add_compile_definitions(BOOST_ASIO_HAS_CO_AWAIT=1)
  add_link_options(-fsanitize=address,undefined)
elseif(FWVR_SANITIZE)
  # -O1 with assertions, as for the fuzzers; any UBSan report aborts (the
  # default would print and go on, and the test would pass).
  add_compile_options(-O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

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
if(CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  include(cmake/itk_clang_shim.cmake)  # fwvr_itk_clang_shim(): ITK 5.2's headers refuse clang
endif()

# Streaming: protobuf 3.21 has no CMake config on Debian (FindProtobuf module
# mode); Boost.Asio 1.74 is header-only (Boost::headers, no Boost::system).
find_package(Protobuf 3.21 REQUIRED)
find_package(Boost 1.74 REQUIRED)
# TLS of the stream (common/tls.h): Asio's SSL stream over Debian 12's OpenSSL 3.0.
find_package(OpenSSL 3.0 REQUIRED)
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

# bench/: the programs with FWVR_BUILD_BENCH; its baselines library also
# for the tests (tests/bench) when the programs are off (the sanitized build).
if(FWVR_BUILD_BENCH OR FWVR_BUILD_TESTS)
  add_subdirectory(bench)
endif()

if(FWVR_BUILD_TESTS)
  add_subdirectory(tests)
elseif(FWVR_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

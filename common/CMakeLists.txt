# fwvr_common: what both sides of the method need (FFT wrappers, wavelet
# filters, geometry, images and image files, the wire format, errors, the
# command-line helpers over CLI11, logging; coding/: the shared entropy coder of coded views).
# No volume code and no ITK: the client programs link only this, fwvr_proto
# and fwvr_client.
file(GLOB FWVR_COMMON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp
     ${CMAKE_CURRENT_SOURCE_DIR}/coding/*.cpp)
add_library(fwvr_common STATIC ${FWVR_COMMON_SOURCES})
target_link_libraries(fwvr_common
  PUBLIC fwvr_proto PkgConfig::FFTW3F Threads::Threads Imath::Imath spdlog::spdlog
  PRIVATE fwvr_warnings fwvr_optimise ${FFTW3F_THREADS_LIB} OpenEXR::OpenEXR PNG::PNG)

# CLI11 and nlohmann-json are header-only; their include folder is /usr/include.
find_package(CLI11 2.1 CONFIG REQUIRED)
find_package(nlohmann_json 3.11 CONFIG REQUIRED)
target_link_libraries(fwvr_common PUBLIC CLI11::CLI11 nlohmann_json::nlohmann_json)
# common/tls.h: the transport of both sides (Asio's SSL stream, OpenSSL).
target_link_libraries(fwvr_common PUBLIC Boost::headers OpenSSL::SSL OpenSSL::Crypto)
# The version for --version, on cli.cpp alone (a PUBLIC definition would
# rebuild every file when the version changes).
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/cli.cpp PROPERTIES
  COMPILE_DEFINITIONS FWVR_VERSION="${PROJECT_VERSION}")

# fwvr_common: what both sides of the method need (FFT wrappers, wavelet
# filters, geometry, images and image files, the wire format, errors, the
# command-line parser, logging; coding/: the shared entropy coder of coded views).
# No volume code and no ITK: the client programs link only this, fwvr_proto
# and fwvr_client.
file(GLOB FWVR_COMMON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp
     ${CMAKE_CURRENT_SOURCE_DIR}/coding/*.cpp)
add_library(fwvr_common STATIC ${FWVR_COMMON_SOURCES})
target_link_libraries(fwvr_common
  PUBLIC fwvr_proto PkgConfig::FFTW3F Threads::Threads Imath::Imath spdlog::spdlog
  PRIVATE fwvr_warnings fwvr_optimise ${FFTW3F_THREADS_LIB} OpenEXR::OpenEXR PNG::PNG)

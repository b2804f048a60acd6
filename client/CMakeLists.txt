# fwvr_client: the client side of the method (dequantiser, Fourier-wavelet
# reconstruction, progressive image).
file(GLOB FWVR_CLIENT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(fwvr_client STATIC ${FWVR_CLIENT_SOURCES})
target_link_libraries(fwvr_client PUBLIC fwvr_common PRIVATE fwvr_warnings fwvr_optimise)

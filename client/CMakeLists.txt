# fwvr_client: the client side of the method (dequantiser, Fourier-wavelet
# reconstruction, progressive image, the stream client). Depends on common/
# and proto/ only.
file(GLOB FWVR_CLIENT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(fwvr_client STATIC ${FWVR_CLIENT_SOURCES})
target_link_libraries(fwvr_client PUBLIC fwvr_common Boost::headers PRIVATE fwvr_warnings fwvr_optimise)

# Headless streaming client.
add_executable(fwvr-client cmd/fwvr_client.cpp)
target_link_libraries(fwvr-client PRIVATE fwvr_client fwvr_warnings fwvr_optimise)

# GLFW viewer: its GL code lives in client/viewer/ (own library, so the
# headless parts never link GL).
if(FWVR_BUILD_VIEWER)
  add_subdirectory(viewer)
endif()

# fwvr_server: the server side of the method (spectrum, slice extraction,
# Fourier-wavelet decomposition, quantiser).
file(GLOB FWVR_SERVER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(fwvr_server STATIC ${FWVR_SERVER_SOURCES})
target_link_libraries(fwvr_server PUBLIC fwvr_common Boost::headers PRIVATE fwvr_warnings fwvr_optimise)

add_executable(fwvr-render cmd/fwvr_render.cpp)
target_link_libraries(fwvr-render PRIVATE fwvr_server fwvr_client fwvr_warnings fwvr_optimise)

# The streaming daemon (Boost.Asio), once its sources exist.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/cmd/fwvr_server.cpp)
  add_executable(fwvr-server cmd/fwvr_server.cpp)
  target_link_libraries(fwvr-server PRIVATE fwvr_server fwvr_warnings fwvr_optimise)
endif()

# fwvr_render: the end-to-end renderer (both sides of the method in one
# process, no network) behind fwvr-render, the reference the streaming tests
# compare with, and the image metrics the tests and benchmarks judge images by.
# The only library that depends on both fwvr_server and fwvr_client.
file(GLOB FWVR_RENDER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(fwvr_render STATIC ${FWVR_RENDER_SOURCES})
target_link_libraries(fwvr_render PUBLIC fwvr_server fwvr_client fwvr_common
                      PRIVATE fwvr_warnings fwvr_optimise)

add_executable(fwvr-render cmd/fwvr_render.cpp)
target_link_libraries(fwvr-render PRIVATE fwvr_render fwvr_warnings fwvr_optimise)

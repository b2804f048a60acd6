# fwvr-viewer: GLFW + OpenGL display of the progressive stream.
#
# fwvr_viewer_core holds the viewer's pure logic (arcball, window/level,
# request throttle, HUD text, view settings) and the ViewSource adapter over
# the stream client; it never links GL, so the Catch2 tests can use it.
# The GL code (display, window loop) is compiled into the program only.
set(FWVR_VIEWER_CORE_SOURCES
  arcball.cpp bitmap_font.cpp hud.cpp request_throttle.cpp stream_view_source.cpp
  view_settings.cpp window_level.cpp)
add_library(fwvr_viewer_core STATIC ${FWVR_VIEWER_CORE_SOURCES})
target_link_libraries(fwvr_viewer_core PUBLIC fwvr_client fwvr_common PRIVATE fwvr_warnings fwvr_optimise)

add_executable(fwvr-viewer ${CMAKE_CURRENT_SOURCE_DIR}/../cmd/fwvr_viewer.cpp gl_display.cpp viewer_app.cpp)
target_link_libraries(fwvr-viewer PRIVATE fwvr_viewer_core glfw OpenGL::GL fwvr_warnings fwvr_optimise)

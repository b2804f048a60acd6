# fwvr-viewer: GLFW + OpenGL display of the progressive stream.
#
# fwvr_viewer_core holds the viewer's pure logic (arcball, window/level,
# request throttle, HUD text, view settings) and the ViewSource adapter over
# the stream client; it never links GL, so the Catch2 tests can use it.
# The GL code (display, window loop) is compiled into the program only.
set(FWVR_VIEWER_CORE_SOURCES
  arcball.cpp bitmap_font.cpp hud.cpp request_throttle.cpp view_settings.cpp window_level.cpp)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/stream_view_source.cpp)
  list(APPEND FWVR_VIEWER_CORE_SOURCES stream_view_source.cpp)
endif()
add_library(fwvr_viewer_core STATIC ${FWVR_VIEWER_CORE_SOURCES})
target_link_libraries(fwvr_viewer_core PUBLIC fwvr_client fwvr_common PRIVATE fwvr_warnings fwvr_optimise)

add_executable(fwvr-viewer ${CMAKE_CURRENT_SOURCE_DIR}/../cmd/fwvr_viewer.cpp gl_display.cpp viewer_app.cpp)
target_link_libraries(fwvr-viewer PRIVATE fwvr_viewer_core glfw OpenGL::GL fwvr_warnings fwvr_optimise)

# The smoke test's comparison of a screenshot with the headless client's image.
add_executable(fwvr-viewer-compare smoke_compare.cpp)
target_link_libraries(fwvr-viewer-compare PRIVATE fwvr_viewer_core fwvr_warnings fwvr_optimise)

# Smoke test: server on an ephemeral port, the viewer on the caller's display
# (ctest runs inside xvfb-run), screenshot against the headless client.
# Exit code 77 = skipped (no DISPLAY).
if(FWVR_BUILD_TESTS)
  add_test(NAME viewer/smoke
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/smoke_test.sh
                   $<TARGET_FILE:fwvr-viewer> $<TARGET_FILE:fwvr-viewer-compare>
                   $<TARGET_FILE:fwvr-server> $<TARGET_FILE:fwvr-client> ${CMAKE_CURRENT_BINARY_DIR}/smoke)
  set_tests_properties(viewer/smoke PROPERTIES LABELS gl SKIP_RETURN_CODE 77 TIMEOUT 180)
endif()

# One Catch2 binary per test file (tests/<side>/<name>_test.cpp -> test_<side>_<name>),
# each TEST_CASE discovered as its own ctest test. Tests tagged [slow] get the
# ctest label "slow"; tests on ../shared/data get the label "data".
if(EXISTS "${FWVR_DATA_DIR}/cthead_stanford/CThead.nhdr")
  set(FWVR_HAVE_DATA 1)
  message(STATUS "fwvr: real volumes found in ${FWVR_DATA_DIR}; data tests enabled")
else()
  set(FWVR_HAVE_DATA 0)
  message(NOTICE "fwvr: no real volumes in FWVR_DATA_DIR=${FWVR_DATA_DIR}; tests on real data are left out")
endif()

function(fwvr_add_tests side)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${side}/*_test.cpp)
  foreach(src ${sources})
    get_filename_component(stem ${src} NAME_WE)
    string(REGEX REPLACE "_test$" "" stem ${stem})
    set(target test_${side}_${stem})
    if(stem MATCHES "^viewer_" AND NOT TARGET fwvr_viewer_core)
      continue()  # viewer logic tests need the viewer (FWVR_BUILD_VIEWER=OFF)
    endif()
    if(side STREQUAL "bench" AND NOT TARGET fwvr_baselines)
      continue()  # baseline tests need the bench tree (FWVR_BUILD_BENCH=ON)
    endif()
    # ctest splits a discovered name at ';': such a case would run as
    # fragments that match no test and "pass" without running anything.
    file(STRINGS ${src} bad_names REGEX "TEST_CASE\\(\"[^\"]*;")
    if(bad_names)
      message(FATAL_ERROR "${src}: a TEST_CASE name contains ';' (ctest would never run it): ${bad_names}")
    endif()
    add_executable(${target} ${src})
    target_link_libraries(${target} PRIVATE fwvr_render fwvr_server fwvr_client fwvr_common
                          Catch2::Catch2WithMain fwvr_warnings fwvr_optimise PNG::PNG)  # libpng reads PNGs back
    if(stem MATCHES "^viewer_")
      target_link_libraries(${target} PRIVATE fwvr_viewer_core)
    endif()
    if(side STREQUAL "bench")
      target_link_libraries(${target} PRIVATE fwvr_baselines)
    endif()
    target_compile_definitions(${target} PRIVATE
      FWVR_DATA_DIR="${FWVR_DATA_DIR}" FWVR_HAVE_DATA=${FWVR_HAVE_DATA} FWVR_HAVE_BENCH=$<BOOL:${FWVR_BUILD_BENCH}>
      FWVR_BINARY_DIR="${CMAKE_BINARY_DIR}" FWVR_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
    catch_discover_tests(${target} TEST_PREFIX "${side}/" PROPERTIES TIMEOUT 600)
  endforeach()
endfunction()

foreach(side common server client render cmd integration bench)
  fwvr_add_tests(${side})
endforeach()
if(COMMAND fwvr_itk_clang_shim)
  fwvr_itk_clang_shim(render/dicom_test.cpp)  # writes its DICOM series with ITK
endif()

# The README's examples, run as written in a folder laid out like a fresh
# clone (tests/cmd/readme_examples_test.sh).
add_test(NAME cmd/readme_examples
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cmd/readme_examples_test.sh ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}
                 ${FWVR_DATA_DIR} ${CMAKE_CURRENT_BINARY_DIR}/readme_examples)
set_tests_properties(cmd/readme_examples PROPERTIES TIMEOUT 600)

# Smoke test of fwvr-viewer: server on an ephemeral port, the viewer on the
# caller's display (ctest runs inside xvfb-run), its screenshot compared with
# the headless client's image by fwvr-viewer-compare. Exit code 77 = skipped
# (no DISPLAY).
if(TARGET fwvr-viewer)
  add_executable(fwvr-viewer-compare cmd/viewer_smoke_compare.cpp)
  target_link_libraries(fwvr-viewer-compare PRIVATE fwvr_viewer_core fwvr_warnings fwvr_optimise)
  add_test(NAME viewer/smoke
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cmd/viewer_smoke_test.sh
                   $<TARGET_FILE:fwvr-viewer> $<TARGET_FILE:fwvr-viewer-compare>
                   $<TARGET_FILE:fwvr-server> $<TARGET_FILE:fwvr-client> ${CMAKE_CURRENT_BINARY_DIR}/viewer_smoke)
  set_tests_properties(viewer/smoke PROPERTIES LABELS gl SKIP_RETURN_CODE 77 TIMEOUT 180)
  if(FWVR_FUZZ OR FWVR_SANITIZE)
    # No leak check in this one test under the sanitizers: Mesa's llvmpipe
    # allocates in the DRI driver it dlopens and unloads before exit, so
    # LeakSanitizer reports its blocks with "<unknown module>" frames that no
    # suppression can name (2 x 56 bytes, indirect). ASan's memory checks stay.
    set_tests_properties(viewer/smoke PROPERTIES ENVIRONMENT
                         "ASAN_OPTIONS=halt_on_error=1:detect_leaks=0:allocator_may_return_null=0")
  endif()
endif()

# Scale-out on HAProxy: three fwvr-server replicas behind haproxy on
# loopback, 64 clients, one replica killed mid-run (tests/cmd/haproxy_failover.cpp).
# Exit code 77 = skipped (no haproxy).
add_executable(fwvr-haproxy-failover cmd/haproxy_failover.cpp)
target_link_libraries(fwvr-haproxy-failover PRIVATE fwvr_client fwvr_common fwvr_warnings fwvr_optimise)
add_test(NAME cmd/haproxy_failover
         COMMAND fwvr-haproxy-failover $<TARGET_FILE:fwvr-server> ${CMAKE_CURRENT_BINARY_DIR}/haproxy_failover)
set_tests_properties(cmd/haproxy_failover PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)

# The band decoder's raw-buffer entry under AddressSanitizer + UBSan: random
# and mutated coded payloads (tests/sanitize/coded_payload_loop.cpp). Its
# sources are compiled again with the sanitizers (the libraries are not).
if(FWVR_FUZZ OR FWVR_SANITIZE)
  # Everything is built with the sanitizers already: the loop over the libraries.
  add_executable(sanitize_coded_payload_loop sanitize/coded_payload_loop.cpp)
  target_link_libraries(sanitize_coded_payload_loop PRIVATE fwvr_client fwvr_common fwvr_warnings)
  add_test(NAME "sanitize/coded payloads through the band decoder under ASan and UBSan"
           COMMAND sanitize_coded_payload_loop 3000)
elseif(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  set(FWVR_SANITIZE_FLAGS -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all)
  add_executable(sanitize_coded_payload_loop sanitize/coded_payload_loop.cpp
    ${CMAKE_SOURCE_DIR}/client/band_decoder.cpp ${CMAKE_SOURCE_DIR}/client/progressive_image.cpp
    ${CMAKE_SOURCE_DIR}/client/fourier_wavelet_reconstruction.cpp ${CMAKE_SOURCE_DIR}/client/dequantiser.cpp
    ${CMAKE_SOURCE_DIR}/common/coding/coded_layout.cpp ${CMAKE_SOURCE_DIR}/common/coding/spatial_dwt.cpp
    ${CMAKE_SOURCE_DIR}/common/coding/detail_prediction.cpp
    ${CMAKE_SOURCE_DIR}/common/wavelet_filters.cpp
    ${CMAKE_SOURCE_DIR}/common/fft.cpp ${CMAKE_SOURCE_DIR}/common/image_synthesis.cpp)
  target_include_directories(sanitize_coded_payload_loop PRIVATE ${CMAKE_SOURCE_DIR})
  target_compile_options(sanitize_coded_payload_loop PRIVATE ${FWVR_SANITIZE_FLAGS})
  target_link_options(sanitize_coded_payload_loop PRIVATE -fsanitize=address,undefined)
  target_link_libraries(sanitize_coded_payload_loop PRIVATE PkgConfig::FFTW3F ${FFTW3F_THREADS_LIB} Threads::Threads)
  add_test(NAME "sanitize/coded payloads through the band decoder under ASan and UBSan"
           COMMAND sanitize_coded_payload_loop 3000)
  set_tests_properties("sanitize/coded payloads through the band decoder under ASan and UBSan" PROPERTIES TIMEOUT 600)
endif()

# Fuzz harnesses: in this build, their corpus replayed (tests/fuzz/CMakeLists.txt).
add_subdirectory(fuzz)

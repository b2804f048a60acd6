# Benchmarks: separate programs writing CSV; built, never run by ctest.
# bench/baselines/ holds the comparison renderers of the study (spatial ray
# casting, wavelet splatting) as a library, so tests/bench can check them.
file(GLOB FWVR_BASELINE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/baselines/*.cpp)
if(FWVR_BASELINE_SOURCES)
  add_library(fwvr_baselines STATIC ${FWVR_BASELINE_SOURCES})
  target_link_libraries(fwvr_baselines PUBLIC fwvr_render fwvr_server fwvr_client fwvr_common
                        PRIVATE fwvr_warnings fwvr_optimise)
endif()

if(NOT FWVR_BUILD_BENCH)
  return()  # only the baselines, for tests/bench
endif()

file(GLOB FWVR_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
foreach(src ${FWVR_BENCH_SOURCES})
  get_filename_component(stem ${src} NAME_WE)
  string(REPLACE "_" "-" exe ${stem})
  add_executable(fwvr-${exe} ${src})
  target_link_libraries(fwvr-${exe} PRIVATE fwvr_render fwvr_server fwvr_client fwvr_common fwvr_warnings fwvr_optimise)
  if(TARGET fwvr_baselines)
    target_link_libraries(fwvr-${exe} PRIVATE fwvr_baselines)
  endif()
endforeach()
if(TARGET fwvr-bandwidth-bench)
  target_link_libraries(fwvr-bandwidth-bench PRIVATE ZLIB::ZLIB)  # deflate estimate of the bands
  # The CT head of the coded sections through the project's data option (overridden by --data).
  target_compile_definitions(fwvr-bandwidth-bench PRIVATE FWVR_DATA_DIR="${FWVR_DATA_DIR}")
endif()
if(TARGET fwvr-coding-bench)
  # OpenJPEG's decoder in process (its decode time per refresh, docs/coding.md).
  pkg_check_modules(OPENJP2 IMPORTED_TARGET libopenjp2)
  if(OPENJP2_FOUND)
    target_link_libraries(fwvr-coding-bench PRIVATE PkgConfig::OPENJP2)
    target_compile_definitions(fwvr-coding-bench PRIVATE FWVR_HAVE_OPENJP2=1)
  endif()
endif()
if(TARGET fwvr-tolerance-bench)
  # The real volumes through the project's data option (overridden by --data).
  target_compile_definitions(fwvr-tolerance-bench PRIVATE FWVR_DATA_DIR="${FWVR_DATA_DIR}")
endif()

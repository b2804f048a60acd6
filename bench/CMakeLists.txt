# Benchmarks: separate programs writing CSV; built, never run by ctest.
file(GLOB FWVR_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
foreach(src ${FWVR_BENCH_SOURCES})
  get_filename_component(stem ${src} NAME_WE)
  string(REPLACE "_" "-" exe ${stem})
  add_executable(fwvr-${exe} ${src})
  target_link_libraries(fwvr-${exe} PRIVATE fwvr_server fwvr_client fwvr_common fwvr_warnings fwvr_optimise)
endforeach()

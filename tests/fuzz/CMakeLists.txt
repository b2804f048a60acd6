# Fuzz harnesses, OSS-Fuzz style (docs/testing.md). Each harness is one
# LLVMFuzzerTestOneInput; its seed corpus is tests/fuzz/corpus/<name>/.
#   FWVR_FUZZ=ON (clang, scripts/fuzz.sh): fuzz_<name>, linked with libFuzzer,
#     and fwvr-fuzz-seeds, which writes the seed corpus.
#   with tests (FWVR_BUILD_TESTS, the normal build and the sanitized one):
#     fuzz_replay_<name> runs the harness once on every corpus file
#     (replay_main.cpp), a ctest test, so kept crash inputs are regression
#     tests of the ordinary suite.
set(FWVR_FUZZERS frame_decoder session coded_payload volume_nrrd volume_nifti volume_mha)
set(FWVR_FUZZ_CORPUS ${CMAKE_CURRENT_SOURCE_DIR}/corpus)

function(fwvr_fuzz_target target name)
  if(name MATCHES "^volume_(.*)$")
    set(ext ${CMAKE_MATCH_1})
    if(ext STREQUAL "nifti")
      set(ext "nii")
    endif()
    target_sources(${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/volume_header_fuzzer.cpp)
    target_compile_definitions(${target} PRIVATE FWVR_FUZZ_EXTENSION=".${ext}")
  else()
    target_sources(${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/${name}_fuzzer.cpp)
  endif()
  target_link_libraries(${target} PRIVATE fwvr_server fwvr_client fwvr_common fwvr_warnings)
endfunction()

if(FWVR_FUZZ)
  foreach(name ${FWVR_FUZZERS})
    add_executable(fuzz_${name})
    fwvr_fuzz_target(fuzz_${name} ${name})
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  endforeach()
  add_executable(fwvr-fuzz-seeds make_seeds.cpp)
  target_link_libraries(fwvr-fuzz-seeds PRIVATE fwvr_server fwvr_client fwvr_common ZLIB::ZLIB fwvr_warnings)
  add_custom_target(fuzzers DEPENDS fwvr-fuzz-seeds)
  foreach(name ${FWVR_FUZZERS})
    add_dependencies(fuzzers fuzz_${name})
  endforeach()
endif()
if(FWVR_BUILD_TESTS)
  # In the FWVR_FUZZ build too (the sanitized suite of scripts/test.sh): the
  # replay then runs the kept inputs under ASan + UBSan.
  foreach(name ${FWVR_FUZZERS})
    add_executable(fuzz_replay_${name} replay_main.cpp)
    fwvr_fuzz_target(fuzz_replay_${name} ${name})
    target_link_libraries(fuzz_replay_${name} PRIVATE fwvr_optimise)
    add_test(NAME "fuzz/${name} corpus replay" COMMAND fuzz_replay_${name} ${FWVR_FUZZ_CORPUS}/${name})
    set_tests_properties("fuzz/${name} corpus replay" PROPERTIES TIMEOUT 300)
  endforeach()
endif()

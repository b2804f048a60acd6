# Fuzz harnesses, OSS-Fuzz style (docs/testing.md). Each harness is one
# LLVMFuzzerTestOneInput; its seed corpus is tests/fuzz/corpus/<name>/.
#   FWVR_FUZZ=ON (clang, scripts/fuzz.sh): fuzz_<name>, linked with libFuzzer,
#     and fwvr-fuzz-seeds, which writes the seed corpus.
#   normal build: fuzz_replay_<name> runs the harness once on every corpus
#     file (replay_main.cpp), a ctest test, so kept crash inputs are
#     regression tests of the ordinary suite.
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
  # Debian's ITK 5.2 headers were generated for gcc only
  # (itk_compiler_detection.h: "#error Unsupported compiler" under clang). For
  # server/volume_io.cpp, the one file that includes ITK, a copy of that header
  # that takes clang as gcc and states the C++11/14 features gcc's info file
  # lists (clang 14 has them all) is force-included; its include guard then
  # skips the original. ITK's own code stays gcc-built and uninstrumented.
  find_file(FWVR_ITK_DETECTION itk_compiler_detection.h PATHS ${ITK_INCLUDE_DIRS} NO_DEFAULT_PATH REQUIRED)
  get_filename_component(itk_dir ${FWVR_ITK_DETECTION} DIRECTORY)
  file(READ ${FWVR_ITK_DETECTION} detection)
  file(READ ${itk_dir}/compilers/ITK_COMPILER_INFO_GNU_CXX.h gnu_info)
  string(REGEX MATCHALL "ITK_COMPILER_CXX_[A-Z0-9_]+" features "${gnu_info}")
  list(REMOVE_DUPLICATES features)
  set(feature_lines "")
  foreach(f ${features})
    string(APPEND feature_lines "#    define ${f} 1\n")
  endforeach()
  string(REPLACE "#  if ITK_COMPILER_IS_GNU\n\n#    include \"compilers/ITK_COMPILER_INFO_GNU_CXX.h\""
                 "#  if ITK_COMPILER_IS_GNU || ITK_COMPILER_IS_Clang\n${feature_lines}" detection "${detection}")
  if(NOT detection MATCHES "ITK_COMPILER_IS_GNU \\|\\| ITK_COMPILER_IS_Clang")
    message(FATAL_ERROR "FWVR_FUZZ: ${FWVR_ITK_DETECTION} is not laid out as expected")
  endif()
  set(shim ${CMAKE_CURRENT_BINARY_DIR}/itk_compiler_detection_clang.h)
  file(WRITE ${shim} "${detection}")
  set_source_files_properties(${CMAKE_SOURCE_DIR}/server/volume_io.cpp DIRECTORY ${CMAKE_SOURCE_DIR}/server
                              PROPERTIES COMPILE_OPTIONS "-include;${shim}")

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
else()
  foreach(name ${FWVR_FUZZERS})
    add_executable(fuzz_replay_${name} replay_main.cpp)
    fwvr_fuzz_target(fuzz_replay_${name} ${name})
    target_link_libraries(fuzz_replay_${name} PRIVATE fwvr_optimise)
    add_test(NAME "fuzz/${name} corpus replay" COMMAND fuzz_replay_${name} ${FWVR_FUZZ_CORPUS}/${name})
    set_tests_properties("fuzz/${name} corpus replay" PROPERTIES TIMEOUT 300)
  endforeach()
endif()

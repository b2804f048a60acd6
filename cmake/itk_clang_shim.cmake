# ITK 5.2 under clang (the fuzz / sanitizer build, build-fuzz/): Debian's ITK
# headers were generated for gcc only (itk_compiler_detection.h: "#error
# Unsupported compiler" under clang). For the few files that include ITK
# (server/volume_io.cpp, tests/render/dicom_test.cpp), a copy of that header
# that takes clang as gcc and states the C++11/14 features gcc's info file
# lists (clang 14 has them all) is force-included; its include guard then
# skips the original. ITK's own code stays gcc-built and uninstrumented.
#
#   fwvr_itk_clang_shim(<source>...)   sources of the calling directory
find_file(FWVR_ITK_DETECTION itk_compiler_detection.h PATHS ${ITK_INCLUDE_DIRS} NO_DEFAULT_PATH REQUIRED)
get_filename_component(fwvr_itk_dir ${FWVR_ITK_DETECTION} DIRECTORY)
file(READ ${FWVR_ITK_DETECTION} fwvr_detection)
file(READ ${fwvr_itk_dir}/compilers/ITK_COMPILER_INFO_GNU_CXX.h fwvr_gnu_info)
string(REGEX MATCHALL "ITK_COMPILER_CXX_[A-Z0-9_]+" fwvr_features "${fwvr_gnu_info}")
list(REMOVE_DUPLICATES fwvr_features)
set(fwvr_feature_lines "")
foreach(f ${fwvr_features})
  string(APPEND fwvr_feature_lines "#    define ${f} 1\n")
endforeach()
string(REPLACE "#  if ITK_COMPILER_IS_GNU\n\n#    include \"compilers/ITK_COMPILER_INFO_GNU_CXX.h\""
               "#  if ITK_COMPILER_IS_GNU || ITK_COMPILER_IS_Clang\n${fwvr_feature_lines}" fwvr_detection
               "${fwvr_detection}")
if(NOT fwvr_detection MATCHES "ITK_COMPILER_IS_GNU \\|\\| ITK_COMPILER_IS_Clang")
  message(FATAL_ERROR "${FWVR_ITK_DETECTION} is not laid out as expected (cmake/itk_clang_shim.cmake)")
endif()
set(FWVR_ITK_CLANG_SHIM ${CMAKE_BINARY_DIR}/itk_compiler_detection_clang.h)
file(WRITE ${FWVR_ITK_CLANG_SHIM} "${fwvr_detection}")

function(fwvr_itk_clang_shim)
  set_source_files_properties(${ARGN} PROPERTIES COMPILE_OPTIONS "-include;${FWVR_ITK_CLANG_SHIM}")
endfunction()

# fwvr_server: the server side of the method (volumes and their readers, the
# phantom, spectrum, slice extraction, Fourier-wavelet decomposition,
# quantiser, the streaming session). Depends on common/ and proto/ only.
file(GLOB FWVR_SERVER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(fwvr_server STATIC ${FWVR_SERVER_SOURCES})
target_link_libraries(fwvr_server PUBLIC fwvr_common Boost::headers
                      PRIVATE fwvr_warnings fwvr_optimise ${ITK_LIBRARIES} ZLIB::ZLIB)  # zlib: gzip NRRD payloads
if(COMMAND fwvr_itk_clang_shim)
  fwvr_itk_clang_shim(volume_io.cpp)  # the one server file that includes ITK
endif()
# The coded stream's error sums label the packets' PSNRs on the wire: no FMA
# contraction of e += a * a, whatever target a kernel is built for, so every
# build and CPU gives the same bits (server/quantiser.h).
set_source_files_properties(quantiser.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)

# The streaming daemon (Boost.Asio).
add_executable(fwvr-server cmd/fwvr_server.cpp)
target_link_libraries(fwvr-server PRIVATE fwvr_server fwvr_warnings fwvr_optimise)

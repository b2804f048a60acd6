# fwvr_proto: the wire messages (package fwvr.v1). Generated headers are
# included as "proto/fwvr.pb.h": protoc is run with this folder as its first
# import path, so it writes fwvr.pb.* flat into PROTOC_OUT_DIR; pointing that
# at <build>/proto gives the include path the sources use.
add_library(fwvr_proto STATIC fwvr.proto)
protobuf_generate(TARGET fwvr_proto LANGUAGE cpp
                  IMPORT_DIRS ${CMAKE_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_BINARY_DIR}/proto)
target_include_directories(fwvr_proto PUBLIC ${CMAKE_BINARY_DIR})
target_link_libraries(fwvr_proto PUBLIC protobuf::libprotobuf)

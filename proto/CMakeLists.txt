# fwvr_proto: the wire messages (package fwvr.v1). Generated headers are
# included as "proto/fwvr.pb.h": protoc is run with this folder as its first
# import path, so it writes fwvr.pb.* flat into PROTOC_OUT_DIR; pointing that
# at <build>/proto gives the include path the sources use.
file(GLOB FWVR_PROTO_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.proto)
if(FWVR_PROTO_FILES)
  add_library(fwvr_proto STATIC ${FWVR_PROTO_FILES})
  protobuf_generate(TARGET fwvr_proto LANGUAGE cpp
                    IMPORT_DIRS ${CMAKE_SOURCE_DIR}
                    PROTOC_OUT_DIR ${CMAKE_BINARY_DIR}/proto)
  target_include_directories(fwvr_proto PUBLIC ${CMAKE_BINARY_DIR})
  target_link_libraries(fwvr_proto PUBLIC protobuf::libprotobuf)
else()
  add_library(fwvr_proto INTERFACE)
endif()

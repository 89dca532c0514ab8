//! The evolve.v1 wire protocol: generated messages, clients and servers, and the file descriptor
//! set that server reflection serves. Nothing else lives here. Both are generated from
//! `evolve/v1/evolve.proto` and committed (`src/bin/regenerate_proto.rs` writes them; CI checks
//! they are current), so no build compiles a protobuf compiler.

pub mod v1;

/// The encoded `FileDescriptorSet` of `evolve.v1`, for `tonic-reflection`.
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!("evolve_descriptor.bin");

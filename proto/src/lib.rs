//! The evolve.v1 wire protocol: generated messages, clients and servers, and the file descriptor
//! set that server reflection serves. Nothing else lives here.

/// Generated code of the `evolve.v1` package.
pub mod v1 {
    tonic::include_proto!("evolve.v1");
}

/// The encoded `FileDescriptorSet` of `evolve.v1`, for `tonic-reflection`.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("evolve_descriptor");

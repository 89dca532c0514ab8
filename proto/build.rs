//! Generates the evolve.v1 code with protox (a pure-Rust protobuf compiler): no system `protoc`.
use std::{env, path::PathBuf};

use protox::prost::Message;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=evolve/v1/evolve.proto");
    let descriptors = protox::compile(["evolve/v1/evolve.proto"], ["."])?;
    let out_dir = PathBuf::from(env::var("OUT_DIR")?);
    std::fs::write(
        out_dir.join("evolve_descriptor.bin"),
        descriptors.encode_to_vec(),
    )?;
    tonic_prost_build::configure().compile_fds(descriptors)?;
    Ok(())
}

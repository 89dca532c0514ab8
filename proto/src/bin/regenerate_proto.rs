//! Writes the code generated from `evolve/v1/evolve.proto` into `src/` (or, with `--check`,
//! checks the committed files are what it would write): the messages, clients and servers of
//! `evolve.v1` (`src/v1.rs`, by tonic-prost-build, formatted by rustfmt) and the encoded file
//! descriptor set (`src/evolve_descriptor.bin`, for server reflection). protox compiles the
//! `.proto` file, so no system `protoc` is needed.
//!
//! ```text
//! cargo run --release -p proto --features regenerate --bin regenerate-proto [-- --check]
//! ```

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use protox::prost::Message;

/// The file's first lines, before the generated code.
const HEADER: &str = "\
//! The `evolve.v1` package's messages, clients and servers, generated from
//! `evolve/v1/evolve.proto` by tonic-prost-build (with protox: no system `protoc`). Do not
//! edit: change the `.proto` file and run
//! `cargo run --release -p proto --features regenerate --bin regenerate-proto`.

";

fn main() -> ExitCode {
    let check = match std::env::args().nth(1).as_deref() {
        None => false,
        Some("--check") => true,
        Some(other) => {
            eprintln!("regenerate-proto: unknown argument {other:?} (the one option is --check)");
            return ExitCode::from(2);
        }
    };
    match run(check) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("regenerate-proto: {error}");
            ExitCode::FAILURE
        }
    }
}

fn run(check: bool) -> Result<(), String> {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (code, descriptor) = generate(crate_dir)?;
    let targets = [
        (crate_dir.join("src/v1.rs"), code),
        (crate_dir.join("src/evolve_descriptor.bin"), descriptor),
    ];
    for (path, bytes) in targets {
        if check {
            let committed = std::fs::read(&path)
                .map_err(|error| format!("cannot read {}: {error}", path.display()))?;
            if committed != bytes {
                return Err(format!(
                    "{} is not what evolve/v1/evolve.proto generates; run `cargo run --release \
                     -p proto --features regenerate --bin regenerate-proto` and commit it",
                    path.display()
                ));
            }
        } else {
            std::fs::write(&path, bytes)
                .map_err(|error| format!("cannot write {}: {error}", path.display()))?;
            println!("regenerate-proto: wrote {}", path.display());
        }
    }
    if check {
        println!("regenerate-proto: src/v1.rs and src/evolve_descriptor.bin are current");
    }
    Ok(())
}

/// The formatted Rust code (with [`HEADER`]) and the encoded descriptor set.
fn generate(crate_dir: &Path) -> Result<(Vec<u8>, Vec<u8>), String> {
    let descriptors = protox::compile(["evolve/v1/evolve.proto"], [crate_dir])
        .map_err(|error| format!("evolve/v1/evolve.proto: {error}"))?;
    let descriptor = descriptors.encode_to_vec();
    let scratch = scratch_dir()?;
    tonic_prost_build::configure()
        .out_dir(&scratch)
        .compile_fds(descriptors)
        .map_err(|error| format!("generating the code: {error}"))?;
    let generated = scratch.join("evolve.v1.rs");
    let body = std::fs::read_to_string(&generated)
        .map_err(|error| format!("cannot read {}: {error}", generated.display()))?;
    std::fs::write(&generated, format!("{HEADER}{body}"))
        .map_err(|error| format!("cannot write {}: {error}", generated.display()))?;
    let status = Command::new("rustfmt")
        .args(["--edition", "2024"])
        .arg(&generated)
        .status()
        .map_err(|error| format!("cannot run rustfmt: {error}"))?;
    if !status.success() {
        return Err(format!("rustfmt failed on the generated code ({status})"));
    }
    let code = std::fs::read(&generated)
        .map_err(|error| format!("cannot read {}: {error}", generated.display()))?;
    std::fs::remove_dir_all(&scratch).ok();
    Ok((code, descriptor))
}

/// A fresh folder for tonic-prost-build's output.
fn scratch_dir() -> Result<PathBuf, String> {
    let dir = std::env::temp_dir().join(format!("regenerate-proto-{}", std::process::id()));
    std::fs::create_dir_all(&dir)
        .map_err(|error| format!("cannot create {}: {error}", dir.display()))?;
    Ok(dir)
}

//! Compiles `proto/reach/v1/reach.proto` with protox (pure Rust, no system `protoc`), writes
//! the encoded descriptor set to `OUT_DIR/reach_descriptor.bin` for gRPC reflection, and
//! generates the tonic server and client from the same descriptor set.

use std::path::PathBuf;

const PROTO_ROOT: &str = "../../proto";
const PROTO_FILE: &str = "reach/v1/reach.proto";

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // tonic-prost-build emits no rerun-if-changed lines for .proto files: print them here.
    println!("cargo:rerun-if-changed={PROTO_ROOT}/{PROTO_FILE}");
    println!("cargo:rerun-if-changed={PROTO_ROOT}");
    println!("cargo:rerun-if-changed=build.rs");

    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    let mut compiler = protox::Compiler::new([PROTO_ROOT])?;
    compiler
        .include_source_info(true)
        .include_imports(true)
        .open_files([PROTO_FILE])?;
    // Source info keeps the proto comments: they become doc comments of the generated code
    // and reflection clients (grpcurl describe) show them.
    std::fs::write(
        out_dir.join("reach_descriptor.bin"),
        compiler.encode_file_descriptor_set(),
    )?;
    tonic_prost_build::configure()
        .build_server(true)
        .build_client(true)
        // prost's codec, except that an undecodable request is INVALID_ARGUMENT.
        .codec_path("crate::codec::ReachCodec")
        .compile_fds(compiler.file_descriptor_set())?;
    Ok(())
}

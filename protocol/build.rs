//! Compiles `proto/ptgc.proto` with protox, a protobuf compiler in Rust, so
//! the build needs no `protoc` binary, and keeps the compiled descriptor set
//! for recordings (`protocol::FILE_DESCRIPTOR_SET`).

use prost::Message as _;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto/ptgc.proto");
    let descriptors = protox::compile(["ptgc.proto"], ["proto"])?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("ptgc.fds"), descriptors.encode_to_vec())?;
    prost_build::Config::new().compile_fds(descriptors)?;
    Ok(())
}

//! Compiles `proto/ptgc.proto` with protox, a protobuf compiler in Rust, so
//! the build needs no `protoc` binary.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto/ptgc.proto");
    let descriptors = protox::compile(["ptgc.proto"], ["proto"])?;
    prost_build::Config::new().compile_fds(descriptors)?;
    Ok(())
}

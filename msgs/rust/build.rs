//! Generates the Rust types from the interface definitions under `msgs/`.
use std::path::PathBuf;

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    let msgs = manifest
        .parent()
        .expect("msgs/rust lives in msgs/")
        .to_path_buf();
    let mut registry = agent_driver_codegen::Registry::default();
    let vendor = msgs.join("vendor");
    println!("cargo:rerun-if-changed={}", vendor.display());
    println!(
        "cargo:rerun-if-changed={}",
        msgs.join("agent_driver_msgs").display()
    );
    let result = registry
        .load_packages_under(&vendor)
        .and_then(|()| registry.load_package("agent_driver_msgs", &msgs.join("agent_driver_msgs")))
        .and_then(|()| agent_driver_codegen::generate_rust(&registry));
    let source = match result {
        Ok(source) => source,
        Err(e) => {
            // A malformed definition stops the build with its file and line.
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    for file in &registry.files {
        println!("cargo:rerun-if-changed={}", file.display());
    }
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets it")).join("generated.rs");
    std::fs::write(&out, source).expect("write generated.rs");
}

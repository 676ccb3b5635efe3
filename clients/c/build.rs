//! Generates include/livehps.h from this crate's `extern "C"` functions and the daemon's
//! repr(C) message types, so that the header can never drift from the Rust layout. It is
//! written into the source tree (and committed) because that is where C users look for it.

fn main() {
    let dir = std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR");
    let config = cbindgen::Config::from_file(format!("{dir}/cbindgen.toml"))
        .expect("clients/c/cbindgen.toml");
    let out = format!("{dir}/include/livehps.h");
    match cbindgen::generate_with_config(&dir, config) {
        // Written only when it changes: an unchanged header keeps its mtime for make(1).
        Ok(b) => {
            b.write_to_file(&out);
        }
        Err(e) => panic!("cbindgen: {e}"),
    }
    println!("cargo:rerun-if-changed=src/lib.rs");
    println!("cargo:rerun-if-changed=cbindgen.toml");
    println!("cargo:rerun-if-changed=../../src/ipc/types.rs");
}

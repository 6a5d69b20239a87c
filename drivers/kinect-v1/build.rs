//! Links libfreenect through pkg-config (Debian: `libfreenect-dev`, which ships `libfreenect.pc`).
//! No bindgen: the declarations in `src/ffi.rs` are hand-written.
fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    if let Err(e) = pkg_config::Config::new()
        .atleast_version("0.5")
        .probe("libfreenect")
    {
        panic!(
            "sesc-kinect-v1: libfreenect >= 0.5 not found through pkg-config ({e}). \
             On Debian: apt-get install libfreenect-dev libfreenect0.5 (scripts/setup-debian.sh)"
        );
    }
}

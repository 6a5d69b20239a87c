//! One digest of the code that renders and tracks the depth chain's frames (the depth tracker's
//! sources and the Kinect renderer), as `SESC_CHAIN_TRACKER_DIGEST`: the accuracy harness's
//! cache of tracked frames (`src/accuracy/chain.rs`) is keyed on it, so a changed tracker is
//! tracked again instead of read back stale. FNV-1a over the sorted paths and contents: a cache
//! key, not a security measure, so no dependency.
use std::path::{Path, PathBuf};

const TRACKED_BY: [&str; 2] = [
    "drivers/depth-tracker/src",
    "drivers/kinect-v1/src/render.rs",
];

fn files(p: &Path, out: &mut Vec<PathBuf>) {
    match std::fs::read_dir(p) {
        Ok(dir) => dir.flatten().for_each(|e| files(&e.path(), out)),
        Err(_) => out.push(p.to_path_buf()),
    }
}

fn main() {
    let mut all = Vec::new();
    for p in TRACKED_BY {
        println!("cargo:rerun-if-changed={p}");
        files(Path::new(p), &mut all);
    }
    all.sort();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for f in &all {
        let bytes = std::fs::read(f).unwrap_or_default();
        for b in f.to_string_lossy().bytes().chain([0]).chain(bytes) {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    println!("cargo:rustc-env=SESC_CHAIN_TRACKER_DIGEST={h:016x}");
}

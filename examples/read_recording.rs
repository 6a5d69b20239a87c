//! Streams a recording through the reader and the merge and prints what it held: used to show
//! that reading takes constant memory whatever the file's length (docs/performance.md).
//! `cargo run --release --example read_recording FILE`

fn main() {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: read_recording FILE");
        std::process::exit(2);
    };
    let reader = match sesc::recording::RecordingReader::open(std::path::Path::new(&path)) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    let mut merged = reader.merged();
    let mut n = 0u64;
    let mut last_t = 0.0;
    for r in merged.by_ref() {
        match r {
            Ok(r) => {
                n += 1;
                last_t = r.t();
            }
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(2);
            }
        }
    }
    println!("{n} records, last t {last_t:.1} s, {} late", merged.late());
}

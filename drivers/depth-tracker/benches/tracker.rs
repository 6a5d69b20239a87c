//! One full `Tracker::track` frame (scene refit due every 30 frames, segment, forest at the
//! default stride 2, joints, fit) on a rendered person at 2.5 m on a board on the floor,
//! after a 2 s warm-up. Skips with a message when the shared forest is not found.

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
use depth_tracker::forest::{locate_shared_forest, Forest};
use depth_tracker::{Tracker, TrackerSettings};
use kinect_v1::render::{self, Pose, RenderOptions};

fn bench(c: &mut Criterion) {
    let Some(dir) = locate_shared_forest() else {
        eprintln!("tracker bench skipped: PCL forest not found (set SESC_FOREST_DIR)");
        return;
    };
    let forest = Arc::new(Forest::load_dir(&dir).expect("loading the forest"));
    let options = RenderOptions {
        noise_sigma_raw: 0.5,
        dropout: 0.02,
        ..Default::default()
    };
    let pose = Pose::standing(2.5, 0.8);
    let frames: Vec<Vec<u16>> = (0..8)
        .map(|k| render::render_raw(&pose, &options, k))
        .collect();
    let mut tracker = Tracker::new(forest, TrackerSettings::default());
    tracker.push_accel(options.gravity_mps2);
    let mut k = 0usize;
    let mut next = |tracker: &mut Tracker| {
        let out = tracker.track(&frames[k % frames.len()], k as f64 / 30.0);
        k += 1;
        out
    };
    for _ in 0..60 {
        next(&mut tracker);
    }
    let last = next(&mut tracker);
    assert!(last.skeleton.is_some(), "{:?}", last.status);
    // the pixel counts say whether a slower forest stage had more to label
    eprintln!(
        "stage times of one frame (ms): {:?}; person pixels {}, labelled {}",
        last.times, last.person_pixels, last.labelled_pixels
    );
    c.bench_function("tracker_track_frame_2_5m", |b| {
        b.iter(|| next(&mut tracker).labelled_pixels)
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);

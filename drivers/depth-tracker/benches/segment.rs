//! Per-frame cost of the person segmentation (every frame) and of the scene fit (every N
//! frames), on a rendered 640×480 frame of a subject standing on the board, with noise.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use depth_tracker::image::{raw_to_mm_table, DepthImage};
use depth_tracker::scene::{
    fit_board, fit_floor, BoardSettings, FloorSettings, SceneEstimator, SceneSettings,
};
use depth_tracker::segment::{PersonSegment, SegmentSettings, Segmenter};
use kinect_v1::render::{render_raw, Pose, RenderOptions};
use kinect_v1::Intrinsics;

fn frame() -> (DepthImage, RenderOptions) {
    let o = RenderOptions {
        noise_sigma_raw: 0.5,
        dropout: 0.01,
        ..RenderOptions::default()
    };
    let raw = render_raw(&Pose::standing(2.5, 0.8), &o, 0);
    (DepthImage::from_raw(&raw, &raw_to_mm_table()), o)
}

fn bench(c: &mut Criterion) {
    let k = Intrinsics::BURRUS_DEPTH;
    let (img, o) = frame();
    let up = Some([0.0, 1.0, 0.0]);
    let mut est = SceneEstimator::new(k, SceneSettings::default());
    est.push_accel(o.gravity_mps2);
    let scene = *est.refit(&img).expect("scene");
    assert!(scene.board.is_some());

    c.bench_function("fit_floor 640x480", |b| {
        b.iter(|| fit_floor(black_box(&img), &k, up, &FloorSettings::default()).unwrap())
    });
    c.bench_function("fit_board 640x480", |b| {
        b.iter(|| fit_board(black_box(&img), &k, &scene.floor, &BoardSettings::default()).unwrap())
    });
    let mut seg = Segmenter::new();
    let mut out = PersonSegment::default();
    let settings = SegmentSettings::default();
    c.bench_function("segment 640x480", |b| {
        b.iter(|| {
            seg.segment_into(black_box(&img), &k, &scene, &settings, &mut out)
                .unwrap();
            out.pixel_count
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);

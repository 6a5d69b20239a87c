//! Joints + fit on one frame of labelled points (a person at 2.2 m, ~30k pixels).
//! Budget: the whole tracker at ≥ 30 frames/s on one core leaves this stage ≲ 3 ms.

use criterion::{criterion_group, criterion_main, Criterion};
use depth_tracker::fit::{FitConfig, SkeletonFitter};
use depth_tracker::joints::{estimate_joints, JointConfig};
use depth_tracker::truth::{render_oracle_frame, to_labelled_points};
use depth_tracker::Joint;
use kinect_v1::render::{Pose, RenderOptions, SceneChoice};

fn bench(c: &mut Criterion) {
    let pose = Pose::standing(2.2, 0.9);
    let options = RenderOptions {
        scene: SceneChoice::BodyOnly,
        noise_sigma_raw: 0.5,
        dropout: 0.03,
        ..Default::default()
    };
    let points = to_labelled_points(&render_oracle_frame(&pose, &options, 0));
    eprintln!("{} labelled points", points.len());
    let config = JointConfig::default();
    let mut fitter = SkeletonFitter::new(FitConfig::default());
    let mut t = 0.0;
    for _ in 0..90 {
        fitter.update(&estimate_joints(&points, &config), t);
        t += 1.0 / 30.0;
    }
    c.bench_function("estimate_joints", |b| {
        b.iter(|| estimate_joints(std::hint::black_box(&points), &config))
    });
    let raw = estimate_joints(&points, &config);
    c.bench_function("fit_update", |b| {
        b.iter(|| {
            t += 1.0 / 30.0;
            fitter.update(std::hint::black_box(&raw), t)
        })
    });
    c.bench_function("joints_and_fit", |b| {
        b.iter(|| {
            t += 1.0 / 30.0;
            let raw = estimate_joints(std::hint::black_box(&points), &config);
            fitter.update_with_points(&raw, &points, t)
        })
    });
    // the worst case of the sixth pass's elbow rule: both elbows missing, each placed from
    // the arm's pixels (every frame, as when the forest gives none for a whole hold)
    let mut no_elbows = estimate_joints(&points, &config);
    no_elbows.joints[Joint::LeftElbow as usize] = None;
    no_elbows.joints[Joint::RightElbow as usize] = None;
    c.bench_function("fit_update_both_elbows_from_points", |b| {
        b.iter(|| {
            t += 1.0 / 30.0;
            fitter.update_with_points(std::hint::black_box(&no_elbows), &points, t)
        })
    });
    // the tracker labels every 2nd pixel in u and v (`forest_stride` 2): a quarter of them
    let quarter: Vec<_> = points.iter().copied().step_by(4).collect();
    c.bench_function("fit_update_both_elbows_from_quarter_points", |b| {
        b.iter(|| {
            t += 1.0 / 30.0;
            fitter.update_with_points(std::hint::black_box(&no_elbows), &quarter, t)
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);

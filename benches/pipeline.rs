//! `cargo bench`: reading and replay of a 10-minute session, identification from 40 postures, one live tick.
//! Figures are reported in docs/performance.md.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};

use sesc::analysis::process_recording;
use sesc::body::{BodyPose, JointPositions, SescModel};
use sesc::identify::{identify, IdentificationSettings};
use sesc::posture::find_static_postures;
use sesc::recording::{RecordingReader, RecordingWriter, JOINT_COUNT};
use sesc::settings::AnalysisSettings;
use sesc::signal::SlidingZeroPhase;
use sesc::simulate::{simulate, SimulationConfig};

/// A simulated session of about ten minutes written to a temporary file.
fn ten_minute_recording(dir: &std::path::Path) -> std::path::PathBuf {
    let mut config = SimulationConfig::new(11);
    config.postures = 110;
    let session = simulate(&config).expect("simulation");
    let path = dir.join("ten-minutes.jsonl");
    let mut w = RecordingWriter::create(&path, &session.header).unwrap();
    for r in &session.records {
        w.write(r).unwrap();
    }
    w.finish().unwrap();
    let duration = session.records.last().unwrap().t();
    eprintln!(
        "bench recording: {:.0} s, {} records",
        duration,
        session.records.len()
    );
    path
}

/// The reader and the merge over the whole file: records and the sum of their `t`.
fn read_once(path: &std::path::Path) -> (usize, f64) {
    let reader = RecordingReader::open(path).unwrap();
    let mut n = 0usize;
    let mut t = 0.0;
    for r in reader.merged() {
        t += r.unwrap().t();
        n += 1;
    }
    (n, t)
}

/// The replay: every tick, the static postures, the CoM of every pose.
fn replay_once(path: &std::path::Path, settings: &AnalysisSettings) -> (usize, f64) {
    let p = process_recording(path, &settings.signal, settings.camera.pose_in_board).unwrap();
    let d = find_static_postures(&p.ticks, 15.0, &settings.static_posture);
    let params = [0.0, 0.02, 0.23, 0.011, 0.004, 0.045, 0.015];
    let mut acc = 0.0;
    for t in &p.ticks {
        if let Some(pose) = &t.pose {
            acc += SescModel::REDUCED.centre_of_mass(pose, &params).x;
        }
    }
    (d.postures.len(), acc)
}

fn benches(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let path = ten_minute_recording(dir.path());
    let settings = AnalysisSettings::default();

    // A fixed number of runs of one offline workload, without criterion, for `perf stat` (its
    // instruction count does not depend on the machine's load; docs/performance.md):
    // SESC_BENCH_FIXED=read|replay|setup SESC_BENCH_ITERATIONS=N, then exit.
    if let Ok(which) = std::env::var("SESC_BENCH_FIXED") {
        let n: usize = std::env::var("SESC_BENCH_ITERATIONS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(10);
        for _ in 0..n {
            match which.as_str() {
                "read" => drop(black_box(read_once(&path))),
                "replay" => drop(black_box(replay_once(&path, &settings))),
                "setup" => {}
                other => panic!("SESC_BENCH_FIXED={other}: read, replay or setup"),
            }
        }
        eprintln!("{which}: {n} runs");
        std::process::exit(0);
    }

    let mut g = c.benchmark_group("offline");
    g.sample_size(10);
    // The reader and the merge alone: the parse's share of the replay.
    g.bench_function("read_10_min_session", |b| b.iter(|| read_once(&path)));
    g.bench_function("replay_10_min_session", |b| {
        b.iter(|| replay_once(&path, &settings))
    });
    g.finish();

    let calib = {
        let session = simulate(&SimulationConfig::new(1)).unwrap();
        let p = sesc::analysis::process_records(
            "calib",
            session.header.clone(),
            session.records.into_iter().map(Ok),
            &settings.signal,
            settings.camera.pose_in_board,
        )
        .unwrap();
        find_static_postures(&p.ticks, 15.0, &settings.static_posture).postures
    };
    let p = process_recording(&path, &settings.signal, settings.camera.pose_in_board).unwrap();
    c.bench_function("identify_40_postures", |b| {
        b.iter(|| {
            identify(
                black_box(&calib[..calib.len().min(40)]),
                SescModel::REDUCED,
                &IdentificationSettings::default(),
                Some(1.7),
            )
            .unwrap()
        })
    });

    // One live tick: every channel through the sliding zero-phase filter, then pose and CoM.
    let filter = settings.signal.butterworth().unwrap();
    let mut joints: Vec<SlidingZeroPhase<3>> = (0..JOINT_COUNT)
        .map(|_| SlidingZeroPhase::new(filter, 30, 5).unwrap())
        .collect();
    let mut cop = SlidingZeroPhase::<2>::new(filter, 30, 5).unwrap();
    let mut load = SlidingZeroPhase::<1>::new(filter, 30, 5).unwrap();
    let ticks: Vec<_> = p
        .ticks
        .iter()
        .filter(|t| t.pose.is_some())
        .cloned()
        .collect();
    let mut i = 0usize;
    let mut k = 0i64;
    let mut out3 = Vec::new();
    let mut out2 = Vec::new();
    let mut out1 = Vec::new();
    c.bench_function("live_tick", |b| {
        b.iter(|| {
            let t = &ticks[i % ticks.len()];
            i += 1;
            k += 1;
            let mut filtered: JointPositions = [None; JOINT_COUNT];
            for (j, f) in joints.iter_mut().enumerate() {
                out3.clear();
                f.push(k, t.joints[j].map(|v| [v.x, v.y, v.z]), &mut out3);
                filtered[j] = out3
                    .last()
                    .and_then(|(_, v)| v.map(nalgebra::Vector3::from));
            }
            out2.clear();
            cop.push(k, t.cop_mm, &mut out2);
            out1.clear();
            load.push(k, t.load_kg.map(|l| [l]), &mut out1);
            let com = BodyPose::from_joints(&filtered).ok().map(|pose| {
                SescModel::REDUCED
                    .centre_of_mass(&pose, &[0.0, 0.02, 0.23, 0.011, 0.004, 0.045, 0.015])
            });
            black_box((com, out2.len(), out1.len()))
        })
    });
}

criterion_group!(pipeline, benches);
criterion_main!(pipeline);

//! The offline signal path in constant memory (`stream_records`) against the whole-run one
//! (`process_records_whole_run`, every channel held, each run filtered at once) on simulated
//! sessions: the same ticks, the same validity, the same values.
//!
//! Tolerance 1e-9 (mm, kg, m, and the pose's unit vectors): the streamed filter starts each
//! block's backward pass 71 ticks ahead of what it emits, where the start's effect has decayed
//! by 0.49⁷¹ ≈ 1e-22 of the signal (CoP within ±250 mm, so ≤ 1e-19 mm); what remains is the
//! rounding of a different order of operations, ~1e-13 mm at most. 1e-9 is far above both and far
//! below anything the outputs show (µm, 0.001 mm).

use sesc::analysis::{process_records, process_records_whole_run, ProcessedRecording, Tick};
use sesc::settings::AnalysisSettings;
use sesc::simulate::{simulate, SimulationConfig};

const TOLERANCE: f64 = 1e-9;

fn both(config: &SimulationConfig) -> (ProcessedRecording, ProcessedRecording) {
    let session = simulate(config).expect("simulation");
    let settings = AnalysisSettings::default();
    let streamed: ProcessedRecording = process_records(
        "sim",
        session.header.clone(),
        session.records.clone().into_iter().map(Ok),
        &settings.signal,
        settings.camera.pose_in_board,
    )
    .unwrap();
    let whole = process_records_whole_run(
        "sim",
        session.header.clone(),
        session.records.into_iter().map(Ok),
        &settings.signal,
        settings.camera.pose_in_board,
    )
    .unwrap();
    (streamed, whole)
}

fn close(what: &str, k: i64, a: &[f64], b: &[f64]) -> f64 {
    let mut worst: f64 = 0.0;
    for (x, y) in a.iter().zip(b) {
        let d = (x - y).abs();
        assert!(d <= TOLERANCE, "tick {k}: {what} {a:?} vs {b:?}");
        worst = worst.max(d);
    }
    worst
}

/// The largest difference over every value of every tick; panics on any structural difference.
fn compare(streamed: &[Tick], whole: &[Tick]) -> f64 {
    assert_eq!(streamed.len(), whole.len(), "tick count");
    let mut worst: f64 = 0.0;
    for (s, w) in streamed.iter().zip(whole) {
        assert_eq!(s.k, w.k);
        assert_eq!(s.t, w.t);
        assert_eq!(
            s.load_kg.is_some(),
            w.load_kg.is_some(),
            "tick {}: load",
            s.k
        );
        if let (Some(a), Some(b)) = (s.load_kg, w.load_kg) {
            worst = worst.max(close("load", s.k, &[a], &[b]));
        }
        assert_eq!(s.cop_mm.is_some(), w.cop_mm.is_some(), "tick {}: cop", s.k);
        if let (Some(a), Some(b)) = (s.cop_mm, w.cop_mm) {
            worst = worst.max(close("cop", s.k, &a, &b));
        }
        for (j, (a, b)) in s.joints.iter().zip(&w.joints).enumerate() {
            assert_eq!(a.is_some(), b.is_some(), "tick {}: joint {j}", s.k);
            if let (Some(a), Some(b)) = (a, b) {
                worst = worst.max(close("joint", s.k, a.as_slice(), b.as_slice()));
            }
        }
        assert_eq!(s.pose.is_some(), w.pose.is_some(), "tick {}: pose", s.k);
        if let (Some(a), Some(b)) = (&s.pose, &w.pose) {
            worst = worst.max(close(
                "hip",
                s.k,
                a.hip_centre_m.as_slice(),
                b.hip_centre_m.as_slice(),
            ));
            worst = worst.max(close(
                "torso",
                s.k,
                a.torso_frame.as_slice(),
                b.torso_frame.as_slice(),
            ));
            for (x, y) in a.limb_directions.iter().zip(&b.limb_directions) {
                worst = worst.max(close("limb", s.k, x.as_slice(), y.as_slice()));
            }
        }
    }
    worst
}

#[test]
fn streamed_ticks_equal_the_whole_run_ones() {
    for (seed, postures) in [(1, 40), (7, 15), (11, 110)] {
        let mut config = SimulationConfig::new(seed);
        config.postures = postures;
        let (streamed, whole) = both(&config);
        assert!(whole.ticks.len() > 1000, "seed {seed}: a real session");
        assert!(
            whole.ticks.iter().any(|t| t.pose.is_none()),
            "seed {seed}: with gaps"
        );
        let worst = compare(&streamed.ticks, &whole.ticks);
        eprintln!(
            "seed {seed}: {} ticks, largest difference {worst:e}",
            whole.ticks.len()
        );
        assert_eq!(streamed.counts, whole.counts);
        assert_eq!(streamed.marks, whole.marks);
    }
}

/// A session cut to its first records, and one with the skeleton gone for a minute in the
/// middle (the tracker lost the person) while the board goes on: the silent channels are
/// expired, and the ticks are still the whole-run ones.
#[test]
fn streamed_ticks_equal_the_whole_run_ones_around_long_silences() {
    let session = simulate(&SimulationConfig::new(3)).expect("simulation");
    let settings = AnalysisSettings::default();
    let cut = session.records.len() / 3;
    let t0 = session.records[cut].t();
    let variants: Vec<Vec<_>> = vec![
        session.records[..200].to_vec(),
        session
            .records
            .iter()
            .filter(|r| {
                !(matches!(r, sesc::recording::Record::Skeleton(_))
                    && r.t() > t0
                    && r.t() < t0 + 60.0)
            })
            .cloned()
            .collect(),
        session
            .records
            .iter()
            .filter(|r| !matches!(r, sesc::recording::Record::Board(_)) || r.t() < t0)
            .cloned()
            .collect(),
    ];
    for (i, records) in variants.into_iter().enumerate() {
        let go = |whole: bool| {
            let f = if whole {
                process_records_whole_run
            } else {
                process_records
            };
            f(
                "sim",
                session.header.clone(),
                records.clone().into_iter().map(Ok),
                &settings.signal,
                settings.camera.pose_in_board,
            )
            .unwrap()
        };
        let worst = compare(&go(false).ticks, &go(true).ticks);
        eprintln!("variant {i}: largest difference {worst:e}");
    }
}

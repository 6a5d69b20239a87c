//! The whole chain on rendered depth, measured: a simulated subject's sessions (exact joints;
//! board, accelerometer and sway errors on) → each skeleton posed as a capsule body and
//! ray-cast to Kinect depth with noise → the built-in depth tracker (forest, joints, fit) →
//! the offline signal path → SESC identified on a calibration session → validated on a
//! held-out session. Beside it: the same chain fed the true joints, and the literature models
//! on the tracked joints. The figures in docs/tracker.md come from this program:
//!
//! ```text
//! cargo run --release --example tracker_chain -- [FOREST_DIR] [CALIB_POSTURES] [HELD_OUT_POSTURES] \
//!     [--subject N] [--estimator paper|map-robust|both] [--forest-cache DIR]
//! ```
//! `--forest-cache DIR`: the parsed trees from their checked binary copies in DIR (made there
//! on the first run; `depth_tracker::forest::TreeCache`), instead of parsing them again.
//! `--subject N`: the simulated subject's seed (default 1, the one the tracker's rules were
//! looked at on; any other is a subject the chain has not seen). `--estimator map-robust`: the
//! SESC identified as `sesc identify --estimator map-robust` does (the board offset, a prior
//! towards the Winter SESC of the tracked segments, Huber weights); `paper`: the paper's least
//! squares; `both` (the default): one row each, on the same rendered and tracked sessions.

use std::sync::Arc;

use depth_tracker::{Forest, Tracker, TrackerSettings};
use kinect_v1::render::{render_raw, Pose, RenderOptions};
use sesc::analysis::ProcessedRecording;
use sesc::body::ModelKind;
use sesc::body::{BodyPose, Limb, SescModel};
use sesc::daemon::sources::kinect::skeleton_frame;
use sesc::identify::{identify_with, EstimationMethod, IdentificationSettings};
use sesc::literature::BodyMeasurements;
use sesc::model::Table;
use sesc::posture::{PostureDetection, StaticPosture};
use sesc::profile::{estimation_options, Estimator};
use sesc::recording::{Record, Sex};
use sesc::settings::AnalysisSettings;
use sesc::simulate::{simulate, NoiseConfig, SimulatedSession, SimulationConfig};
use sesc::validate::{validate, ValidationReport};

const GRAVITY_MPS2: f64 = 9.80665;

/// Errors of the board, the accelerometer and the subject's sway; none on the joints (the
/// depth tracker brings its own).
fn depth_chain_noise() -> NoiseConfig {
    NoiseConfig {
        segment_bias: None,
        surface_bias: None,
        posture_error: None,
        frame_noise: None,
        dropouts: None,
        ..NoiseConfig::realistic()
    }
}

fn session(seed: u64, subject_seed: u64, postures: usize) -> SimulatedSession {
    let mut c = SimulationConfig::new(seed);
    c.subject_seed = subject_seed;
    c.postures = postures;
    c.noise = depth_chain_noise();
    simulate(&c).expect("simulation")
}

/// The session with every other skeleton frame (15 Hz, the pipeline's rate) replaced by what
/// the tracker sees in its rendered depth image; also the per-joint errors (m) of the tracker.
fn tracked(s: &SimulatedSession, forest: &Arc<Forest>) -> (SimulatedSession, Vec<Vec<f64>>) {
    let camera = s.header.camera.pose_in_board.expect("camera pose");
    let options = RenderOptions {
        noise_sigma_raw: 0.5,
        dropout: 0.02,
        gravity_mps2: camera.gravity_in_camera(GRAVITY_MPS2),
        ..RenderOptions::default()
    };
    let mut tracker = Tracker::new(forest.clone(), TrackerSettings::default());
    tracker.push_accel(options.gravity_mps2);
    let mut out = SimulatedSession {
        header: s.header.clone(),
        records: Vec::with_capacity(s.records.len()),
        truth: s.truth.clone(),
    };
    let mut errors = vec![Vec::new(); 15];
    let mut k = 0u64;
    for r in &s.records {
        match r {
            Record::Skeleton(f) => {
                k += 1;
                if k % 2 == 1 || !f.joints[..15].iter().all(Option::is_some) {
                    continue;
                }
                let mut pose = Pose {
                    joints: [[0.0; 3]; 15],
                };
                for j in 0..15 {
                    pose.joints[j] = f.joints[j].unwrap_or_default();
                }
                let raw = render_raw(&pose, &options, k);
                let t = tracker.track(&raw, f.t);
                if let Some(est) = &t.skeleton {
                    let frame = skeleton_frame(f.t, est);
                    for (j, e) in errors.iter_mut().enumerate() {
                        if let Some(p) = frame.joints[j] {
                            let q = pose.joints[j];
                            e.push(
                                ((p[0] - q[0]).powi(2)
                                    + (p[1] - q[1]).powi(2)
                                    + (p[2] - q[2]).powi(2))
                                .sqrt(),
                            );
                        }
                    }
                    out.records.push(Record::Skeleton(Box::new(frame)));
                }
            }
            other => out.records.push(other.clone()),
        }
    }
    // the true bone lengths (medians over the rendered frames), beside the fitter's
    let mut truth: Vec<Vec<f64>> = vec![Vec::new(); 9];
    for r in &s.records {
        if let Record::Skeleton(f) = r {
            let j = |i: usize| f.joints[i];
            let pelvis = match (j(9), j(12)) {
                (Some(a), Some(b)) => Some([0, 1, 2].map(|k| 0.5 * (a[k] + b[k]))),
                _ => None,
            };
            let node = |i: usize| if i == 15 { pelvis } else { j(i) };
            // (parent, child, class) as in the fitter's bone tree
            for (a, b, k) in [
                (2, 1, 0),
                (1, 0, 1),
                (1, 3, 2),
                (3, 4, 3),
                (4, 5, 4),
                (2, 15, 5),
                (15, 9, 6),
                (9, 10, 7),
                (10, 11, 8),
            ] {
                if let (Some(p), Some(q)) = (node(a), node(b)) {
                    truth[k].push(
                        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
                            .sqrt(),
                    );
                }
            }
        }
    }
    let fitted = tracker.bone_lengths();
    let lengths: Vec<String> = truth
        .iter_mut()
        .zip(fitted)
        .map(|(v, f)| {
            v.sort_by(f64::total_cmp);
            let t = v.get(v.len() / 2).copied().unwrap_or(f64::NAN);
            format!("{:.0}/{:.0}", f.unwrap_or(f64::NAN) * 1e3, t * 1e3)
        })
        .collect();
    eprintln!(
        "bone lengths fitted/true mm (torso-neck, neck-head, clavicle, upper arm, forearm, \
         torso-pelvis, half pelvis, thigh, shank): {}",
        lengths.join(", ")
    );
    let c = tracker.fit_counters();
    eprintln!(
        "fitter: bone lengths {:?}; implausible raw joints rejected {:?}; mid joints predicted {:?}",
        tracker.bone_lengths(),
        c.implausible,
        c.predicted
    );
    (out, errors)
}

/// The 10 directions the static detector checks: torso x and z, then the 8 limbs.
fn directions(pose: &BodyPose) -> [nalgebra::Vector3<f64>; 10] {
    let mut d = [nalgebra::Vector3::zeros(); 10];
    d[0] = pose.torso_frame.column(0).into_owned();
    d[1] = pose.torso_frame.column(2).into_owned();
    for l in Limb::ALL {
        d[2 + l.index()] = pose.direction(l);
    }
    d
}

const SEGMENTS: [&str; 10] = [
    "torso x",
    "torso z",
    "upper arm L",
    "upper arm R",
    "forearm L",
    "forearm R",
    "thigh L",
    "thigh R",
    "shank L",
    "shank R",
];

/// Per segment, the median over `postures` (found with the true joints) of the angle std (°)
/// about the mean direction over each posture's ticks in `p`, and the share of those ticks
/// without a pose (a missing joint), which alone breaks a static window.
fn held_steadiness(p: &ProcessedRecording, postures: &[StaticPosture]) -> ([f64; 10], f64, String) {
    let mut stds: Vec<Vec<f64>> = vec![Vec::new(); 10];
    let (mut ticks, mut missing) = (0usize, 0usize);
    let mut missing_joint = vec![0usize; 15];
    for post in postures {
        let span: Vec<_> = p
            .ticks
            .iter()
            .filter(|t| t.t >= post.t_start - 1e-9 && t.t <= post.t_end + 1e-9)
            .collect();
        ticks += span.len();
        for t in &span {
            for (j, m) in missing_joint.iter_mut().enumerate() {
                *m += usize::from(t.joints[j].is_none());
            }
        }
        let dirs: Vec<_> = span
            .iter()
            .filter_map(|t| t.pose.as_ref().map(directions))
            .collect();
        missing += span.len() - dirs.len();
        if dirs.len() < 2 {
            continue;
        }
        for (seg, out) in stds.iter_mut().enumerate() {
            let sum: nalgebra::Vector3<f64> = dirs.iter().map(|d| d[seg]).sum();
            let Some(mean) = sum.try_normalize(1e-12) else {
                continue;
            };
            let a: Vec<f64> = dirs
                .iter()
                .map(|d| d[seg].dot(&mean).clamp(-1.0, 1.0).acos().to_degrees())
                .collect();
            let m = a.iter().sum::<f64>() / a.len() as f64;
            out.push((a.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / a.len() as f64).sqrt());
        }
    }
    let med: [f64; 10] = std::array::from_fn(|i| {
        let mut v = stds[i].clone();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    });
    let which: Vec<String> = sesc::recording::Joint::ALL
        .iter()
        .zip(&missing_joint)
        .filter(|(_, &n)| n > 0)
        .map(|(j, n)| format!("{} {n}", j.name()))
        .collect();
    (med, missing as f64 / ticks.max(1) as f64, which.join(", "))
}

fn report(name: &str, r: &ValidationReport) {
    println!(
        "| {name} | {} | {:.1} | {:.1} | {:.1} | {:.2} | {:.2} |",
        r.postures,
        r.rmse_mm,
        r.ap_rmse_mm,
        r.ml_rmse_mm,
        r.r2_ap.unwrap_or(f64::NAN),
        r.r2_ml.unwrap_or(f64::NAN)
    );
}

fn main() {
    let mut args: Vec<String> = vec!["tracker_chain".into()];
    let mut subject_seed: u64 = 1;
    let mut estimators = vec![false, true];
    let mut forest_cache: Option<std::path::PathBuf> = None;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        match a.as_str() {
            "--forest-cache" => {
                forest_cache = Some(it.next().expect("--forest-cache DIR").into());
            }
            "--subject" => {
                subject_seed = it
                    .next()
                    .and_then(|v| v.parse().ok())
                    .expect("--subject N (a seed)")
            }
            "--estimator" => match it.next().as_deref() {
                Some("map-robust") => estimators = vec![true],
                Some("paper") => estimators = vec![false],
                Some("both") => estimators = vec![false, true],
                other => panic!("--estimator paper|map-robust|both, not {other:?}"),
            },
            _ => args.push(a),
        }
    }
    eprintln!("subject seed {subject_seed}");
    let forest_dir = args
        .get(1)
        .map(std::path::PathBuf::from)
        .or_else(depth_tracker::forest::locate_shared_forest)
        .expect("give the forest's directory");
    let calib_postures: usize = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(30);
    let held_out_postures: usize = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(15);
    let forest = Arc::new(
        match &forest_cache {
            Some(c) => {
                Forest::load_dir_cached(&forest_dir, &depth_tracker::forest::TreeCache::new(c))
            }
            None => Forest::load_dir(&forest_dir),
        }
        .expect("forest"),
    );
    let settings = AnalysisSettings::default();
    let calib = session(11, subject_seed, calib_postures);
    let held_out = session(12, subject_seed, held_out_postures);
    let started = std::time::Instant::now();
    let (calib_tracked, calib_err) = tracked(&calib, &forest);
    let (held_tracked, held_err) = tracked(&held_out, &forest);
    eprintln!(
        "rendered and tracked in {:.0} s",
        started.elapsed().as_secs_f64()
    );

    println!("Per-joint error of the tracker on the held-out session (every tracked frame):\n");
    println!("| joint | frames | mean mm | rms mm | p95 mm |");
    println!("|---|---|---|---|---|");
    for (j, e) in kinect_v1::render::Joint::CANONICAL.iter().zip(&held_err) {
        let mut v = e.clone();
        v.sort_by(f64::total_cmp);
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        let rms = (v.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
        let p95 = v
            .get(((v.len() as f64) * 0.95) as usize)
            .copied()
            .unwrap_or(f64::NAN);
        println!(
            "| {} | {} | {:.0} | {:.0} | {:.0} |",
            j.name(),
            v.len(),
            mean * 1000.0,
            rms * 1000.0,
            p95 * 1000.0
        );
    }
    let _ = calib_err;

    let analyse = |s: &SimulatedSession| -> (ProcessedRecording, PostureDetection) {
        s.analyse(&settings).expect("processing")
    };
    let true_calib = analyse(&calib);
    let true_held = analyse(&held_out);
    let tracked_calib = analyse(&calib_tracked);
    let tracked_held = analyse(&held_tracked);

    println!("\nStatic postures found (true joints → depth tracker):\n");
    println!("| session | postures simulated | true joints | depth tracker |");
    println!("|---|---|---|---|");
    for (name, n, t, k) in [
        ("calibration", calib_postures, &true_calib, &tracked_calib),
        ("held-out", held_out_postures, &true_held, &tracked_held),
    ] {
        println!(
            "| {name} | {n} | {} | {} |",
            t.1.postures.len(),
            k.1.postures.len()
        );
    }

    println!(
        "\nSteadiness during the postures found with the true joints: per segment, the median \
         over postures of the angle std (°; static needs < {:.0}° over every 1 s window):\n",
        settings.static_posture.angle_std_max_deg
    );
    let rows = [
        (
            "calibration, true",
            held_steadiness(&true_calib.0, &true_calib.1.postures),
        ),
        (
            "calibration, tracked",
            held_steadiness(&tracked_calib.0, &true_calib.1.postures),
        ),
        (
            "held-out, true",
            held_steadiness(&true_held.0, &true_held.1.postures),
        ),
        (
            "held-out, tracked",
            held_steadiness(&tracked_held.0, &true_held.1.postures),
        ),
    ];
    println!(
        "| joints | {} | ticks without pose | missing joints (ticks) |",
        SEGMENTS.join(" | ")
    );
    println!("|---|{}---|---|", "---|".repeat(SEGMENTS.len()));
    for (name, (med, missing, which)) in &rows {
        let cells: Vec<String> = med.iter().map(|v| format!("{v:.1}")).collect();
        println!(
            "| {name} | {} | {:.0} % | {which} |",
            cells.join(" | "),
            missing * 100.0
        );
    }

    println!("\nCoM error on the held-out session's static postures:\n");
    println!("| chain | postures | rmse mm | AP mm | ML mm | R² AP | R² ML |");
    println!("|---|---|---|---|---|---|---|");
    for (label, c, (ph, dh), (pc, dc)) in [
        ("true joints", &calib, &true_held, &true_calib),
        (
            "depth tracker",
            &calib_tracked,
            &tracked_held,
            &tracked_calib,
        ),
    ] {
        for &robust in &estimators {
            let name = if robust { "map-robust" } else { "paper" };
            let model = SescModel::new(ModelKind::Reduced, robust);
            let method = if robust {
                EstimationMethod::MapRobust
            } else {
                EstimationMethod::Paper
            };
            // as `sesc identify`: map-robust's prior is centred on Winter's table of the segments
            // measured on the calibration session's (tracked) skeletons
            let body = BodyMeasurements::from_skeletons(
                pc.ticks
                    .iter()
                    .filter(|t| t.pose.is_some())
                    .map(|t| &t.joints),
            );
            let options =
                estimation_options(method, &model, body.as_ref(), c.header.subject.height_m);
            match identify_with(
                &dc.postures,
                model,
                &IdentificationSettings::default(),
                c.header.subject.height_m,
                &options,
            ) {
                Ok(id) => {
                    let r = validate("sesc", &dh.postures, |pose| {
                        model.centre_of_mass(pose, &id.parameters_m)
                    });
                    report(
                        &format!(
                            "{label}: SESC {name} ({} calibration postures)",
                            dc.postures.len()
                        ),
                        &r,
                    );
                }
                Err(e) => {
                    println!("| {label}: SESC {name} | identification failed: {e} | | | | | |")
                }
            }
        }
        if let Some(body) = BodyMeasurements::from_skeletons(
            ph.ticks
                .iter()
                .filter(|t| t.pose.is_some())
                .map(|t| &t.joints),
        ) {
            for table in [Table::Winter, Table::DeLeva(Some(Sex::Male))] {
                let e = Estimator::literature(table, &body, held_out.header.subject.height_m)
                    .expect("literature model");
                let r = validate(e.name, &dh.postures, |pose| e.centre_of_mass(pose));
                report(&format!("{label}: {}", table.name()), &r);
            }
        }
    }
}

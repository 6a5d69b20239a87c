//! The whole chain on rendered depth, measured: a simulated subject's sessions (exact joints;
//! board, accelerometer and sway errors on) → each skeleton posed as a capsule body and
//! ray-cast to Kinect depth with noise → the built-in depth tracker (forest, joints, fit) →
//! the offline signal path → SESC identified on a calibration session → validated on a
//! held-out session. Beside it: the same chain fed the true joints, and the literature models
//! on the tracked joints. The figures in docs/tracker.md come from this program:
//!
//! ```text
//! cargo run --release --example tracker_chain -- [FOREST_DIR] [CALIB_POSTURES] [HELD_OUT_POSTURES] \
//!     [--subject N] [--estimator paper|map-robust|both] [--forest-cache DIR] \
//!     [--tracked-cache DIR] [--diagnose]
//! ```
//! `--tracked-cache DIR`: the tracked skeleton frames of each session saved in DIR (file named
//! by subject, session seed and postures) on the first run and read back on the next instead of
//! rendering and tracking again (a file saved by another build of the tracker or renderer, or
//! from another simulation of the session, is tracked again: its first line names both). `--diagnose`: after the tables, the oracle substitution (the
//! true joints of one joint group put into both tracked sessions, the SESC identified and
//! validated again: how much of the chain's error goes away) and the held-out postures one by
//! one (the posture simulated, its stance, the error split into the part of the tracked pose,
//! with the same parameters, and the rest; the tracked joints' lateral offsets).
//! `--forest-cache DIR`: the parsed trees from their checked binary copies in DIR (made there
//! on the first run; `depth_tracker::forest::TreeCache`), instead of parsing them again.
//! `--subject N`: the simulated subject's seed (default 1, the one the tracker's rules were
//! looked at on; any other is a subject the chain has not seen). `--estimator map-robust`: the
//! SESC identified as `sesc identify --estimator map-robust` does (the board offset, a prior
//! towards the Winter SESC of the tracked segments, Huber weights); `paper`: the paper's least
//! squares; `both` (the default): one row each, on the same rendered and tracked sessions.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

use depth_tracker::Forest;
use sesc::analysis::ProcessedRecording;
use sesc::body::ModelKind;
use sesc::body::{BodyPose, Limb, SescModel};
use sesc::identify::{identify_with, EstimationMethod, Identification, IdentificationSettings};
use sesc::literature::BodyMeasurements;
use sesc::model::Table;
use sesc::posture::{PostureDetection, StaticPosture};
use sesc::profile::{estimation_options, Estimator};
use sesc::recording::{Record, Sex, SkeletonFrame};
use sesc::settings::AnalysisSettings;
use sesc::simulate::SimulatedSession;
use sesc::validate::{validate, ValidationReport};

/// The true skeleton frames of a session by their time's bits.
fn frames_by_time(s: &SimulatedSession) -> HashMap<u64, &SkeletonFrame> {
    s.records
        .iter()
        .filter_map(|r| match r {
            Record::Skeleton(f) => Some((f.t.to_bits(), &**f)),
            _ => None,
        })
        .collect()
}

/// Per canonical joint, the distances (m) of the tracked joints from the true ones.
fn joint_errors(truth: &SimulatedSession, tracked: &SimulatedSession) -> Vec<Vec<f64>> {
    let by_t = frames_by_time(truth);
    let mut errors = vec![Vec::new(); 15];
    for r in &tracked.records {
        let Record::Skeleton(f) = r else { continue };
        let Some(g) = by_t.get(&f.t.to_bits()) else {
            continue;
        };
        for (j, e) in errors.iter_mut().enumerate() {
            if let (Some(p), Some(q)) = (f.joints[j], g.joints[j]) {
                e.push(
                    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt(),
                );
            }
        }
    }
    errors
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

/// The SESC identified on a calibration session's postures as `sesc identify` does; for
/// map-robust the prior is centred on Winter's table of the segments measured on the
/// calibration session's (tracked) skeletons.
fn fit(
    c: &SimulatedSession,
    pc: &ProcessedRecording,
    dc: &PostureDetection,
    robust: bool,
) -> Result<(SescModel, Identification), String> {
    let model = SescModel::new(ModelKind::Reduced, robust);
    let method = if robust {
        EstimationMethod::MapRobust
    } else {
        EstimationMethod::Paper
    };
    let body = BodyMeasurements::from_posed_ticks(&pc.ticks);
    let options = estimation_options(method, &model, body.as_ref(), c.header.subject.height_m);
    identify_with(
        &dc.postures,
        model,
        &IdentificationSettings::default(),
        c.header.subject.height_m,
        &options,
    )
    .map(|id| (model, id))
    .map_err(|e| e.to_string())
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
    let mut forest_cache: Option<PathBuf> = None;
    let mut tracked_cache: Option<PathBuf> = None;
    let mut diagnose = false;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        match a.as_str() {
            "--forest-cache" => {
                forest_cache = Some(it.next().expect("--forest-cache DIR").into());
            }
            "--tracked-cache" => {
                tracked_cache = Some(it.next().expect("--tracked-cache DIR").into());
            }
            "--diagnose" => diagnose = true,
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
    let forest_cell: OnceLock<Arc<Forest>> = OnceLock::new();
    let forest = || -> Result<Arc<Forest>, String> {
        Ok(forest_cell
            .get_or_init(|| {
                Arc::new(
                    match &forest_cache {
                        Some(c) => Forest::load_dir_cached(
                            &forest_dir,
                            &depth_tracker::forest::TreeCache::new(c),
                        ),
                        None => Forest::load_dir(&forest_dir),
                    }
                    .expect("forest"),
                )
            })
            .clone())
    };
    let settings = AnalysisSettings::default();
    let started = std::time::Instant::now();
    let [c, h] = sesc::accuracy::chain::sessions(
        subject_seed,
        calib_postures,
        held_out_postures,
        &forest,
        tracked_cache.as_deref(),
    )
    .expect("the chain's sessions");
    let (calib, calib_tracked) = (c.truth, c.tracked);
    let (held_out, held_tracked) = (h.truth, h.tracked);
    let held_err = joint_errors(&held_out, &held_tracked);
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
            match fit(c, pc, dc, robust) {
                Ok((model, id)) => {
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
        if let Some(body) = BodyMeasurements::from_posed_ticks(&ph.ticks) {
            for table in [Table::Winter, Table::DeLeva(Some(Sex::Male))] {
                let e = Estimator::literature(table, &body, held_out.header.subject.height_m)
                    .expect("literature model");
                let r = validate(e.name, &dh.postures, |pose| e.centre_of_mass(pose));
                report(&format!("{label}: {}", table.name()), &r);
            }
        }
    }
    if diagnose {
        let sessions = Sessions {
            calib: &calib,
            held_out: &held_out,
            calib_tracked: &calib_tracked,
            held_tracked: &held_tracked,
        };
        diagnostics(&settings, &sessions, &estimators);
    }
}

/// The simulated sessions and their tracked copies.
struct Sessions<'a> {
    calib: &'a SimulatedSession,
    held_out: &'a SimulatedSession,
    calib_tracked: &'a SimulatedSession,
    held_tracked: &'a SimulatedSession,
}

/// The tracked session with the true joints `joints` (canonical indices) in every frame.
fn substituted(
    tracked: &SimulatedSession,
    truth: &SimulatedSession,
    joints: &[usize],
) -> SimulatedSession {
    let by_t = frames_by_time(truth);
    let mut out = SimulatedSession {
        header: tracked.header.clone(),
        records: tracked.records.clone(),
        truth: tracked.truth.clone(),
    };
    for r in &mut out.records {
        let Record::Skeleton(f) = r else { continue };
        let Some(g) = by_t.get(&f.t.to_bits()) else {
            continue;
        };
        for &j in joints {
            f.joints[j] = g.joints[j];
            f.confidence[j] = g.joints[j].map(|_| 1.0);
        }
    }
    out
}

const GROUPS: [(&str, &[usize]); 13] = [
    ("none (the tracked chain)", &[]),
    ("head, neck, torso", &[0, 1, 2]),
    ("shoulders", &[3, 6]),
    ("elbows", &[4, 7]),
    ("hands", &[5, 8]),
    ("hips", &[9, 12]),
    ("knees", &[10, 13]),
    ("feet", &[11, 14]),
    ("left leg", &[9, 10, 11]),
    ("right leg", &[12, 13, 14]),
    ("arms (shoulders to hands)", &[3, 4, 5, 6, 7, 8]),
    ("legs (hips to feet)", &[9, 10, 11, 12, 13, 14]),
    (
        "all 15",
        &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14],
    ),
];

/// The true posture (label, stance) that overlaps a found posture's span most.
fn posture_label(truth: &SimulatedSession, t0: f64, t1: f64) -> (String, String) {
    truth
        .truth
        .postures
        .iter()
        .map(|p| (p, (t1.min(p.t_end) - t0.max(p.t_start)).max(0.0)))
        .filter(|(_, o)| *o > 0.0)
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(p, _)| (format!("{} {}", p.index, p.label), p.stance.clone()))
        .unwrap_or_else(|| ("?".into(), "?".into()))
}

fn diagnostics(settings: &AnalysisSettings, s: &Sessions, estimators: &[bool]) {
    let analyse = |x: &SimulatedSession| x.analyse(settings).expect("processing");
    println!(
        "\nOracle substitution: the true joints of one group put into both tracked sessions \
         (every tracked frame), the SESC identified and validated again:\n"
    );
    let names: Vec<&str> = estimators
        .iter()
        .map(|&r| if r { "map-robust" } else { "paper" })
        .collect();
    let head: Vec<String> = names
        .iter()
        .map(|n| format!("{n} rmse | {n} AP | {n} ML"))
        .collect();
    println!(
        "| true joints put in | calibration postures | held-out postures | {} |",
        head.join(" | ")
    );
    println!("|---|---|---|{}", "---|---|---|".repeat(names.len()));
    for (name, joints) in GROUPS {
        let c = substituted(s.calib_tracked, s.calib, joints);
        let h = substituted(s.held_tracked, s.held_out, joints);
        let (pc, dc) = analyse(&c);
        let (_, dh) = analyse(&h);
        let mut cells = Vec::new();
        for &robust in estimators {
            match fit(s.calib, &pc, &dc, robust) {
                Ok((model, id)) => {
                    let r = validate("sesc", &dh.postures, |pose| {
                        model.centre_of_mass(pose, &id.parameters_m)
                    });
                    cells.push(format!(
                        "{:.1} | {:.1} | {:.1}",
                        r.rmse_mm, r.ap_rmse_mm, r.ml_rmse_mm
                    ));
                }
                Err(_) => cells.push("failed | | ".into()),
            }
        }
        println!(
            "| {name} | {} | {} | {} |",
            dc.postures.len(),
            dh.postures.len(),
            cells.join(" | ")
        );
    }

    // the postures one by one, map-robust (or the one estimator asked for)
    let robust = estimators.last().copied().unwrap_or(true);
    let (pc, dc) = analyse(s.calib_tracked);
    let Ok((model, id)) = fit(s.calib, &pc, &dc, robust) else {
        println!("\nidentification failed: no per-posture table");
        return;
    };
    for (session_name, truth, tracked, (pt, dt)) in [
        (
            "calibration (in sample)",
            s.calib,
            s.calib_tracked,
            (pc.clone(), dc.clone()),
        ),
        (
            "held-out",
            s.held_out,
            s.held_tracked,
            analyse(s.held_tracked),
        ),
    ] {
        let (ptrue, _) = analyse(truth);
        let true_by_k: HashMap<i64, &sesc::analysis::Tick> =
            ptrue.ticks.iter().map(|t| (t.k, t)).collect();
        let _ = tracked;
        println!(
            "\n{session_name} postures, SESC {} of the tracked calibration: error = estimate − CoP \
             (ML board x, AP board y, mm); of it, \"pose\" = the estimate on the tracked mean pose \
             − on the true mean pose of the same ticks (same parameters); then the tracked − true \
             lateral (board x) offset of joints, mm, mean over the posture's ticks:\n",
            if robust { "map-robust" } else { "paper" }
        );
        println!(
            "| posture | stance | ML | AP | pose ML | pose AP | hip c. | hip L | hip R | \
             sh. c. | knee L | knee R | foot L | foot R | elbow L | elbow R | hand L | hand R | \
             sh. L x | sh. R x | sh. L z | sh. R z | neck z | hip L z | hip R z | true sh. L − neck z | true sh. L − neck x |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        let r = validate("sesc", &dt.postures, |pose| {
            model.centre_of_mass(pose, &id.parameters_m)
        });
        let mut sums = [0.0f64; 4];
        for (p, e) in dt.postures.iter().zip(&r.per_posture) {
            let (label, stance) = posture_label(truth, p.t_start, p.t_end);
            let ticks: Vec<(&sesc::analysis::Tick, &sesc::analysis::Tick)> = pt
                .ticks
                .iter()
                .filter(|t| t.t >= p.t_start - 1e-9 && t.t <= p.t_end + 1e-9)
                .filter_map(|t| true_by_k.get(&t.k).map(|u| (t, *u)))
                .collect();
            let true_mean = BodyPose::mean(ticks.iter().filter_map(|(_, u)| u.pose.as_ref()));
            let pose_err = true_mean.map(|m| {
                (model.centre_of_mass(&p.mean_pose, &id.parameters_m)
                    - model.centre_of_mass(&m, &id.parameters_m))
                    * 1000.0
            });
            let lateral = |f: &dyn Fn(&sesc::analysis::Tick) -> Option<f64>| -> String {
                let v: Vec<f64> = ticks
                    .iter()
                    .filter_map(|(a, b)| Some(f(a)? - f(b)?))
                    .collect();
                if v.is_empty() {
                    "-".into()
                } else {
                    format!("{:.0}", v.iter().sum::<f64>() / v.len() as f64 * 1000.0)
                }
            };
            let jx = |j: usize| move |t: &sesc::analysis::Tick| t.joints[j].map(|p| p.x);
            // a true quantity, mm, mean over the posture's ticks
            let abs = |f: &dyn Fn(&sesc::analysis::Tick) -> Option<f64>| -> String {
                let v: Vec<f64> = ticks.iter().filter_map(|(_, b)| f(b)).collect();
                if v.is_empty() {
                    "-".into()
                } else {
                    format!("{:.0}", v.iter().sum::<f64>() / v.len() as f64 * 1000.0)
                }
            };
            let jz = |j: usize| move |t: &sesc::analysis::Tick| t.joints[j].map(|p| p.z);
            let cx = |a: usize, b: usize| {
                move |t: &sesc::analysis::Tick| Some(0.5 * (t.joints[a]?.x + t.joints[b]?.x))
            };
            let (pml, pap) = pose_err.map_or((f64::NAN, f64::NAN), |v| (v.x, v.y));
            sums[0] += e.error_mm[0].powi(2);
            sums[1] += e.error_mm[1].powi(2);
            sums[2] += pml.powi(2);
            sums[3] += pap.powi(2);
            println!(
                "| {label} | {stance} | {:.1} | {:.1} | {pml:.1} | {pap:.1} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                e.error_mm[0],
                e.error_mm[1],
                lateral(&cx(9, 12)),
                lateral(&jx(9)),
                lateral(&jx(12)),
                lateral(&cx(3, 6)),
                lateral(&jx(10)),
                lateral(&jx(13)),
                lateral(&jx(11)),
                lateral(&jx(14)),
                lateral(&jx(4)),
                lateral(&jx(7)),
                lateral(&jx(5)),
                lateral(&jx(8)),
                lateral(&jx(3)),
                lateral(&jx(6)),
                lateral(&jz(3)),
                lateral(&jz(6)),
                lateral(&jz(1)),
                lateral(&jz(9)),
                lateral(&jz(12)),
                abs(&|t| Some(t.joints[3]?.z - t.joints[1]?.z)),
                abs(&|t| Some(t.joints[3]?.x - t.joints[1]?.x)),
            );
        }
        let n = dt.postures.len().max(1) as f64;
        println!(
            "| rms | | {:.1} | {:.1} | {:.1} | {:.1} | | | | | | | | | | | | |",
            (sums[0] / n).sqrt(),
            (sums[1] / n).sqrt(),
            (sums[2] / n).sqrt(),
            (sums[3] / n).sqrt()
        );
        // the pose's ML error term by term of C = d1 + B·R: (tracked − true) × the parameter,
        // with the true parameters (what the tracking error does) and the identified ones
        let truth_r = truth.truth.reduced_parameters_m;
        let mut true_params = vec![0.0; model.parameter_count()];
        true_params[..7].copy_from_slice(&truth_r);
        println!(
            "\nThe same postures' pose ML error (mm) term by term, (tracked − true mean pose) × \
             parameter; true parameters {:?} mm, identified {:?} mm:\n",
            truth_r.map(|v| (v * 1000.0).round()),
            id.parameters_m
                .iter()
                .map(|v| (v * 1000.0).round())
                .collect::<Vec<_>>()
        );
        println!(
            "| posture | params | d1 | r1x | r1y | r1z | r2 upper arms | r3 forearms | r6 thighs | \
             r7 shanks | sum |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|---|");
        for p in &dt.postures {
            let (label, _) = posture_label(truth, p.t_start, p.t_end);
            let ticks: Vec<&sesc::analysis::Tick> = pt
                .ticks
                .iter()
                .filter(|t| t.t >= p.t_start - 1e-9 && t.t <= p.t_end + 1e-9)
                .filter_map(|t| true_by_k.get(&t.k).copied())
                .collect();
            let Some(tm) = BodyPose::mean(ticks.iter().filter_map(|u| u.pose.as_ref())) else {
                continue;
            };
            let (bt, bu) = (model.regressor(&p.mean_pose), model.regressor(&tm));
            for (which, params) in [("true", &true_params), ("identified", &id.parameters_m)] {
                let mut cells = vec![(p.mean_pose.hip_centre_m.x - tm.hip_centre_m.x) * 1000.0];
                for (i, v) in params.iter().enumerate().take(7) {
                    cells.push((bt[(0, i)] - bu[(0, i)]) * v * 1000.0);
                }
                let sum: f64 = cells.iter().sum();
                let cells: Vec<String> = cells.iter().map(|v| format!("{v:.1}")).collect();
                println!("| {label} | {which} | {} | {sum:.1} |", cells.join(" | "));
            }
        }
    }
}

//! The whole chain on rendered depth (issue 13, item 4; docs/tracker.md, "The whole chain"):
//! a simulated subject's sessions with exact joints (the board's, the accelerometer's and the
//! sway's errors on) → each skeleton posed as a capsule body and ray-cast to Kinect depth with
//! noise → the built-in depth tracker (forest, joints, fit) → skeleton frames in place of the
//! true ones. Shared by `examples/tracker_chain.rs` (the chain's diagnosis) and
//! `examples/accuracy.rs` (its columns of the accuracy table), with a cache of the tracked
//! frames so a second run does not render and track again.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use depth_tracker::{Forest, Tracker, TrackerSettings};
use kinect_v1::render::{render_raw, Pose, RenderOptions};

use crate::daemon::sources::kinect::skeleton_frame;
use crate::recording::{Record, SkeletonFrame};
use crate::simulate::{simulate, NoiseConfig, SimulatedSession, SimulationConfig};

const GRAVITY_MPS2: f64 = 9.80665;

/// The chain's calibration session seed (the subject is `subject_seed`).
pub const CALIBRATION_SEED: u64 = 11;
/// The chain's held-out (validation) session seed.
pub const VALIDATION_SEED: u64 = 12;

/// Errors of the board, the accelerometer and the subject's sway; none on the joints (the
/// depth tracker brings its own; the accuracy table's "exact joints" use the same).
pub fn depth_chain_noise() -> NoiseConfig {
    NoiseConfig {
        segment_bias: None,
        surface_bias: None,
        posture_error: None,
        frame_noise: None,
        dropouts: None,
        ..NoiseConfig::realistic()
    }
}

/// One of the chain's sessions: `postures` postures of subject `subject_seed`, session `seed`,
/// [`depth_chain_noise`].
pub fn config(seed: u64, subject_seed: u64, postures: usize) -> SimulationConfig {
    let mut c = SimulationConfig::new(seed);
    c.subject_seed = subject_seed;
    c.postures = postures;
    c.noise = depth_chain_noise();
    c
}

/// The cache file name of a session's tracked frames (`tracked_cached`'s `name`).
pub fn cache_name(subject_seed: u64, seed: u64, postures: usize) -> String {
    format!("subject{subject_seed}_session{seed}_{postures}")
}

/// How the chain renders a session's depth: from its camera, with the sensor's noise and
/// dropout.
pub fn render_options(s: &SimulatedSession) -> Result<RenderOptions, String> {
    let camera = s
        .header
        .camera
        .pose_in_board
        .ok_or("the session has no camera pose to render from")?;
    Ok(RenderOptions {
        noise_sigma_raw: 0.5,
        dropout: 0.02,
        gravity_mps2: camera.gravity_in_camera(GRAVITY_MPS2),
        ..RenderOptions::default()
    })
}

/// The depth image the chain tracks for the session's `k`-th skeleton frame (counted from 1),
/// with the true pose it was rendered from: every other frame (15 Hz, the pipeline's rate),
/// and only a complete one.
pub fn depth_of(k: u64, f: &SkeletonFrame, options: &RenderOptions) -> Option<(Pose, Vec<u16>)> {
    if k % 2 == 1 || !f.joints[..15].iter().all(Option::is_some) {
        return None;
    }
    let pose = Pose {
        joints: std::array::from_fn(|j| f.joints[j].unwrap_or_default()),
    };
    let raw = render_raw(&pose, options, k);
    Some((pose, raw))
}

/// The session with every other skeleton frame (15 Hz, the pipeline's rate) replaced by what
/// the tracker sees in its rendered depth image.
pub fn tracked(s: &SimulatedSession, forest: &Arc<Forest>) -> Result<SimulatedSession, String> {
    let options = render_options(s)?;
    let mut tracker = Tracker::new(forest.clone(), TrackerSettings::default());
    tracker.push_accel(options.gravity_mps2);
    let mut out = SimulatedSession {
        header: s.header.clone(),
        records: Vec::with_capacity(s.records.len()),
        truth: s.truth.clone(),
    };
    let mut k = 0u64;
    for r in &s.records {
        match r {
            Record::Skeleton(f) => {
                k += 1;
                let Some((_, raw)) = depth_of(k, f, &options) else {
                    continue;
                };
                let t = tracker.track(&raw, f.t);
                if let Some(est) = &t.skeleton {
                    let frame = skeleton_frame(f.t, est);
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
    Ok(out)
}

/// The digest of the tracker's and the renderer's sources this build was made from (`build.rs`).
pub const TRACKER_DIGEST: &str = env!("SESC_CHAIN_TRACKER_DIGEST");

/// The first line of a tracked-frames file: what tracked them (the tracker's digest) and from
/// what (a digest of the true skeleton frames), so a file from another build of the tracker
/// or another simulation is tracked again instead of read back.
fn cache_header(truth: &SimulatedSession) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: f64| {
        for b in x.to_bits().to_le_bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    };
    for r in &truth.records {
        if let Record::Skeleton(f) = r {
            eat(f.t);
            f.joints.iter().flatten().flatten().for_each(|&c| eat(c));
        }
    }
    format!("# sesc tracked frames; tracker {TRACKER_DIGEST}; truth {h:016x}")
}

/// The tracked skeleton frames of a session: [`cache_header`]'s line of `truth`, then one line
/// per frame: `t`, then per canonical joint `x y z confidence` or `-` (f64 written to
/// round-trip exactly).
pub fn save_tracked(
    path: &Path,
    truth: &SimulatedSession,
    tracked: &SimulatedSession,
) -> std::io::Result<()> {
    let mut text = cache_header(truth);
    text.push('\n');
    for r in &tracked.records {
        let Record::Skeleton(f) = r else { continue };
        text.push_str(&format!("{:?}", f.t));
        for j in 0..15 {
            match f.joints[j] {
                Some(p) => text.push_str(&format!(
                    " {:?} {:?} {:?} {:?}",
                    p[0],
                    p[1],
                    p[2],
                    f.confidence[j].unwrap_or(f64::NAN)
                )),
                None => text.push_str(" -"),
            }
        }
        text.push('\n');
    }
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)
}

/// [`save_tracked`]'s file put in place of the session's skeleton frames; `None` if it cannot
/// be read, was tracked by another build of the tracker or from other true frames, or does not
/// fit the session.
pub fn load_tracked(path: &Path, s: &SimulatedSession) -> Option<SimulatedSession> {
    let text = std::fs::read_to_string(path).ok()?;
    let mut lines = text.lines();
    if lines.next()? != cache_header(s) {
        return None;
    }
    let mut frames: HashMap<u64, SkeletonFrame> = HashMap::new();
    for line in lines {
        let mut it = line.split_whitespace();
        let t: f64 = it.next()?.parse().ok()?;
        let mut f = SkeletonFrame::empty(t);
        for j in 0..15 {
            let x = it.next()?;
            if x == "-" {
                continue;
            }
            let x: f64 = x.parse().ok()?;
            let y: f64 = it.next()?.parse().ok()?;
            let z: f64 = it.next()?.parse().ok()?;
            let c: f64 = it.next()?.parse().ok()?;
            f.joints[j] = Some([x, y, z]);
            f.confidence[j] = c.is_finite().then_some(c);
        }
        frames.insert(t.to_bits(), f);
    }
    let n = frames.len();
    let mut out = SimulatedSession {
        header: s.header.clone(),
        records: Vec::with_capacity(s.records.len()),
        truth: s.truth.clone(),
    };
    for r in &s.records {
        match r {
            Record::Skeleton(f) => {
                if let Some(g) = frames.remove(&f.t.to_bits()) {
                    out.records.push(Record::Skeleton(Box::new(g)));
                }
            }
            other => out.records.push(other.clone()),
        }
    }
    // every saved frame at one of the session's frame times, or it is another session's
    (frames.is_empty() && n > 0).then_some(out)
}

/// [`tracked`], or its saved frames from `cache` (saved there after tracking). `forest` is
/// called only when the session has to be tracked (loading the trees takes seconds). A file
/// saved by another build of the tracker or renderer, or from other true frames, is tracked
/// again and overwritten.
pub fn tracked_cached(
    s: &SimulatedSession,
    forest: &dyn Fn() -> Result<Arc<Forest>, String>,
    cache: Option<&Path>,
    name: &str,
) -> Result<SimulatedSession, String> {
    let path = cache.map(|d| d.join(format!("{name}.txt")));
    if let Some(p) = &path {
        if let Some(out) = load_tracked(p, s) {
            eprintln!("tracked frames of {name} read from {}", p.display());
            return Ok(out);
        }
        if p.exists() {
            eprintln!(
                "{} is of another tracker build or simulation (this tracker: {TRACKER_DIGEST}): tracking again",
                p.display()
            );
        }
    }
    let out = tracked(s, &forest()?)?;
    if let Some(p) = &path {
        if let Err(e) = std::fs::create_dir_all(p.parent().unwrap_or(Path::new(".")))
            .and_then(|()| save_tracked(p, s, &out))
        {
            eprintln!("could not save the tracked frames to {}: {e}", p.display());
        }
    }
    Ok(out)
}

/// One of the chain's sessions: its configuration, the simulated session (true joints) and
/// its tracked copy.
pub struct ChainSession {
    pub config: SimulationConfig,
    pub truth: SimulatedSession,
    pub tracked: SimulatedSession,
}

/// The chain's calibration ([`CALIBRATION_SEED`], `calibration_postures`) and validation
/// ([`VALIDATION_SEED`], `validation_postures`) sessions of `subject_seed`, simulated and
/// tracked (or read back from `cache`).
pub fn sessions(
    subject_seed: u64,
    calibration_postures: usize,
    validation_postures: usize,
    forest: &dyn Fn() -> Result<Arc<Forest>, String>,
    cache: Option<&Path>,
) -> Result<[ChainSession; 2], String> {
    let one = |seed: u64, postures: usize| -> Result<ChainSession, String> {
        let config = config(seed, subject_seed, postures);
        let truth = simulate(&config).map_err(|e| format!("simulation: {e}"))?;
        let name = cache_name(subject_seed, seed, postures);
        let tracked = tracked_cached(&truth, forest, cache, &name)?;
        Ok(ChainSession {
            config,
            truth,
            tracked,
        })
    };
    Ok([
        one(CALIBRATION_SEED, calibration_postures)?,
        one(VALIDATION_SEED, validation_postures)?,
    ])
}

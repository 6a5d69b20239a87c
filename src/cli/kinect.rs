//! The Kinect's offline tools: `sesc render-fakenect` (a synthetic depth recording of a posed
//! body, in the format Debian's fake libfreenect plays) and `sesc track` (the built-in
//! depth tracker over such a recording, written as skeleton records).

use std::path::{Path, PathBuf};

use kinect_v1::render::{render_fakenect_dir, Pose, RenderOptions, TRUTH_FILE};
use kinect_v1::Intrinsics;
use sesc::recording::{CameraPose, Record, RecordingReader, SkeletonFrame};

use super::CliResult;

/// Standard gravity (m/s²), as libfreenect converts counts.
const GRAVITY_MPS2: f64 = 9.80665;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum Scenario {
    /// Quiet standing (no motion).
    Standing,
    /// Standing with a slow antero-posterior sway about the ankles (±3°, 0.25 Hz) and the
    /// arms raised forward and lowered.
    Sway,
}

#[derive(clap::Args, Debug)]
#[command(after_help = "Examples:\n  \
sesc render-fakenect depth/ --scenario sway --seconds 5\n  \
sesc simulate --seed 1 --noise none -o sim.jsonl && sesc render-fakenect depth/ --from sim.jsonl --seconds 20\n\
Play it through the real driver code with Debian's fake library:\n  \
fakenect depth/ sesc record --kinect --seconds 5 -o rec.jsonl\n\
The true joints of every frame are in DIR/sesc-truth.json.")]
pub struct RenderArgs {
    /// The fakenect directory to write (INDEX.txt, depth .pgm, accelerometer .dump).
    #[arg(value_name = "DIR")]
    pub output: PathBuf,
    /// Pose the body from a recording's skeleton frames (all 15 canonical joints, camera
    /// frame) instead of a built-in scenario; its header's camera pose sets the floor.
    #[arg(long, value_name = "REC")]
    pub from: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "standing")]
    pub scenario: Scenario,
    /// Length of the recording (s). With --from, from the recording's first skeleton.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// Frames per second (the Kinect gives 30).
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Built-in scenarios: the feet's distance from the camera (m).
    #[arg(long, default_value_t = 2.5)]
    pub distance_m: f64,
    /// Built-in scenarios: the camera's optical centre above the floor (m).
    #[arg(long, default_value_t = 0.8)]
    pub camera_height_m: f64,
    /// Built-in scenarios: the camera pitched down by this angle (degrees).
    #[arg(long, default_value_t = 0.0)]
    pub pitch_degs: f64,
    /// Gaussian noise on the raw disparity before rounding (raw units; 0.5 is realistic).
    #[arg(long, default_value_t = 0.5)]
    pub noise_sigma_raw: f64,
    /// Share of returns dropped to "no value".
    #[arg(long, default_value_t = 0.02)]
    pub dropout: f64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

fn check_positive(name: &str, v: f64) -> CliResult<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!("{name} must be a positive number, not {v}").into())
    }
}

/// Rotation of `p` about the camera's x axis by `a` radians (positive tips +y towards +z).
fn rotate_x(p: [f64; 3], a: f64) -> [f64; 3] {
    let (s, c) = a.sin_cos();
    [p[0], c * p[1] - s * p[2], s * p[1] + c * p[2]]
}

/// The frames of a built-in scenario, in a level camera's frame, then pitched.
fn scenario_poses(args: &RenderArgs, n: usize) -> Vec<Pose> {
    let base = Pose::standing(args.distance_m, args.camera_height_m);
    let pitch = args.pitch_degs.to_radians();
    (0..n)
        .map(|i| {
            let t = i as f64 / args.fps;
            let mut pose = base;
            if args.scenario == Scenario::Sway {
                use kinect_v1::render::Joint as J;
                // arms: raise forward and lower, a 4 s cycle
                let lift = 0.5 * (1.0 - (std::f64::consts::TAU * t / 4.0).cos()) * 1.2;
                for (sh, el, ha) in [
                    (J::LeftShoulder, J::LeftElbow, J::LeftHand),
                    (J::RightShoulder, J::RightElbow, J::RightHand),
                ] {
                    let s = pose[sh];
                    for j in [el, ha] {
                        let d = [pose[j][0] - s[0], pose[j][1] - s[1], pose[j][2] - s[2]];
                        // the subject faces −z: raising forward turns −y towards −z
                        let r = rotate_x(d, lift);
                        pose[j] = [s[0] + r[0], s[1] + r[1], s[2] + r[2]];
                    }
                }
                // whole-body sway about the ankles
                let sway = 3f64.to_radians() * (std::f64::consts::TAU * 0.25 * t).sin();
                let ankle = pose[J::LeftFoot];
                for j in &mut pose.joints {
                    let d = [j[0] - ankle[0], j[1] - ankle[1], j[2] - ankle[2]];
                    let r = rotate_x(d, sway);
                    *j = [ankle[0] + r[0], ankle[1] + r[1], ankle[2] + r[2]];
                }
            }
            for j in &mut pose.joints {
                *j = rotate_x(*j, -pitch);
            }
            pose
        })
        .collect()
}

/// Poses from a recording's skeleton frames, linearly interpolated at `fps`.
fn recording_poses(path: &Path, args: &RenderArgs) -> CliResult<(Vec<Pose>, Option<CameraPose>)> {
    let reader = RecordingReader::open(path)?;
    let camera = reader.header().camera.pose_in_board;
    let mut frames: Vec<SkeletonFrame> = Vec::new();
    for r in reader.merged() {
        if let Record::Skeleton(s) = r? {
            if s.joints[..15].iter().all(Option::is_some) {
                frames.push(s);
            }
        }
    }
    let Some(first) = frames.first() else {
        return Err(format!(
            "{}: no skeleton frame with all 15 canonical joints",
            path.display()
        )
        .into());
    };
    let t0 = first.t;
    let n = (args.seconds * args.fps).round() as usize;
    let mut poses = Vec::with_capacity(n);
    let mut k = 0;
    for i in 0..n {
        let t = t0 + i as f64 / args.fps;
        while k + 1 < frames.len() && frames[k + 1].t <= t {
            k += 1;
        }
        if k + 1 >= frames.len() {
            break;
        }
        let (a, b) = (&frames[k], &frames[k + 1]);
        let w = if b.t > a.t {
            ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let mut pose = Pose {
            joints: [[0.0; 3]; 15],
        };
        for j in 0..15 {
            let (pa, pb) = (
                a.joints[j].unwrap_or_default(),
                b.joints[j].unwrap_or_default(),
            );
            pose.joints[j] = [0, 1, 2].map(|c| pa[c] + w * (pb[c] - pa[c]));
        }
        poses.push(pose);
    }
    Ok((poses, camera))
}

pub fn run_render(args: RenderArgs) -> CliResult<()> {
    check_positive("--fps", args.fps)?;
    check_positive("--seconds", args.seconds)?;
    if !(0.0..1.0).contains(&args.dropout) || args.noise_sigma_raw.is_nan() {
        return Err("--dropout must be in [0, 1) and --noise-sigma-raw a number".into());
    }
    let mut options = RenderOptions {
        intrinsics: Intrinsics::BURRUS_DEPTH,
        noise_sigma_raw: args.noise_sigma_raw.max(0.0),
        dropout: args.dropout,
        seed: args.seed,
        frame_interval_s: 1.0 / args.fps,
        ..RenderOptions::default()
    };
    let poses = match &args.from {
        Some(path) => {
            let (poses, camera) = recording_poses(path, &args)?;
            if let Some(c) = camera {
                // gravity (board −z) seen in the camera frame: Rᵀ·(0, 0, −g)
                let r = c.rotation;
                options.gravity_mps2 = [0, 1, 2].map(|i| -GRAVITY_MPS2 * r[2][i]);
            }
            poses
        }
        None => {
            let n = (args.seconds * args.fps).round().max(1.0) as usize;
            let pitch = args.pitch_degs.to_radians();
            options.gravity_mps2 = rotate_x([0.0, -GRAVITY_MPS2, 0.0], -pitch);
            scenario_poses(&args, n)
        }
    };
    if poses.is_empty() {
        return Err("nothing to render (the recording is shorter than one frame)".into());
    }
    let started = std::time::Instant::now();
    let rec = render_fakenect_dir(&args.output, &poses, &options)
        .map_err(|e| format!("{}: {e}", args.output.display()))?;
    eprintln!(
        "{}: {} frames at {} fps rendered in {:.1} s (truth in {})",
        args.output.display(),
        rec.frames.len(),
        args.fps,
        started.elapsed().as_secs_f64(),
        args.output.join(TRUTH_FILE).display()
    );
    Ok(())
}

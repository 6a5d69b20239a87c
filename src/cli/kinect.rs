//! The Kinect's offline tools: `sesc render-fakenect` (a synthetic depth recording of a posed
//! body, in the format Debian's fake libfreenect plays) and `sesc track` (the built-in
//! depth tracker over such a recording, written as skeleton records).

use std::path::{Path, PathBuf};

use kinect_v1::render::{
    render_fakenect_dir, Artefacts, Pose, RenderOptions, Scene, SceneChoice, TRUTH_FILE,
};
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
    /// frame) instead of a built-in scenario. The room is fixed by its header's
    /// `camera.pose_in_board`: the floor and the board (its real size, on the floor, centred at
    /// the board frame's origin) stay put whatever the feet do.
    #[arg(long, value_name = "REC")]
    pub from: Option<PathBuf>,
    /// The built-in scenario: standing still, or swaying.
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
    /// Seed of the sensor noise and dropouts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// With --from: render the floor without the board.
    #[arg(long)]
    pub no_board: bool,
    /// Add the Kinect v1's artefacts: the IR shadow band (projector 7.5 cm to the camera's
    /// −x), lost and flying pixels at depth edges, holes, depth noise σ = 1.425e-3·z² m
    /// (Khoshelham & Oude Elberink 2012). The --no-* flags switch single ones off again.
    #[arg(long)]
    pub kinect_artefacts: bool,
    /// With --kinect-artefacts: without the IR shadow band.
    #[arg(long, requires = "kinect_artefacts")]
    pub no_shadow: bool,
    /// With --kinect-artefacts: without the lost and flying pixels at depth edges.
    #[arg(long, requires = "kinect_artefacts")]
    pub no_edge_artefacts: bool,
    /// With --kinect-artefacts: without the holes.
    #[arg(long, requires = "kinect_artefacts")]
    pub no_holes: bool,
    /// With --kinect-artefacts: without the z² depth noise.
    #[arg(long, requires = "kinect_artefacts")]
    pub no_z2_noise: bool,
}

/// The artefacts the flags ask for.
fn artefacts(args: &RenderArgs) -> Artefacts {
    if !args.kinect_artefacts {
        return Artefacts::NONE;
    }
    let mut a = Artefacts::KINECT_V1;
    if args.no_shadow {
        a.projector_x_m = None;
    }
    if args.no_edge_artefacts {
        a.edge_dropout = 0.0;
        a.flying = 0.0;
    }
    if args.no_holes {
        a.holes_per_frame = 0;
    }
    if args.no_z2_noise {
        a.noise_z2_per_m = 0.0;
    }
    a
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
                frames.push(*s);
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
        artefacts: artefacts(&args),
        ..RenderOptions::default()
    };
    let poses = match &args.from {
        Some(path) => {
            let (poses, camera) = recording_poses(path, &args)?;
            match camera {
                Some(c) => {
                    options.gravity_mps2 = c.gravity_in_camera(GRAVITY_MPS2);
                    options.scene = SceneChoice::Fixed(Scene::from_pose_in_board(
                        c.rotation,
                        c.translation_m,
                        !args.no_board,
                    ));
                }
                None => eprintln!(
                    "{}: no camera.pose_in_board in the header: the board is placed under \
                     the feet of every frame",
                    path.display()
                ),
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

#[derive(clap::Args, Debug)]
#[command(after_help = "Example:\n  \
sesc render-fakenect depth/ --scenario sway --seconds 5 && sesc track depth/ -o skel.jsonl\n\
When DIR holds the renderer's sesc-truth.json, the per-joint error against it is printed.\n\
The camera pose in the header is the one worked out from the scene (gravity, floor, board).")]
pub struct TrackArgs {
    /// The fakenect recording directory (INDEX.txt and its files).
    #[arg(value_name = "FAKENECT_DIR")]
    pub input: PathBuf,
    /// The recording to write: skeleton and accel records (.jsonl or .jsonl.zst).
    #[arg(short, long, value_name = "REC")]
    pub output: PathBuf,
    /// The daemon's configuration: its [kinect] section (forest_dir, accel_axes, tracker).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The forest's directory (overrides kinect.forest_dir).
    #[arg(long, value_name = "DIR")]
    pub forest: Option<PathBuf>,
}

/// The `[kinect]` settings of the daemon's configuration `config` (defaults without one), with
/// `--forest` (else `$SESC_FOREST_DIR`) overriding `kinect.forest_dir`, the forest cached in
/// the user's cache directory unless the configuration names one, checked: what `sesc track`
/// and `sesc record --kinect` run the tracker with.
pub fn kinect_settings(
    config: Option<&Path>,
    forest: Option<&Path>,
) -> CliResult<sesc::daemon::sources::kinect::KinectSettings> {
    let mut settings = match config {
        Some(p) => sesc::daemon::run::load_config(Some(p), &Default::default())?.kinect,
        None => sesc::daemon::sources::kinect::KinectSettings::default(),
    };
    let from_env = std::env::var_os("SESC_FOREST_DIR").filter(|d| !d.is_empty());
    if let Some(f) = forest
        .map(Path::to_path_buf)
        .or(from_env.map(PathBuf::from))
    {
        settings.forest_dir = f;
    }
    if settings.forest_cache_dir.is_none() {
        settings.forest_cache_dir = user_cache_dir();
    }
    settings.check()?;
    Ok(settings)
}

/// `$XDG_CACHE_HOME/sesc`, else `~/.cache/sesc`; none without either (the forest is then
/// parsed at every start).
fn user_cache_dir() -> Option<PathBuf> {
    let nonempty = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    nonempty("XDG_CACHE_HOME")
        .or_else(|| nonempty("HOME").map(|h| h.join(".cache")))
        .map(|d| d.join("sesc"))
}

/// Per-joint errors against the renderer's truth.
#[derive(Default)]
struct JointErrors {
    sum_sq: [f64; 15],
    max: [f64; 15],
    n: [usize; 15],
    missing: [usize; 15],
}

pub fn run_track(args: TrackArgs) -> CliResult<()> {
    use depth_tracker::Tracker;
    use kinect_v1::fakenect_dir::{FakenectDir, FakenectRecord};
    use kinect_v1::render::RenderedRecording;
    use sesc::daemon::sources::kinect::skeleton_frame;
    use sesc::recording::{AccelSample, Header, RecordingWriter};

    let settings = kinect_settings(args.config.as_deref(), args.forest.as_deref())?;
    // The input first: a wrong directory is said at once, not after loading the forest.
    let dir = FakenectDir::open(&args.input, settings.axis_map())?;
    let started = std::time::Instant::now();
    let forest = std::sync::Arc::new(settings.load_forest()?);
    eprintln!("forest loaded in {:.1} s", started.elapsed().as_secs_f64());
    let truth: Option<RenderedRecording> = std::fs::read(args.input.join(TRUTH_FILE))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    let mut tracker = Tracker::new(forest, settings.tracker.clone());
    let mut records: Vec<Record> = Vec::new();
    let mut camera = None;
    let mut t0: Option<f64> = None;
    let mut frames = 0usize;
    let mut tracked = 0usize;
    let mut errors = JointErrors::default();
    let track_started = std::time::Instant::now();
    for r in dir {
        let r = r?;
        let t = r.time_s() - *t0.get_or_insert(r.time_s());
        match r {
            FakenectRecord::Accel { mps2, .. } => {
                tracker.push_accel(mps2);
                records.push(Record::Accel(AccelSample {
                    t,
                    mps2,
                    device_t: None,
                }));
            }
            FakenectRecord::Depth { raw, timestamp, .. } => {
                let out = tracker.track(&raw, t);
                if let Some(c) = &out.camera {
                    camera = Some(*c);
                }
                if let Some(s) = &out.skeleton {
                    let mut f = skeleton_frame(t, s);
                    f.device_t = Some(timestamp as f64);
                    if let Some(truth) = truth.as_ref().and_then(|tr| tr.frames.get(frames)) {
                        for (i, j) in kinect_v1::render::Joint::CANONICAL.iter().enumerate() {
                            match (f.joints[i], truth.joints.get(j.name())) {
                                (Some(p), Some(q)) => {
                                    let d = ((p[0] - q[0]).powi(2)
                                        + (p[1] - q[1]).powi(2)
                                        + (p[2] - q[2]).powi(2))
                                    .sqrt();
                                    errors.sum_sq[i] += d * d;
                                    errors.max[i] = errors.max[i].max(d);
                                    errors.n[i] += 1;
                                }
                                _ => errors.missing[i] += 1,
                            }
                        }
                    }
                    records.push(Record::Skeleton(Box::new(f)));
                    tracked += 1;
                }
                frames += 1;
            }
            FakenectRecord::Rgb { .. } => {}
        }
    }
    let elapsed = track_started.elapsed().as_secs_f64();
    let mut header = Header::new();
    if let Some(c) = &camera {
        header.camera.pose_in_board = Some(c.pose);
    }
    let mut w = RecordingWriter::create(&args.output, &header)?;
    for r in &records {
        w.write(r)?;
    }
    w.finish()?;
    eprintln!(
        "{}: {tracked} skeletons from {frames} depth frames ({:.1} frames/s), written to {}",
        args.input.display(),
        frames as f64 / elapsed.max(1e-9),
        args.output.display()
    );
    match &camera {
        Some(c) => eprintln!(
            "camera: {:.3} m above the floor, pitch {:.1}°, roll {:.1}°, board {}",
            c.height_above_floor_m,
            c.pitch_degs,
            c.roll_degs,
            if c.board_found { "found" } else { "not found" }
        ),
        None => eprintln!("camera: no floor found, the header has no camera pose"),
    }
    if truth.is_some() {
        println!("joint            rms_mm  max_mm  missing");
        for (i, j) in kinect_v1::render::Joint::CANONICAL.iter().enumerate() {
            let rms = (errors.sum_sq[i] / errors.n[i].max(1) as f64).sqrt() * 1000.0;
            println!(
                "{:<16} {:>6.1} {:>7.1} {:>8}",
                j.name(),
                rms,
                errors.max[i] * 1000.0,
                errors.missing[i]
            );
        }
    }
    Ok(())
}

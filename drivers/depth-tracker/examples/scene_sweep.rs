//! The scene stage alone (floor, board, camera pose; no forest) on many rooms of the held-out
//! evaluation (`depth_tracker::heldout::draw_condition`), refitted on 8 frames of the quiet
//! posture as the tracker's estimator does (docs/tracker.md, "Fifth pass"). Per room: how
//! many refits had a board, how many a wrong one (none there, or its centre more than 5 cm or
//! its heading more than 3° off the real one), and the final camera pose's error; then the
//! summary against the goal (30 mm and 1.5°).
//!
//! ```text
//! cargo run --release -p sesc-depth-tracker --example scene_sweep -- --seeds A..B [--hidden-board]
//! ```
//! `--hidden-board`: the rooms with a board, each with the board behind the person
//! (`heldout::hide_board`); whatever board is found must be the real one.

use depth_tracker::heldout::{
    camera_pose, draw_condition, hide_board, render_options, Condition, EvalSettings,
    CAMERA_GOAL_DEG, CAMERA_GOAL_M,
};
use depth_tracker::image::{raw_to_mm_table, DepthImage};
use depth_tracker::scene::SceneEstimator;
use kinect_v1::render::render_raw;

/// Refits per room (as `tracker_heldout --scene-only`).
const REFITS: u64 = 8;
/// A found board farther than this from the real one (m, degrees) is a wrong board (as
/// `heldout::ConditionResult::wrong_board_frames`).
const WRONG_BOARD_M: f64 = 0.05;
const WRONG_BOARD_DEG: f64 = 3.0;

/// A board-frame point in the camera frame.
fn board_to_camera(c: &Condition, p: [f64; 3]) -> [f64; 3] {
    let r = &c.rotation;
    let d = [0, 1, 2].map(|i| p[i] - c.translation_m[i]);
    [0, 1, 2].map(|j| r[0][j] * d[0] + r[1][j] * d[1] + r[2][j] * d[2])
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

struct Room {
    found: usize,
    wrong: usize,
    /// The final camera pose's error (m, degrees) when a board was in use.
    camera: Option<(f64, f64)>,
}

fn run(c: &Condition) -> Room {
    let o = render_options(c, &EvalSettings::default());
    let pose = camera_pose(c, &c.postures[0].1);
    let mut est = SceneEstimator::new(o.intrinsics, Default::default());
    est.push_accel(o.gravity_mps2);
    let table = raw_to_mm_table();
    let behind = c.board_behind_m.unwrap_or(0.0);
    let centre = board_to_camera(c, [0.0, -behind, 0.0]);
    let x_true = c.rotation[0];
    let (mut found, mut wrong) = (0, 0);
    for i in 0..REFITS {
        let raw = render_raw(&pose, &o, i * 30);
        let _ = est.refit(&DepthImage::from_raw(&raw, &table));
        if let Some(b) = est.estimate().and_then(|e| e.board) {
            found += 1;
            let cos: f64 = (0..3).map(|k| b.x_axis[k] * x_true[k]).sum();
            let heading_deg = cos.clamp(-1.0, 1.0).acos().to_degrees();
            if !c.board || dist(b.center_m, centre) > WRONG_BOARD_M || heading_deg > WRONG_BOARD_DEG
            {
                wrong += 1;
            }
        }
    }
    // the true camera pose in the room's board frame (shifted back with a hidden board)
    let t_true = [
        c.translation_m[0],
        c.translation_m[1] + behind,
        c.translation_m[2],
    ];
    let camera = est.estimate().filter(|e| e.board.is_some()).map(|e| {
        let (a, b) = (&e.camera.pose.rotation, &c.rotation);
        let trace: f64 = (0..3)
            .map(|i| (0..3).map(|k| a[i][k] * b[i][k]).sum::<f64>())
            .sum();
        (
            dist(e.camera.pose.translation_m, t_true),
            ((trace - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees(),
        )
    });
    Room {
        found,
        wrong,
        camera,
    }
}

fn parse_seeds(s: &str) -> Result<Vec<u64>, String> {
    let bad = |e: std::num::ParseIntError| format!("--seeds {s}: {e}");
    if let Some((a, b)) = s.split_once("..") {
        Ok((a.parse().map_err(bad)?..b.parse().map_err(bad)?).collect())
    } else {
        s.split(',').map(|x| x.parse().map_err(bad)).collect()
    }
}

fn main() {
    let mut seeds: Vec<u64> = Vec::new();
    let mut hidden = false;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seeds" => {
                let s = args.next().unwrap_or_default();
                seeds = parse_seeds(&s).unwrap_or_else(|e| {
                    eprintln!("{e}");
                    std::process::exit(2)
                });
            }
            "--hidden-board" => hidden = true,
            other => {
                eprintln!(
                    "unknown argument {other:?}; usage: scene_sweep --seeds A..B [--hidden-board]"
                );
                std::process::exit(2)
            }
        }
    }
    if seeds.is_empty() {
        eprintln!("usage: scene_sweep --seeds A..B|A,B,C [--hidden-board]");
        std::process::exit(2)
    }
    let (mut rooms, mut with_board, mut within, mut absent, mut false_refits, mut wrong_refits) =
        (0, 0, 0, 0, 0, 0);
    let mut missed = 0;
    let mut worst: Option<(f64, f64, u64)> = None;
    let mut translations = Vec::new();
    for seed in seeds {
        let mut c = draw_condition(seed, 6);
        if hidden {
            if !c.board {
                continue;
            }
            c = hide_board(&c);
        }
        let r = run(&c);
        rooms += 1;
        wrong_refits += r.wrong;
        if !c.board {
            absent += 1;
            false_refits += r.found;
        } else if !hidden {
            with_board += 1;
            match r.camera {
                Some((t, a)) => {
                    translations.push(t);
                    if t <= CAMERA_GOAL_M && a <= CAMERA_GOAL_DEG {
                        within += 1;
                    }
                    if worst.is_none_or(|w| t > w.0) {
                        worst = Some((t, a, seed));
                    }
                }
                None => missed += 1,
            }
        }
        println!(
            "seed {seed} d {:.2} cam {:.2} pitch {:+.1} yaw {:+.1} lat {:+.2} height {:.2} bmi {:.0} board {}{}: found {}/{REFITS}, wrong {}, camera {}",
            c.distance_m,
            c.camera_height_m,
            c.pitch_up_deg,
            c.yaw_deg,
            c.lateral_m,
            c.height_m,
            c.bmi,
            c.board,
            if hidden { " (hidden)" } else { "" },
            r.found,
            r.wrong,
            match r.camera {
                Some((t, a)) => format!("{:.1} mm {a:.2}°", t * 1e3),
                None => "no board".into(),
            }
        );
    }
    println!();
    println!(
        "rooms {rooms}; refits with a wrong board: {wrong_refits} of {}",
        rooms as u64 * REFITS
    );
    if !hidden {
        translations.sort_by(f64::total_cmp);
        let median = translations
            .get(translations.len() / 2)
            .copied()
            .unwrap_or(f64::NAN);
        println!(
            "with a board {with_board}: camera within {:.0} mm and {CAMERA_GOAL_DEG}° in {within}, no board in use at the end in {missed}; translation median {:.1} mm, worst {}",
            CAMERA_GOAL_M * 1e3,
            median * 1e3,
            match worst {
                Some((t, a, s)) => format!("{:.1} mm {a:.2}° (seed {s})", t * 1e3),
                None => "-".into(),
            }
        );
        println!(
            "without a board {absent}: refits with a board found {false_refits} of {}",
            absent as u64 * REFITS
        );
    }
}

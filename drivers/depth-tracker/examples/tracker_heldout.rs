//! The held-out evaluation of the whole depth tracker as one command (docs/tracker.md,
//! "Held-out evaluation"): conditions drawn from seeds (subject, camera pose, board, postures;
//! `depth_tracker::heldout`), rendered with the Kinect v1's artefacts in a fixed room, tracked,
//! and measured against the true joints. Prints one line per condition, then the table.
//!
//! ```text
//! cargo run --release -p sesc-depth-tracker --example tracker_heldout -- FOREST_DIR \
//!     [--tuning | --seeds A..B | --seeds A,B,C] [--postures N] [--no-artefacts]
//!     [--hidden-board | --scene-only] [--forest-cache DIR]
//! ```
//! `--forest-cache DIR`: the parsed trees from their checked binary copies in DIR (made there
//! on the first run; `forest::TreeCache`) instead of parsing them again (5 s quiet, 100 s and
//! more on the loaded machine).
//! `--hidden-board`: every condition with the board behind the person (`heldout::hide_board`);
//! `--scene-only`: the board fit alone on the conditions' quiet posture (fast, for tuning; one
//! scene fit per condition; with `--hidden-board` the board behind the person, its centre
//! error against where it lies, no camera error: the hidden board's frame is not the person's).
//! Without `--seeds`, the held-out seeds (`heldout::HELD_OUT_SEEDS`); `--tuning` takes the
//! tuning seeds instead.

use std::path::PathBuf;
use std::sync::Arc;

use depth_tracker::heldout::{
    condition_line, draw_condition, hide_board, per_joint_table, run_condition, scene_report,
    table, EvalSettings, HELD_OUT_SEEDS, TUNING_SEEDS,
};
use depth_tracker::Forest;
use kinect_v1::render::Artefacts;

fn parse_seeds(s: &str) -> Vec<u64> {
    if let Some((a, b)) = s.split_once("..") {
        let (a, b): (u64, u64) = (a.parse().expect("seed"), b.parse().expect("seed"));
        (a..b).collect()
    } else {
        s.split(',').map(|x| x.parse().expect("seed")).collect()
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut dir: Option<PathBuf> = None;
    let mut seeds: Vec<u64> = HELD_OUT_SEEDS.collect();
    let mut which = "held-out";
    let mut postures = 6;
    let mut settings = EvalSettings::default();
    let mut scene_only = false;
    let mut hidden_board = false;
    let mut forest_cache: Option<PathBuf> = None;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--forest-cache" => {
                forest_cache = Some(PathBuf::from(args.next().expect("--forest-cache DIR")))
            }
            "--tuning" => {
                seeds = TUNING_SEEDS.collect();
                which = "tuning";
            }
            "--seeds" => {
                seeds = parse_seeds(&args.next().expect("--seeds A..B or A,B,C"));
                which = "given";
            }
            "--postures" => postures = args.next().expect("--postures N").parse().expect("N"),
            "--no-artefacts" => settings.artefacts = Artefacts::NONE,
            "--scene-only" => scene_only = true,
            "--hidden-board" => hidden_board = true,
            _ => dir = Some(PathBuf::from(a)),
        }
    }
    if scene_only {
        // the board fit alone (for tuning it quickly)
        for seed in &seeds {
            let mut c = draw_condition(*seed, postures);
            if hidden_board {
                c = hide_board(&c);
            }
            // one scene fit for both errors (the board's centre where the board is)
            let (e, cam) =
                depth_tracker::heldout::scene_only_report(&c, &settings, Default::default(), 8);
            println!(
                "seed {seed} d {:.2} cam {:.2} pitch {:+.0} yaw {:+.0} lat {:+.2} board {}: board centre, heading error {e:.3?}; camera {cam:.3?}",
                c.distance_m,
                c.camera_height_m,
                c.pitch_up_deg,
                c.yaw_deg,
                c.lateral_m,
                c.board_label()
            );
        }
        return;
    }
    let dir = dir
        .or_else(depth_tracker::forest::locate_shared_forest)
        .expect("usage: tracker_heldout FOREST_DIR [--tuning | --seeds A..B] [--postures N]");
    let t0 = std::time::Instant::now();
    let forest = Arc::new(
        match &forest_cache {
            Some(c) => Forest::load_dir_cached(&dir, &depth_tracker::forest::TreeCache::new(c)),
            None => Forest::load_dir(&dir),
        }
        .expect("loading the forest"),
    );
    eprintln!("forest loaded in {:.1} s", t0.elapsed().as_secs_f64());
    let mut results = Vec::new();
    for seed in &seeds {
        let mut c = draw_condition(*seed, postures);
        if hidden_board {
            c = hide_board(&c);
        }
        let r = run_condition(&forest, &c, &settings);
        println!("{}", condition_line(&r));
        results.push(r);
    }
    println!(
        "\n{which} seeds {}, {postures} postures each, artefacts {}, {:.0} s\n",
        match (seeds.first(), seeds.last()) {
            (Some(a), Some(b)) => format!("{a}..={b}"),
            _ => "none".to_string(),
        },
        if settings.artefacts == Artefacts::NONE {
            "off"
        } else {
            "Kinect v1"
        },
        t0.elapsed().as_secs_f64()
    );
    print!("{}", table(&results));
    println!();
    print!("{}", scene_report(&results));
    println!();
    print!("{}", per_joint_table(&results));
}

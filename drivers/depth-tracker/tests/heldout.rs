//! The whole tracker on a small held-out set ([`CI_SEEDS`], never used for tuning; the first
//! `HELD_OUT_SEEDS` it used before have since been looked at in detail and are tuning material):
//! subjects, camera poses and postures drawn at random, rendered with the Kinect v1's artefacts
//! in a fixed room, tracked with the real PCL forest. Runs under `CI=true` (the forest is then
//! required, not skipped). Kept cheap for CI (three conditions of three postures, shorter holds:
//! about 390 frames; it was 720 frames, ~14 min in a loaded CI); the full evaluation is the
//! `tracker_heldout` example.
//!
//! The goals (docs/tracker.md, "Held-out evaluation") are asserted where this set
//! reaches them; where it does not yet, the level it reaches is asserted instead, with the goal
//! beside it, so that a regression fails and the gap stays visible.

use depth_tracker::forest::shared_forest_for_tests;
use depth_tracker::heldout::{
    condition_line, draw_condition, hide_board, run_condition, scene_report, summarise_all, table,
    EvalSettings,
};
use depth_tracker::Joint;

/// Seeds drawn for this test alone (the same generator as `heldout::HELD_OUT_SEEDS`), not
/// looked at while tuning; the report's fresh set is 7000–7011, so these are apart from it.
const CI_SEEDS: [u64; 3] = [7100, 7101, 7102];
/// The hidden-board condition's seed.
const HIDDEN_BOARD_SEED: u64 = 7103;

/// The evaluation's settings with shorter transitions and holds (the 2 s warm-up, which fixes
/// the bone lengths, is kept): 10 measured frames per hold instead of 15.
fn ci_settings() -> EvalSettings {
    EvalSettings {
        transition_frames: 8,
        hold_frames: 15,
        measured_frames: 10,
        ..EvalSettings::default()
    }
}

/// The board's label on a condition line (and the scene-only one): one function for both.
#[test]
fn a_condition_s_board_label_says_where_the_board_is() {
    let drawn: Vec<_> = (7900..7960).map(|seed| draw_condition(seed, 1)).collect();
    assert!(drawn.iter().any(|c| !c.board) && drawn.iter().any(|c| c.board));
    for c in &drawn {
        assert_eq!(c.board_label(), if c.board { "yes" } else { "absent" });
        assert_eq!(hide_board(c).board_label(), "hidden");
    }
}

#[test]
fn the_tracker_holds_on_held_out_people_rooms_and_postures() {
    let Some(forest) = shared_forest_for_tests() else {
        return;
    };
    let settings = ci_settings();
    let results: Vec<_> = CI_SEEDS
        .into_iter()
        .map(|seed| {
            let r = run_condition(&forest, &draw_condition(seed, 3), &settings);
            eprintln!("{}", condition_line(&r));
            r
        })
        .collect();
    eprintln!("{}\n{}", table(&results), scene_report(&results));
    let all = summarise_all(&results);

    // goal: ≥ 95 % of the held frames with all 15 joints
    assert!(
        all.full_share >= 0.95,
        "full skeleton in {:.1} %",
        all.full_share * 100.0
    );
    // goal: mean per-joint rms ≤ 40 mm (reached on this set since the fourth pass: 30 mm now)
    assert!(
        all.mean_rms_m <= MEAN_RMS_M,
        "mean joint rms {:.1} mm",
        all.mean_rms_m * 1e3
    );
    // goal: no joint's p95 over 100 mm (reached on this set since the sixth pass: 86 mm, the
    // left elbow; 129 mm before it)
    assert!(
        all.worst_p95_m <= WORST_P95_M,
        "worst joint p95 {:.0} mm",
        all.worst_p95_m * 1e3
    );
    // goal: no jump over 150 mm between consecutive frames of a hold
    assert!(
        all.max_jump_m <= 0.150,
        "max hold jump {:.0} mm",
        all.max_jump_m * 1e3
    );

    for r in &results {
        let c = &r.condition;
        if c.board {
            // goal: the camera pose within 30 mm and 1.5° (reached: worst 18 mm, 0.3°)
            let (t, a) = r.camera_error.expect("the board found");
            assert!(
                t <= CAMERA_T_M && a <= CAMERA_DEG,
                "seed {}: camera {:.0} mm {:.2}°",
                c.seed,
                t * 1e3,
                a
            );
        } else {
            // goal: a board that is not there is never found
            assert_eq!(r.board_found_frames, 0, "seed {}: a board found", c.seed);
        }
    }
}

/// Measured on this set on 2026-12-17 with `ci_settings` (docs/tracker.md, "Third pass"):
/// full skeleton 98.9 %, mean joint rms 43 mm, worst p95 129 mm (left elbow), max hold jump
/// 117 mm; camera worst 37 mm (seed 7100, over the 30 mm goal) and 0.44°; after the fourth
/// pass (feet, knee rule, provisional elbows, unused board) the same except the mean joint rms,
/// 35 mm; after the fifth pass (thigh and shank as shares of the leg) 31 mm, the rest the same.
/// After the sixth pass (elbows from the arm's pixels, shoulders held on the trunk; with the
/// merged board fit), 2026-12-17: full skeleton 100 %, mean joint rms 30 mm, worst p95 86 mm
/// (left elbow), max hold jump 117 mm, camera worst 18 mm and 0.3°.
/// The bounds below are those levels with a small margin, or the goal where it is met.
/// The mean per-joint rms: 34 mm (30 mm reached; the goal is 40 mm).
const MEAN_RMS_M: f64 = 0.034;
/// The worst joint's p95: the goal (86 mm reached).
const WORST_P95_M: f64 = 0.100;
/// The camera translation error: the goal (18 mm reached; 37 mm before the fifth pass's
/// board fit).
const CAMERA_T_M: f64 = 0.030;
/// The camera rotation error reached (goal 1.5°).
const CAMERA_DEG: f64 = 0.5;

/// The board hidden by the person (`heldout::hide_board`: it lies 0.5 m behind them on the
/// floor, its middle behind the legs) on [`HIDDEN_BOARD_SEED`], two postures:
/// a board that is not the real one is never found, the person is never dropped because of
/// the scene (the torso in every measured frame), and both feet are given in at least 90 % of
/// the measured frames: since the box of a board not in use is cut off the person (fourth
/// pass) the full skeleton is there in 100 % of them (60 % before, the board's pixels joined
/// to the feet).
#[test]
fn a_board_hidden_by_the_person_is_never_a_wrong_board() {
    let Some(forest) = shared_forest_for_tests() else {
        return;
    };
    let seed = HIDDEN_BOARD_SEED;
    let c = hide_board(&draw_condition(seed, 2));
    let r = run_condition(&forest, &c, &ci_settings());
    eprintln!(
        "{}\n{}",
        condition_line(&r),
        scene_report(std::slice::from_ref(&r))
    );
    assert_eq!(r.wrong_board_frames, 0, "seed {seed}: a wrong board found");
    assert!(!r.frames.is_empty());
    let torso_missing = r
        .frames
        .iter()
        .filter(|(_, e)| e[Joint::Torso as usize].is_none())
        .count();
    assert_eq!(torso_missing, 0, "seed {seed}: the person dropped");
    let feet_given = r
        .frames
        .iter()
        .filter(|(_, e)| {
            e[Joint::LeftFoot as usize].is_some() && e[Joint::RightFoot as usize].is_some()
        })
        .count();
    assert!(
        feet_given as f64 >= 0.9 * r.frames.len() as f64,
        "seed {seed}: both feet in {feet_given} of {} frames",
        r.frames.len()
    );
}

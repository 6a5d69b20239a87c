//! The scene's robustness rules on rendered depth: feet standing on the floor are not a board,
//! a refused board stays refused, a board that moved does not replace the one the person
//! stands on, and the tracker keeps the person when the board is wrong.

use depth_tracker::image::{raw_to_mm_table, DepthImage};
use depth_tracker::scene::{fit_board, fit_floor, BoardSettings, FloorSettings, SceneEstimator};
use kinect_v1::render::{
    render_raw, Artefacts, Pose, RenderOptions, Scene, SceneChoice, BOARD_SIZE_M,
};
use kinect_v1::Intrinsics;

/// A level camera 0.85 m above the floor, the board frame's origin 2.6 m ahead.
const LEVEL: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];

fn image(pose: &Pose, scene: Scene, seed: u64) -> DepthImage {
    let o = RenderOptions {
        scene: SceneChoice::Fixed(scene),
        artefacts: Artefacts::KINECT_V1,
        dropout: 0.01,
        seed,
        ..RenderOptions::default()
    };
    let raw = render_raw(pose, &o, 0);
    let mut img = DepthImage {
        width: 0,
        height: 0,
        mm: Vec::new(),
    };
    DepthImage::fill_from_raw(&mut img, &raw, &raw_to_mm_table());
    img
}

fn room(board: bool) -> Scene {
    Scene::from_pose_in_board(LEVEL, [0.0, 2.6, 0.85 - BOARD_SIZE_M[2]], board)
}

#[test]
fn feet_standing_on_the_floor_are_not_a_board() {
    let k = Intrinsics::BURRUS_DEPTH;
    // the standing pose lowered onto the floor
    let pose = Pose::standing(2.6, 0.85).translated([0.0, -BOARD_SIZE_M[2], 0.0]);
    for seed in 1..4 {
        let img = image(&pose, room(false), seed);
        let floor = fit_floor(&img, &k, Some([0.0, 1.0, 0.0]), &FloorSettings::default()).unwrap();
        let b = fit_board(&img, &k, &floor, &BoardSettings::default());
        assert!(
            b.is_none(),
            "seed {seed}: a board found at {:?}",
            b.map(|b| b.center_m)
        );
    }
    // and the real board under the same feet is found
    let pose = Pose::standing(2.6, 0.85);
    let img = image(&pose, room(true), 1);
    let floor = fit_floor(&img, &k, Some([0.0, 1.0, 0.0]), &FloorSettings::default()).unwrap();
    let b = fit_board(&img, &k, &floor, &BoardSettings::default()).expect("the board");
    assert!((b.center_m[2] - 2.6).abs() < 0.03, "{:?}", b.center_m);
}

#[test]
fn a_refused_board_stays_refused_and_a_kept_board_is_averaged_not_replaced() {
    let k = Intrinsics::BURRUS_DEPTH;
    let pose = Pose::standing(2.6, 0.85);
    let mut est = SceneEstimator::new(k, Default::default());
    est.push_accel([0.0, -9.80665, 0.0]);
    let first = *est.refit(&image(&pose, room(true), 1)).unwrap();
    let b0 = first.board.expect("the board");
    assert!(first.camera.board_found);
    // later fits of the same board average into it; one 20 cm away does not replace it
    let moved = Scene::from_pose_in_board(LEVEL, [0.2, 2.6, 0.85 - BOARD_SIZE_M[2]], true);
    let e = *est
        .refit(&image(&pose.translated([-0.2, 0.0, 0.0]), moved, 2))
        .unwrap();
    let b1 = e.board.expect("still a board");
    let d = (0..3)
        .map(|i| (b1.center_m[i] - b0.center_m[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(d < 0.01, "the board moved {:.0} mm", d * 1e3);
    // refused: gone, the camera pose from the floor rule, and not found again at that place
    est.refuse_board();
    let e = est.estimate().unwrap();
    assert!(e.board.is_none() && !e.camera.board_found);
    for seed in 3..5 {
        let e = est.refit(&image(&pose, room(true), seed)).unwrap();
        assert!(e.board.is_none(), "seed {seed}: the refused board is back");
    }
    assert_eq!(est.refused_boards(), 1);
}

/// The board's heading and centre on four rooms of the evaluation's tuning seeds
/// (`heldout::TUNING_SEEDS`, looked at while choosing the fit), rendered with the Kinect v1's
/// artefacts: 1005 and 1018 have the subject's toes over the front edge (the top's front-most
/// points gave a heading 1.3° and 3.2° off), 1008 and 1014 the board's front below the
/// image's bottom row (the border taken for the edge put the centre 111 mm off). The heading
/// now comes from the front face, or from the back edge and the ends when the front is out
/// of the image: at 3 m every 0.5° of heading moves the camera 26 mm in the board frame, so
/// the camera pose's 30 mm needs it within about 0.5°.
#[test]
fn board_heading_from_the_front_face_or_the_back_and_ends() {
    use depth_tracker::heldout::{draw_condition, scene_only, EvalSettings};
    for seed in [1005, 1008, 1014, 1018] {
        let c = draw_condition(seed, 1);
        let (centre_m, heading_deg) =
            scene_only(&c, &EvalSettings::default(), BoardSettings::default(), 8)
                .expect("the board found");
        eprintln!(
            "seed {seed}: centre {:.1} mm, heading {heading_deg:.2}°",
            centre_m * 1e3
        );
        assert!(centre_m < 0.025, "seed {seed}: centre {centre_m} m off");
        assert!(heading_deg < 0.5, "seed {seed}: heading {heading_deg}° off");
    }
}

/// One frame of a fresh-seed room (`heldout::draw_condition(seed, 6)`, the tracked run's
/// condition; its quiet posture): the board fit's centre error (mm) and heading error
/// (degrees) against the true board, `None` when no board is found.
fn board_fit_error(
    seed: u64,
    frame: u64,
    hidden: bool,
    settings: &BoardSettings,
) -> Option<(f64, f64)> {
    use depth_tracker::heldout::{
        camera_pose, draw_condition, hide_board, render_options, EvalSettings,
    };
    use depth_tracker::scene::up_from_gravity;
    let k = Intrinsics::BURRUS_DEPTH;
    let mut c = draw_condition(seed, 6);
    if hidden {
        c = hide_board(&c);
    }
    let o = render_options(&c, &EvalSettings::default());
    let raw = render_raw(&camera_pose(&c, &c.postures[0].1), &o, frame * 30);
    let img = DepthImage::from_raw(&raw, &raw_to_mm_table());
    let floor = fit_floor(
        &img,
        &k,
        up_from_gravity(o.gravity_mps2),
        &FloorSettings::default(),
    )
    .unwrap();
    let b = fit_board(&img, &k, &floor, settings)?;
    // the true board's top centre (board frame [0, −behind, 0]) and long axis, camera frame
    let r = &c.rotation;
    let t = c.translation_m;
    let d = [-t[0], -c.board_behind_m.unwrap_or(0.0) - t[1], -t[2]];
    let centre: Vec<f64> = (0..3)
        .map(|j| r[0][j] * d[0] + r[1][j] * d[1] + r[2][j] * d[2])
        .collect();
    let centre_mm = 1e3
        * (0..3)
            .map(|i| (b.center_m[i] - centre[i]).powi(2))
            .sum::<f64>()
            .sqrt();
    let cos: f64 = (0..3).map(|i| b.x_axis[i] * r[0][i]).sum();
    Some((centre_mm, cos.clamp(-1.0, 1.0).acos().to_degrees()))
}

/// Frames from the fourth pass's fresh seeds that failed (docs/tracker.md, "Fifth pass").
/// The board's front below the image's bottom row: the legs' gaps, whose per-bin back-most
/// point is a foot or the bottom row, and flying pixels behind the back edge pulled the
/// least-squares back-edge line, and each refinement turned the heading further (seed 7304
/// frames 0 and 7: 35° and 37° off, the camera 1.8 m off; seed 7311 frame 2: 4.8°, its left
/// end's line bent by the back corner's coarse rows). A camera 0.57 m high at 3.4 m (seed
/// 7213 frame 0): the feet's soles, 15–45 mm above the top, met the top plane up to 0.3 m
/// behind the board, the cluster's long span was across it and the heading 160° off. The
/// edges are now the lines most bins agree on, an end is fitted between its corners, the
/// long axis is the longer span, and the band above the top is the depth noise's height.
#[test]
fn board_heading_with_its_front_below_the_image_the_legs_cutting_the_back_edge_or_a_low_camera() {
    for (seed, frame) in [(7304, 0), (7304, 7), (7311, 2), (7213, 0)] {
        let (centre_mm, heading_deg) =
            board_fit_error(seed, frame, false, &BoardSettings::default())
                .expect("the board found");
        eprintln!("seed {seed} frame {frame}: centre {centre_mm:.0} mm, heading {heading_deg:.2}°");
        assert!(
            heading_deg < 1.5,
            "seed {seed} frame {frame}: heading {heading_deg}° off"
        );
        assert!(
            centre_mm < 25.0,
            "seed {seed} frame {frame}: centre {centre_mm} mm off"
        );
    }
}

/// The board hidden by the person (`heldout::hide_board`, 0.5 m behind them), seed 7043
/// (a tuning room of the fifth pass's sweep), refitted 8 times as the tracker does: its ends
/// beside the legs joined to the floor's noise 4–5 m away made a candidate 80° off the board
/// (centre 12 cm off), kept from refit 3 on. Such candidates have half of their points off
/// the board's outline and are refused by that rule (`BoardSettings::min_on_top`; without
/// it, refit 0 already has the wrong board). Whatever board is found must be the real one.
#[test]
fn a_hidden_board_s_ends_joined_to_the_floor_behind_are_not_a_board() {
    use depth_tracker::heldout::{
        camera_pose, draw_condition, hide_board, render_options, EvalSettings,
    };
    let c = hide_board(&draw_condition(7043, 6));
    let o = render_options(&c, &EvalSettings::default());
    let pose = camera_pose(&c, &c.postures[0].1);
    let mut est = SceneEstimator::new(o.intrinsics, Default::default());
    est.push_accel(o.gravity_mps2);
    let r = &c.rotation;
    let t = c.translation_m;
    let d = [-t[0], -c.board_behind_m.unwrap() - t[1], -t[2]];
    let centre: Vec<f64> = (0..3)
        .map(|j| r[0][j] * d[0] + r[1][j] * d[1] + r[2][j] * d[2])
        .collect();
    for frame in 0..8 {
        let raw = render_raw(&pose, &o, frame * 30);
        let e = est
            .refit(&DepthImage::from_raw(&raw, &raw_to_mm_table()))
            .unwrap();
        if let Some(b) = e.board {
            let centre_mm = 1e3
                * (0..3)
                    .map(|i| (b.center_m[i] - centre[i]).powi(2))
                    .sum::<f64>()
                    .sqrt();
            let cos: f64 = (0..3).map(|i| b.x_axis[i] * r[0][i]).sum();
            let heading_deg = cos.clamp(-1.0, 1.0).acos().to_degrees();
            assert!(
                centre_mm < 50.0 && heading_deg < 3.0,
                "refit {frame}: a wrong board, centre {centre_mm:.0} mm, heading {heading_deg:.1}° off"
            );
        }
    }
}

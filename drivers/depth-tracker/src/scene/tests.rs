use super::test_support::*;
use super::*;
use kinect_v1::render::{Plane, Pose, RenderOptions, Scene, SceneChoice};

const K: Intrinsics = Intrinsics::BURRUS_DEPTH;

fn top_center(s: &Scene) -> V3 {
    let b = s.board.unwrap();
    add(b.center, scale(b.axes[2], b.half[2]))
}

#[test]
fn pitch_roll_round_trip() {
    for (p, r) in [(0.0, 0.0), (12.0, 0.0), (-5.0, 3.0), (14.0, -2.5)] {
        let up = up_from_pitch_roll_degs(p, r);
        let (p2, r2) = pitch_roll_degs(up);
        assert!((p - p2).abs() < 1e-9 && (r - r2).abs() < 1e-9);
        // the tilted camera sees world up as this vector
        let m = level_to_camera(p, r);
        let up2 = apply(&m, [0.0, 1.0, 0.0]);
        assert!(norm(sub(up, up2)) < 1e-12, "{up:?} {up2:?}");
    }
    // pitched down: the optical axis is below the horizon, up has −z
    assert!(up_from_pitch_roll_degs(10.0, 0.0)[2] < 0.0);
    let mut g = GravityMean::new();
    assert!(g.up().is_none());
    assert!(g.push([0.0, -9.7, 0.1]));
    assert!(g.push([0.0, -9.9, -0.1]));
    assert!(!g.push([0.0, -30.0, 0.0]));
    assert!(!g.push([f64::NAN, 0.0, 0.0]));
    assert_eq!(g.count(), 2);
    assert!(norm(sub(g.up().unwrap(), [0.0, 1.0, 0.0])) < 1e-12);
}

fn check_floor(pitch: f64, roll: f64, height: f64, noise: bool, prior: bool) -> FloorPlane {
    let pose = standing(2.5, height, pitch, roll);
    let o = options(pitch, roll, noise);
    let img = render(&pose, &o);
    let up = up_from_gravity(o.gravity_mps2);
    let f = fit_floor(
        &img,
        &K,
        prior.then_some(up.unwrap()),
        &FloorSettings::default(),
    )
    .unwrap();
    let (p, r) = f.pitch_roll_degs();
    eprintln!(
        "floor pitch {pitch} roll {roll} noise {noise} prior {prior}: pitch {p:.3} roll {r:.3} height {:.4} (true {height}) rms {:.4} inliers {}",
        f.camera_height_m(),
        f.rms_m,
        f.inliers
    );
    assert!((p - pitch).abs() < 0.5, "pitch {p} vs {pitch}");
    assert!((r - roll).abs() < 0.5, "roll {r} vs {roll}");
    assert!((f.camera_height_m() - height).abs() < 0.01);
    f
}

#[test]
fn floor_level_and_pitched() {
    for noise in [false, true] {
        check_floor(0.0, 0.0, 0.8, noise, true);
        check_floor(12.0, 0.0, 1.5, noise, true);
        check_floor(14.0, 2.0, 1.5, noise, true);
    }
    // without an accelerometer: the wider cone around +y
    check_floor(0.0, 0.0, 0.8, true, false);
    check_floor(12.0, 0.0, 1.5, true, false);
}

#[test]
fn accelerometer_bias_is_corrected() {
    for (pitch, height, bias_pitch, bias_roll) in [
        (12.0, 1.5, 2.0, 0.0),
        (0.0, 0.8, 0.0, -2.0),
        (10.0, 1.2, 1.5, 1.33),
    ] {
        let pose = standing(2.5, height, pitch, 0.0);
        let o = options(pitch, 0.0, true);
        let img = render(&pose, &o);
        let truth = up_from_pitch_roll_degs(pitch, 0.0);
        let biased = up_from_pitch_roll_degs(pitch + bias_pitch, bias_roll);
        let bias = angle_degs(truth, biased);
        let f = fit_floor(&img, &K, Some(biased), &FloorSettings::default()).unwrap();
        let err = angle_degs(truth, f.normal);
        eprintln!("accel bias {bias:.2}° → floor normal error {err:.3}°");
        assert!(bias > 1.9);
        assert!(err < 0.5 && err < bias);
    }
}

#[test]
fn no_floor_is_an_error() {
    let pose = standing(2.5, 0.8, 0.0, 0.0);
    let o = options(0.0, 0.0, false);
    let body = to_image(&kinect_v1::render::render_raw(
        &pose,
        &RenderOptions {
            scene: SceneChoice::BodyOnly,
            ..o.clone()
        },
        0,
    ));
    let e = fit_floor(&body, &K, Some([0.0, 1.0, 0.0]), &FloorSettings::default());
    assert!(matches!(e, Err(SceneError::NoFloor { .. })), "{e:?}");
    let zero = DepthImage {
        width: 640,
        height: 480,
        mm: vec![0; 640 * 480],
    };
    let e = fit_floor(&zero, &K, None, &FloorSettings::default());
    assert!(matches!(e, Err(SceneError::TooFewPoints { .. })), "{e:?}");
    // a wall alone is not a floor
    let wall = Scene {
        floor: Some(Plane {
            normal: [0.0, 0.0, -1.0],
            offset: -3.5,
        }),
        board: None,
    };
    let wall_o = RenderOptions {
        scene: SceneChoice::Fixed(wall),
        ..o.clone()
    };
    let far = pose.translated([0.0, 0.0, 10.0]); // body out of range
    let wall_img = render(&far, &wall_o);
    let e = fit_floor(
        &wall_img,
        &K,
        Some([0.0, 1.0, 0.0]),
        &FloorSettings::default(),
    );
    assert!(matches!(e, Err(SceneError::NoFloor { .. })), "{e:?}");
    let e = fit_floor(&wall_img, &K, None, &FloorSettings::default());
    assert!(matches!(e, Err(SceneError::NoFloor { .. })), "{e:?}");
    // wall behind the person, floor, board: the floor wins
    let full = merge(&render(&pose, &o), &wall_img);
    let f = fit_floor(&full, &K, Some([0.0, 1.0, 0.0]), &FloorSettings::default()).unwrap();
    eprintln!("wall+floor: {f:?}");
    assert!(angle_degs(f.normal, [0.0, 1.0, 0.0]) < 0.3);
    assert!((f.camera_height_m() - 0.8).abs() < 0.01);
    let f = fit_floor(&full, &K, None, &FloorSettings::default()).unwrap();
    assert!(angle_degs(f.normal, [0.0, 1.0, 0.0]) < 0.3);
}

fn with_stage(pose: &Pose, o: &RenderOptions, center: V3, half: V3) -> DepthImage {
    use kinect_v1::render::OrientedBox;
    let only = RenderOptions {
        scene: SceneChoice::Fixed(Scene {
            floor: None,
            board: Some(OrientedBox {
                center,
                axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                half,
            }),
        }),
        ..o.clone()
    };
    merge(
        &render(pose, o),
        &render(&pose.translated([0.0, 0.0, -100.0]), &only),
    )
}

#[test]
fn a_raised_stage_does_not_beat_the_floor() {
    let pose = standing(2.5, 0.8, 0.0, 0.0);
    let o = options(0.0, 0.0, true);
    // a 20 cm high stage beside the subject
    let img = with_stage(&pose, &o, [1.4, -0.7, 2.8], [0.9, 0.1, 2.0]);
    let f = fit_floor(&img, &K, Some([0.0, 1.0, 0.0]), &FloorSettings::default()).unwrap();
    assert!((f.camera_height_m() - 0.8).abs() < 0.01, "{f:?}");
    assert!(angle_degs(f.normal, [0.0, 1.0, 0.0]) < 0.3);
    let b = fit_board(&img, &K, &f, &BoardSettings::default()).unwrap();
    let t = truth(&pose, &o);
    assert!(norm(sub(b.center_m, top_center(&t))) < 0.02);
    // a stage holding more points than the floor: the lower plane still wins
    let empty = pose.translated([0.0, 0.0, -100.0]);
    let img = with_stage(&empty, &o, [-1.2, -0.7, 3.5], [1.4, 0.1, 2.5]);
    let greedy = FloorSettings {
        lowest_plane_fraction: f64::INFINITY,
        ..FloorSettings::default()
    };
    let top = fit_floor(&img, &K, Some([0.0, 1.0, 0.0]), &greedy).unwrap();
    let f = fit_floor(&img, &K, Some([0.0, 1.0, 0.0]), &FloorSettings::default()).unwrap();
    eprintln!(
        "stage: most inliers {:.3} m ({}), chosen {:.3} m ({})",
        top.camera_height_m(),
        top.inliers,
        f.camera_height_m(),
        f.inliers
    );
    assert!(
        (top.camera_height_m() - 0.6).abs() < 0.01,
        "the stage has most"
    );
    assert!((f.camera_height_m() - 0.8).abs() < 0.01);
}

fn check_board(pitch: f64, roll: f64, height: f64, dist: f64, noise: bool) -> (f64, f64) {
    let pose = standing(dist, height, pitch, roll);
    let o = options(pitch, roll, noise);
    let img = render(&pose, &o);
    let truth = truth(&pose, &o);
    let f = fit_floor(
        &img,
        &K,
        up_from_gravity(o.gravity_mps2),
        &FloorSettings::default(),
    )
    .unwrap();
    let b = fit_board(&img, &K, &f, &BoardSettings::default()).expect("board found");
    let tc = top_center(&truth);
    let err = norm(sub(b.center_m, tc));
    let herr = angle_degs(b.x_axis, truth.board.unwrap().axes[0]);
    eprintln!(
        "board pitch {pitch} roll {roll} h {height} d {dist} noise {noise}: centre error {:.1} mm ({:?} in board axes), heading {herr:.2}°, visible {:.3}×{:.3}, top {:.4}, {} pts",
        err * 1000.0,
        b.to_board(tc).map(|c| (c * 1000.0).round()),
        b.visible_length_m,
        b.visible_width_m,
        b.top_height_m,
        b.points
    );
    assert!(err < 0.02, "centre error {err}");
    assert!(herr < 3.0, "heading error {herr}");
    (err, herr)
}

#[test]
fn board_under_the_person() {
    for noise in [false, true] {
        check_board(0.0, 0.0, 0.8, 2.5, noise);
        check_board(12.0, 0.0, 1.5, 2.5, noise);
        check_board(10.0, 1.5, 1.2, 2.2, noise);
        check_board(0.0, 0.0, 0.8, 3.2, noise);
        check_board(8.0, 0.0, 1.0, 2.0, noise);
        check_board(15.0, -1.0, 1.8, 3.0, noise);
    }
}

#[test]
fn board_turned_and_off_centre() {
    // the subject (and the board with them) turned 8° and stepped aside
    use kinect_v1::render::Joint;
    let base = Pose::standing(2.6, 0.9);
    let c = scale(add(base[Joint::LeftFoot], base[Joint::RightFoot]), 0.5);
    let (s, co) = 8f64.to_radians().sin_cos();
    let mut pose = base;
    for j in &mut pose.joints {
        let d = sub(*j, c);
        *j = add(c, [co * d[0] + s * d[2], d[1], -s * d[0] + co * d[2]]);
    }
    let pose = pose.translated([0.3, 0.0, 0.0]);
    let o = options(0.0, 0.0, true);
    let img = render(&pose, &o);
    let truth = truth(&pose, &o);
    let f = fit_floor(&img, &K, Some([0.0, 1.0, 0.0]), &FloorSettings::default()).unwrap();
    let b = fit_board(&img, &K, &f, &BoardSettings::default()).unwrap();
    let err = norm(sub(b.center_m, top_center(&truth)));
    let herr = angle_degs(b.x_axis, truth.board.unwrap().axes[0]);
    eprintln!(
        "turned board: centre {:.1} mm, heading {herr:.2}°",
        err * 1000.0
    );
    assert!(err < 0.02 && herr < 3.0);
}

#[test]
fn no_board_is_none() {
    let pose = standing(2.5, 0.8, 0.0, 0.0);
    let o = options(0.0, 0.0, true);
    let floor_only = RenderOptions {
        scene: SceneChoice::Fixed(Scene {
            floor: truth(&pose, &o).floor,
            board: None,
        }),
        ..o.clone()
    };
    let img = render(&pose.translated([0.0, -0.053, 0.0]), &floor_only);
    let f = fit_floor(&img, &K, Some([0.0, 1.0, 0.0]), &FloorSettings::default()).unwrap();
    assert_eq!(fit_board(&img, &K, &f, &BoardSettings::default()), None);
    // and the pose falls back to a point ahead of the camera
    let fb = PlacementFallback {
        board_distance_m: 2.5,
        ..PlacementFallback::default()
    };
    let cp = camera_pose_in_board(&f, None, fb);
    assert!(!cp.board_found);
    let origin = cp.pose.camera_to_board([0.0, -0.8 + BOARD_TOP_M, 2.5]);
    assert!(norm(origin) < 0.01, "{origin:?}");
    for (r, e) in cp
        .pose
        .rotation
        .iter()
        .zip([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    {
        assert!(norm(sub(*r, e)) < 0.01, "{:?}", cp.pose.rotation);
    }
}

#[test]
fn camera_pose_matches_the_recording_example() {
    // level camera 0.8 m above the board top, board centre 2.8 m ahead (feet joints sit
    // 3 cm behind the stance point)
    let pose = standing(2.77, 0.8 + BOARD_TOP_M, 0.0, 0.0);
    for noise in [false, true] {
        let o = options(0.0, 0.0, noise);
        let img = render(&pose, &o);
        let f = fit_floor(&img, &K, Some([0.0, 1.0, 0.0]), &FloorSettings::default()).unwrap();
        let b = fit_board(&img, &K, &f, &BoardSettings::default()).unwrap();
        let cp = camera_pose_in_board(&f, Some(&b), PlacementFallback::default());
        eprintln!(
            "example: {:?} {:?}",
            cp.pose.rotation, cp.pose.translation_m
        );
        let want = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
        for (r, e) in cp.pose.rotation.iter().zip(want) {
            assert!(norm(sub(*r, e)) < 0.02, "{:?}", cp.pose.rotation);
        }
        assert!(
            norm(sub(cp.pose.translation_m, [0.0, 2.8, 0.8])) < 0.02,
            "{:?}",
            cp.pose.translation_m
        );
        assert!(cp.board_found && cp.pitch_degs.abs() < 0.5);
    }
}

#[test]
fn camera_pose_maps_the_true_board_and_floor() {
    for (pitch, roll, height) in [(0.0, 0.0, 0.8), (12.0, 0.0, 1.5), (14.0, 2.0, 1.4)] {
        let pose = standing(2.5, height, pitch, roll);
        let o = options(pitch, roll, true);
        let img = render(&pose, &o);
        let truth = truth(&pose, &o);
        let f = fit_floor(
            &img,
            &K,
            up_from_gravity(o.gravity_mps2),
            &FloorSettings::default(),
        )
        .unwrap();
        let b = fit_board(&img, &K, &f, &BoardSettings::default()).unwrap();
        let cp = camera_pose_in_board(&f, Some(&b), PlacementFallback::default());
        let c = cp.pose.camera_to_board(top_center(&truth));
        assert!(norm(c) < 0.02, "board centre → {c:?}");
        let fl = truth.floor.unwrap();
        // floor points around the board
        for d in [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.5], [0.5, 0.0, -0.8]] {
            let level = [d[0], -height, 2.5 + d[2]];
            let p = apply(&level_to_camera(pitch, roll), level);
            assert!((dot(fl.normal, p) - fl.offset).abs() < 1e-9);
            let q = cp.pose.camera_to_board(p);
            assert!((q[2] + BOARD_TOP_M).abs() < 0.01, "floor → {q:?}");
        }
        assert!((cp.pitch_degs - pitch).abs() < 0.5 && (cp.roll_degs - roll).abs() < 0.5);
        assert!((cp.height_above_floor_m - height).abs() < 0.01);
        // board +x ≈ camera +x, y toward the camera
        assert!(cp.pose.rotation[0][0] > 0.9 && cp.pose.rotation[1][2] < -0.9);
    }
}

#[test]
fn estimator_refits_every_n_frames() {
    let pose = standing(2.5, 1.5, 12.0, 0.0);
    let o = options(12.0, 0.0, true);
    let img = render(&pose, &o);
    let zero = DepthImage {
        width: 640,
        height: 480,
        mm: vec![0; 640 * 480],
    };
    let mut est = SceneEstimator::new(
        K,
        SceneSettings {
            refit_every_frames: 10,
            ..SceneSettings::default()
        },
    );
    for _ in 0..20 {
        est.push_accel(o.gravity_mps2);
    }
    assert!(est.push_depth(&zero).is_none());
    assert!(est.last_error().is_some());
    assert!(est.push_depth(&img).is_none()); // retry not due yet
    est.push_depth(&img);
    let e = *est.push_depth(&img).expect("fitted on the 4th frame");
    assert_eq!(e.fitted_at_frame, 3);
    assert!(e.board.is_some() && e.camera.board_found);
    for _ in 0..9 {
        assert_eq!(est.push_depth(&zero).unwrap().fitted_at_frame, 3);
    }
    // due again at frame 13: the failed fit keeps the previous estimate
    assert_eq!(est.push_depth(&zero).unwrap().fitted_at_frame, 3);
    assert!(est.last_error().is_some());
    let e2 = *est.refit(&img).unwrap();
    // the same image: the same floor (averaged with itself, to rounding)
    assert!(angle_degs(e2.floor.normal, e.floor.normal) < 1e-6);
    assert!((e2.floor.offset_m - e.floor.offset_m).abs() < 1e-9);
    // the board hidden on one refit (a floor-only frame of the same room): the previous
    // board is kept because the floor did not move
    let floor_only = RenderOptions {
        scene: SceneChoice::Fixed(Scene {
            floor: truth(&pose, &o).floor,
            board: None,
        }),
        ..o.clone()
    };
    let bare = render(&pose.translated([0.0, 0.0, -100.0]), &floor_only);
    let e3 = *est.refit(&bare).unwrap();
    let (b3, b) = (e3.board.unwrap(), e.board.unwrap());
    assert!(norm(sub(b3.center_m, b.center_m)) < 1e-9);
    assert!(e3.camera.board_found);
}

#[test]
fn junk_frames_do_not_panic() {
    let mut rng = XorShift::new(7);
    let noise_raw: Vec<u16> = (0..640 * 480).map(|_| rng.below(2048) as u16).collect();
    let frames = [
        to_image(&vec![0u16; 640 * 480]),
        to_image(&vec![2047u16; 640 * 480]),
        to_image(&noise_raw),
    ];
    for img in &frames {
        for prior in [None, Some([0.0, 1.0, 0.0])] {
            if let Ok(f) = fit_floor(img, &K, prior, &FloorSettings::default()) {
                let b = fit_board(img, &K, &f, &BoardSettings::default());
                let _ = camera_pose_in_board(&f, b.as_ref(), PlacementFallback::default());
            }
        }
        let level = FloorPlane {
            normal: [0.0, 1.0, 0.0],
            offset_m: -0.8,
            inliers: 0,
            rms_m: 0.0,
        };
        let _ = fit_board(img, &K, &level, &BoardSettings::default());
    }
}

/// A back edge's per-bin extremes as the legs cut it: 2 cm bins along a line 3° off the
/// current heading, a third of them far off it (the gaps' extremes near the image's bottom
/// row, flying pixels behind the edge). The consensus line is the edge; least squares is not.
#[test]
fn an_edge_line_is_the_one_most_bins_agree_on() {
    let slope = 3f64.to_radians().tan();
    let bins: Vec<(f64, f64)> = (0..26)
        .map(|i| {
            let k = -0.25 + 0.02 * i as f64;
            let on = -3.0 + slope * k + if i % 2 == 0 { 0.004 } else { -0.004 };
            let w = match i {
                7..=10 => -2.78, // a leg's gap: the bottom row's points
                16..=18 => -2.82 + 0.005 * (i - 16) as f64,
                2 => -3.4, // flying pixels behind the edge
                _ => on,
            };
            (k, w)
        })
        .collect();
    let ((_, b), inliers) = consensus_line_fit(&bins, EDGE_TOLERANCE_M).unwrap();
    assert_eq!(inliers, 18);
    assert!(
        (b.atan().to_degrees() - 3.0).abs() < 0.2,
        "{}",
        b.atan().to_degrees()
    );
    let (_, ls) = line_fit(&bins).unwrap();
    assert!(
        (ls.atan().to_degrees() - 3.0).abs() > 5.0,
        "least squares is not pulled"
    );
    // too few points: no line
    assert!(consensus_line_fit(&bins[..1], EDGE_TOLERANCE_M).is_none());
}

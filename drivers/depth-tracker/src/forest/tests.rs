//! The forest's unit tests: hand-made trees worked out by hand, the parser's refusals, and
//! the real trees on rendered bodies (skipped without the forest, failing on CI).

#[test]
fn a_directory_of_decompressed_trees_is_read_too() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("forest2-tree_20.txt"), "1\n0 0 0 0 0\n3 4\n").unwrap();
    let files = Forest::files_in(d.path());
    assert_eq!(files[0], d.path().join("forest1-tree_20.txt.bz2"));
    assert_eq!(files[1], d.path().join("forest2-tree_20.txt"));
    let e = Forest::load_dir(d.path()).unwrap_err().to_string();
    assert!(e.contains("forest1-tree_20.txt.bz2"), "{e}");
}

use super::locate::locate_forest_from;
use super::tree::*;
use super::*;
use crate::image::BACKGROUND_MM;
use crate::image::{self, DepthImage};
use kinect_v1::render::{self, Joint, Pose, RenderOptions, SceneChoice};
use kinect_v1::Intrinsics;
use proptest::prelude::*;

const BG: u16 = BACKGROUND_MM;

/// Depth 2. Node 0: d(self) − d(u+2s, v) > −1; node 1 (its false child):
/// d(self) − d(u, v−3s) > 0; node 2 (its true child): d(u−2s, v) − d(self) > 100.
/// Leaves: Lfoot, Neck, FaceLB, Lchest.
const TREE2: &str = "2\n 0 0 2 0 -1\n 0 0 0 -3 0\n -2 0 0 0 100\n0\n10\n19\n24\n";

/// 6×2; (4,0) has no return (0), (5,0) is background.
const IMG: [u16; 12] = [
    1000, 1000, 2000, 2000, 0, BG, //
    1000, 1500, 2000, 2000, 1000, 900,
];

fn person(img: &[u16]) -> Vec<u32> {
    (0..img.len() as u32)
        .filter(|&i| img[i as usize] != 0 && img[i as usize] != BG)
        .collect()
}

#[test]
fn hand_made_tree_gives_the_labels_worked_out_by_hand() {
    use BodyPart::*;
    let tree = Tree::parse(TREE2.as_bytes()).unwrap();
    assert_eq!(tree.depth(), 2);
    let pixels = person(&IMG);
    // (2,0): at 2 m the probe is 1 px right (scale 0.5), not 2 → node 2 → FaceLB.
    // (3,0): its probe (4,0) holds 0, read as background → node 1 → Lfoot.
    // (4,1): probe u = 6 clamps to 5 (900 mm) → node 2, (2,1) far → Lchest.
    // (5,1): at 900 mm, probe u = 2.78 rounds to 3 → Lchest.
    let expected = [
        LeftFoot,
        LeftFoot,
        FaceLeftBottom,
        LeftFoot,
        LeftFoot,
        Neck,
        FaceLeftBottom,
        FaceLeftBottom,
        LeftChest,
        LeftChest,
    ];
    let mut out = Vec::new();
    tree.label_pixels(&IMG, 6, 2, &pixels, ProbeRounding::Nearest, &mut out);
    assert_eq!(out, expected);
    for (&p, &e) in pixels.iter().zip(&expected) {
        let (u, v) = (p as usize % 6, p as usize / 6);
        assert_eq!(
            tree.label_pixel(&IMG, 6, 2, u, v, ProbeRounding::Nearest),
            e,
            "({u},{v})"
        );
    }
    let forest = Forest::from_trees(vec![tree.clone(), tree.clone(), tree]).unwrap();
    forest.label_pixels(&IMG, 6, 2, &pixels, &mut out);
    assert_eq!(out, expected);
    forest.label_pixels(&IMG, 6, 2, &[], &mut out);
    assert!(out.is_empty());
    assert!(matches!(
        Forest::from_trees(vec![]),
        Err(ForestError::NoTrees)
    ));
}

#[test]
fn rounding_is_to_nearest_by_default_and_floor_on_request() {
    // d(u + 1·s) − d(self) > 0 at 1500 mm: the probe lands at u = 0.67.
    let tree = Tree::parse(b"1\n1 0 0 0 0\n4\n10\n").unwrap();
    let img = [1500, 3000];
    let nearest = tree.label_pixel(&img, 2, 1, 0, 0, ProbeRounding::Nearest);
    let floor = tree.label_pixel(&img, 2, 1, 0, 0, ProbeRounding::Floor);
    assert_eq!((nearest, floor), (BodyPart::Neck, BodyPart::RightFoot));
    let mut forest = Forest::from_trees(vec![tree]).unwrap();
    let mut out = Vec::new();
    forest.label_pixels(&img, 2, 1, &[0], &mut out);
    assert_eq!(out, [BodyPart::Neck]);
    forest.rounding = ProbeRounding::Floor;
    forest.label_pixels(&img, 2, 1, &[0], &mut out);
    assert_eq!(out, [BodyPart::RightFoot]);
}

/// Always 5, always 7, and 7 unless the pixel is > 10 mm deeper than column 0 (then 3).
fn tie_forest() -> Forest {
    let t = |s: &str| Tree::parse(s.as_bytes()).unwrap();
    Forest::from_trees(vec![
        t("0\n5\n"),
        t("0\n7\n"),
        t("1\n0 0 -30000 0 10\n7\n3\n"),
    ])
    .unwrap()
}

#[test]
fn majority_vote_and_the_neighbourhood_tie_rule() {
    use BodyPart::*;
    let forest = tie_forest();
    let mut out = Vec::new();
    // Pixels 0..2 vote {5,7,7} → 7. Pixel 3 votes {5,7,3}: its neighbour (2, 30 mm
    // nearer) adds {5,7,7}, so 7 wins, not the first tree's 5 nor the lowest 3.
    let img = [1000, 1000, 1000, 1030];
    forest.label_pixels(&img, 4, 1, &[0, 1, 2, 3], &mut out);
    assert_eq!(out, [RightThigh, RightThigh, RightThigh, RightThigh]);
    // 100 mm away the neighbour does not vote: a three-way tie, the lowest label (3).
    let img = [1000, 1000, 1000, 1100];
    forest.label_pixels(&img, 4, 1, &[0, 1, 2, 3], &mut out);
    assert_eq!(out, [RightThigh, RightThigh, RightThigh, LeftThigh]);
    // A neighbour that is not among the labelled pixels does not vote either.
    let img = [1000, 1000, 1000, 1030];
    forest.label_pixels(&img, 4, 1, &[0, 1, 3], &mut out);
    assert_eq!(out, [RightThigh, RightThigh, LeftThigh]);
}

#[test]
fn stride_labels_the_grid_and_ties_look_one_stride_away() {
    use BodyPart::*;
    let forest = tie_forest();
    // 6×2: the grid of stride 2 is columns 0, 2, 4 of row 0.
    let img = [
        1000, 1000, 1000, 1000, 1030, 1000, 1000, 1000, 1000, 1000, 1000, 1000,
    ];
    let all: Vec<u32> = (0..12).collect();
    let (mut kept, mut out) = (Vec::new(), Vec::new());
    keep_every(&all, 6, 2, &mut kept);
    assert_eq!(kept, [0, 2, 4]);
    forest.label_pixels_strided(&img, 6, 2, &kept, 2, &mut out);
    // Pixel 4 ties; its grid neighbour 2 (two columns left) votes {5,7,7}.
    assert_eq!(out, [RightThigh, RightThigh, RightThigh]);
    keep_every(&all, 6, 1, &mut kept);
    assert_eq!(kept, all);
    forest.label_pixels_strided(&img, 6, 2, &kept, 1, &mut out);
    let mut plain = Vec::new();
    forest.label_pixels(&img, 6, 2, &all, &mut plain);
    assert_eq!(out, plain);
}

#[test]
fn the_forest_is_looked_for_in_the_env_dir_then_beside_the_workspace() {
    let root = tempfile::tempdir().unwrap();
    let mk = |rel: &str| {
        let d = root.path().join(rel);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join(FOREST_FILES[0]), b"").unwrap();
        d
    };
    let shared = mk("shared/models/pcl-people-forest");
    let env = mk("elsewhere");
    let workspace = root.path().join("repo");
    std::fs::create_dir_all(&workspace).unwrap();
    let none = root.path().join("none");
    let found = |p: Option<PathBuf>| p.map(|p| p.canonicalize().unwrap());
    assert_eq!(
        found(locate_forest_from(Some(env.clone()), &workspace)),
        found(Some(env))
    );
    // An env dir without the files is passed over.
    assert_eq!(
        found(locate_forest_from(Some(none.clone()), &workspace)),
        found(Some(shared.clone()))
    );
    assert_eq!(
        found(locate_forest_from(None, &workspace)),
        found(Some(shared))
    );
    // nothing beside a workspace elsewhere, and no machine-specific fallback
    let deep = root.path().join("a/b/c");
    std::fs::create_dir_all(&deep).unwrap();
    assert_eq!(locate_forest_from(None, &deep), None);
    // and the crate's own lookup finds this project's shared forest, when there is one
    let _ = locate_shared_forest();
}

fn parse_err(s: &str) -> String {
    Tree::parse(s.as_bytes()).unwrap_err().to_string()
}

#[test]
fn parse_errors_say_where_and_what() {
    assert_eq!(
        parse_err(""),
        "line 1: expected the tree depth (an integer 0..=24), found an empty file"
    );
    assert_eq!(
        parse_err("\n  x\n"),
        "line 2: expected the tree depth (an integer 0..=24), found 'x'"
    );
    assert_eq!(
        parse_err("-1\n"),
        "line 1: expected the tree depth (an integer 0..=24), found '-1'"
    );
    assert_eq!(
        parse_err("25\n"),
        "line 1: tree depth 25 refused (at most 24)"
    );
    assert_eq!(
        parse_err("99999999999999999999\n"),
        "line 1: tree depth 99999999999999999999 refused (at most 24)"
    );
    assert_eq!(
        parse_err("2\n1 2 3 4 5\n1 2 x 4 5\n"),
        "node 1 (line 3): expected 5 integers, found 'x'"
    );
    assert_eq!(
        parse_err("1\n1 2 3 4\n0\n0\n"),
        "node 0 (line 2): expected 5 integers, found 4 values"
    );
    assert_eq!(
        parse_err("1\n1 2 3 4 5 6\n0\n0\n"),
        "node 0 (line 2): expected 5 integers, found 6 values"
    );
    assert_eq!(
        parse_err("1\n1 2 3 4 40000\n0\n0\n"),
        "node 0 (line 2): '40000' does not fit in int16"
    );
    assert_eq!(
        parse_err("1\n1 2 3 -32769 0\n0\n0\n"),
        "node 0 (line 2): '-32769' does not fit in int16"
    );
    assert!(Tree::parse(b"1\n-32768 32767 0 0 0\n0\n0\n").is_ok());
    assert_eq!(
        parse_err("1\n1 2 3 4 5\n0\n25\n"),
        "leaf 1 (line 4): label '25' is outside 0..24"
    );
    assert_eq!(
        parse_err("1\n1 2 3 4 5\n0\n-1\n"),
        "leaf 1 (line 4): label '-1' is outside 0..24"
    );
    assert_eq!(
        parse_err("1\n1 2 3 4 5\n0\n1.5\n"),
        "leaf 1 (line 4): expected one label 0..24, found '1.5'"
    );
    assert_eq!(
        parse_err("2\n1 2 3 4 5\n"),
        "the file ends after 1 of the 3 nodes of a depth-2 tree"
    );
    assert_eq!(
        parse_err("1\n1 2 3 4 5\n0\n"),
        "the file ends after 1 of the 2 leaves of a depth-1 tree"
    );
    assert_eq!(
        parse_err("1\n1 2 3 4 5\n0\n0\n\n7\n"),
        "line 6: unexpected '7' after the 2 leaves"
    );
    // CRLF and blank lines are fine.
    let t = Tree::parse(b"1\r\n\r\n 1 2 3 4 5\r\n0\r\n24\r\n").unwrap();
    assert_eq!(t.leaves(), [0, 24]);
    assert_eq!(
        t.nodes()[0],
        Node {
            du1: 1,
            dv1: 2,
            du2: 3,
            dv2: 4,
            thresh: 5
        }
    );
}

fn bz2(data: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::fast());
    e.write_all(data).unwrap();
    e.finish().unwrap()
}

#[test]
fn file_errors_name_the_file_and_unknown_files_load_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("forest2-tree_20.txt.bz2");
    std::fs::write(&bad, bz2(b"2\n1 2 3 4 5\nx 2 3 4 5\n")).unwrap();
    let good = dir.path().join("forest1-tree_20.txt.bz2");
    std::fs::write(&good, bz2(TREE2.as_bytes())).unwrap();
    let err = Forest::load_paths(&[&good, &bad]).unwrap_err().to_string();
    assert_eq!(
        err,
        "forest2-tree_20.txt.bz2: node 1 (line 3): expected 5 integers, found 'x'"
    );
    std::fs::write(&bad, b"BZh91AY&SY garbage").unwrap();
    let err = Forest::load_paths(&[&bad]).unwrap_err().to_string();
    assert!(
        err.starts_with("forest2-tree_20.txt.bz2: bad bzip2 data"),
        "{err}"
    );
    let err = Forest::load_dir(&dir.path().join("nowhere"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("forest1-tree_20.txt.bz2"), "{err}");
    assert!(matches!(
        Forest::load_paths::<&Path>(&[]),
        Err(ForestError::NoTrees)
    ));
    // A valid tree that is not a published one: loads, with a warning naming it.
    let plain = dir.path().join("mine.txt");
    std::fs::write(&plain, TREE2).unwrap();
    let forest = Forest::load_paths(&[&good, &plain]).unwrap();
    assert_eq!(forest.trees()[0], forest.trees()[1]);
    assert_eq!(forest.warnings().len(), 2);
    let w = forest.warnings()[1].to_string();
    assert!(
        w.contains("mine.txt") && w.contains("none of the published"),
        "{w}"
    );
}

const TREE3: &str = "3\n1 0 0 0 5\n-1 2 0 0 0\n0 0 3 -3 -7\n4 4 4 4 4\n0 -9 0 0 1\n\
                     2 0 -2 0 0\n0 0 0 1 -1\n1\n2\n3\n4\n5\n6\n7\n8\n";

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let _ = Tree::from_bytes(&bytes, "random");
        let mut with_magic = b"BZh9".to_vec();
        with_magic.extend_from_slice(&bytes);
        let _ = Tree::from_bytes(&with_magic, "random.bz2");
    }

    #[test]
    fn truncated_or_mutated_trees_never_panic(
        cut in 0usize..200,
        at in 0usize..200,
        byte in any::<u8>(),
        compressed in any::<bool>(),
    ) {
        let mut text = TREE3.as_bytes().to_vec();
        let at = at % text.len();
        text[at] = byte;
        text.truncate(cut.min(text.len()));
        let bytes = if compressed {
            let mut b = bz2(TREE3.as_bytes());
            let at = at % b.len();
            b[at] ^= byte;
            b.truncate(cut.min(b.len()) + 10);
            b
        } else {
            text
        };
        if let Ok(tree) = Tree::from_bytes(&bytes, "mutated") {
            // Whatever parsed must evaluate without panicking.
            let img = [1000u16, 0, BG, 2500];
            let mut out = Vec::new();
            tree.label_pixels(&img, 2, 2, &[0, 1, 2, 3], ProbeRounding::Nearest, &mut out);
            prop_assert_eq!(out.len(), 4);
        }
    }
}

#[test]
fn the_batched_path_agrees_with_the_reference_on_odd_pixel_counts() {
    let tree = Tree::parse(TREE3.as_bytes()).unwrap();
    let (w, h) = (7usize, 5usize);
    let img: Vec<u16> = (0..w * h)
        .map(|i| [0, 800, 1200, 2500, 4000, BG][i * 7 % 6])
        .collect();
    let pixels: Vec<u32> = (0..(w * h) as u32).collect();
    for rounding in [ProbeRounding::Nearest, ProbeRounding::Floor] {
        let mut out = Vec::new();
        tree.label_pixels(&img, w, h, &pixels, rounding, &mut out);
        for (&p, &l) in pixels.iter().zip(&out) {
            let (u, v) = (p as usize % w, p as usize / w);
            assert_eq!(tree.label_pixel(&img, w, h, u, v, rounding), l, "({u},{v})");
        }
    }
}

// ---- The real forest -------------------------------------------------------------

fn real_forest() -> Option<std::sync::Arc<Forest>> {
    shared_forest_for_tests()
}

#[test]
fn the_three_published_trees_load_whole() {
    let Some(forest) = real_forest() else { return };
    assert_eq!(forest.trees().len(), 3);
    assert!(forest.warnings().is_empty(), "{:?}", forest.warnings());
    for t in forest.trees() {
        assert_eq!(t.depth(), 20);
        assert_eq!(t.nodes().len(), (1 << 20) - 1);
        assert_eq!(t.leaves().len(), 1 << 20);
    }
    assert_ne!(forest.trees()[0], forest.trees()[1]);
}

struct Body {
    mm: Vec<u16>,
    pixels: Vec<u32>,
    /// Height above the soles (m) of each pixel in `pixels`.
    height_m: Vec<f64>,
    knee_m: f64,
    hip_m: f64,
    neck_m: f64,
    /// Column of the body's mid-line.
    mid_u: f64,
}

fn rendered_body(noise_sigma_raw: f64, dropout: f64) -> Body {
    let pose = Pose::standing(2.5, 0.8);
    let options = RenderOptions {
        scene: SceneChoice::BodyOnly,
        noise_sigma_raw,
        dropout,
        ..Default::default()
    };
    let raw = render::render_raw(&pose, &options, 0);
    let img = DepthImage::from_raw(&raw, &image::raw_to_mm_table());
    let intr = Intrinsics::BURRUS_DEPTH;
    // Foot joints sit one foot radius (40 mm) above the soles.
    let sole_y = pose[Joint::LeftFoot][1].min(pose[Joint::RightFoot][1]) - 0.04;
    let pixels: Vec<u32> = (0..img.mm.len() as u32)
        .filter(|&i| img.mm[i as usize] != 0)
        .collect();
    let height_m = pixels
        .iter()
        .map(|&i| img.point(&intr, i as usize).unwrap()[1] - sole_y)
        .collect();
    let mm = img
        .mm
        .iter()
        .map(|&d| if d == 0 { BG } else { d })
        .collect();
    let mid = [0.0, pose[Joint::Torso][1], pose[Joint::Torso][2]];
    Body {
        mm,
        pixels,
        height_m,
        knee_m: pose[Joint::LeftKnee][1] - sole_y,
        hip_m: pose[Joint::LeftHip][1] - sole_y,
        neck_m: pose[Joint::Neck][1] - sole_y,
        mid_u: intr.point_to_pixel(mid).unwrap().0,
    }
}

/// Shares (%) that a broken evaluator would not reach.
#[derive(Debug)]
struct Anatomy {
    /// Reported only: on this 1.75 m body, 1.3–1.46 m is shoulders and upper chest.
    #[allow(dead_code)] // read through Debug
    above_1_3_m_face_or_neck: f64,
    above_neck_face_or_neck: f64,
    below_knee_lower_leg: f64,
    right_half_legs_left: f64,
    left_half_legs_right: f64,
}

fn anatomy(body: &Body, labels: &[BodyPart]) -> Anatomy {
    use BodyPart::*;
    let share = |sel: &dyn Fn(usize) -> bool, good: &dyn Fn(BodyPart) -> bool| {
        let idx: Vec<usize> = (0..labels.len()).filter(|&i| sel(i)).collect();
        assert!(idx.len() > 100, "too few pixels selected: {}", idx.len());
        100.0 * idx.iter().filter(|&&i| good(labels[i])).count() as f64 / idx.len() as f64
    };
    let u = |i: usize| (body.pixels[i] % 640) as f64;
    let left_leg = |p: BodyPart| matches!(p, LeftFoot | LeftShank | LeftKnee | LeftThigh);
    let right_leg = |p: BodyPart| matches!(p, RightFoot | RightShank | RightKnee | RightThigh);
    // Leg pixels: below the hips with a leg label of either side.
    let leg = |i: usize| {
        body.height_m[i] < body.hip_m - 0.1 && (left_leg(labels[i]) || right_leg(labels[i]))
    };
    Anatomy {
        above_1_3_m_face_or_neck: share(&|i| body.height_m[i] > 1.3, &|p| p.is_face() || p == Neck),
        above_neck_face_or_neck: share(&|i| body.height_m[i] > body.neck_m, &|p| {
            p.is_face() || p == Neck
        }),
        below_knee_lower_leg: share(&|i| body.height_m[i] < body.knee_m, &|p| {
            matches!(
                p,
                LeftFoot | LeftShank | LeftKnee | RightFoot | RightShank | RightKnee
            )
        }),
        // Subject's left is camera −x: the image's right (u > mid).
        right_half_legs_left: share(&|i| leg(i) && u(i) > body.mid_u, &left_leg),
        left_half_legs_right: share(&|i| leg(i) && u(i) < body.mid_u, &right_leg),
    }
}

fn check_body(noise_sigma_raw: f64, dropout: f64, min_pct: f64) {
    let Some(forest) = real_forest() else { return };
    let body = rendered_body(noise_sigma_raw, dropout);
    let mut labels = Vec::new();
    forest.label_pixels(&body.mm, 640, 480, &body.pixels, &mut labels);
    assert_eq!(labels.len(), body.pixels.len());
    let a = anatomy(&body, &labels);
    eprintln!(
        "noise {noise_sigma_raw} raw, dropout {dropout}: {} pixels, {a:?}",
        body.pixels.len()
    );
    for (what, pct) in [
        ("face/neck above the neck joint", a.above_neck_face_or_neck),
        ("foot/shank/knee below the knees", a.below_knee_lower_leg),
        (
            "left leg labels on the image's right",
            a.right_half_legs_left,
        ),
        (
            "right leg labels on the image's left",
            a.left_half_legs_right,
        ),
    ] {
        assert!(pct >= min_pct, "{what}: {pct:.1} % < {min_pct} %");
    }
    // Per tree too, and the batched evaluation matches the plain one.
    let tree = &forest.trees()[0];
    let mut one = Vec::new();
    tree.label_pixels(&body.mm, 640, 480, &body.pixels, forest.rounding, &mut one);
    for (k, (&p, &l)) in body.pixels.iter().zip(&one).enumerate().step_by(7) {
        let (u, v) = (p as usize % 640, p as usize / 640);
        assert_eq!(
            tree.label_pixel(&body.mm, 640, 480, u, v, forest.rounding),
            l,
            "pixel {k}"
        );
    }
}

#[test]
fn rendered_standing_body_gets_anatomically_coherent_labels() {
    check_body(0.0, 0.0, 70.0);
}

#[test]
fn noisy_rendered_body_still_gets_coherent_labels() {
    check_body(0.5, 0.03, 70.0);
}

#[test]
fn the_real_forest_through_the_cache_is_the_parsed_forest() {
    let Some(dir) = locate_shared_forest() else {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "the PCL forest is required on CI"
        );
        return;
    };
    let cache_dir = tempfile::tempdir().unwrap();
    let cache = TreeCache::new(cache_dir.path());
    let first = Forest::load_dir_cached(&dir, &cache).unwrap();
    for f in Forest::files_in(&dir) {
        let sha: [u8; 32] = Sha256::digest(std::fs::read(&f).unwrap()).into();
        assert!(
            cache.path_for(&sha).is_file(),
            "no cache copy of {}",
            f.display()
        );
    }
    let second = Forest::load_dir_cached(&dir, &cache).unwrap();
    assert_eq!(first.trees().len(), 3);
    for (a, b) in first.trees().iter().zip(second.trees()) {
        assert_eq!(a.depth(), b.depth());
        assert!(a.nodes() == b.nodes() && a.leaves() == b.leaves());
    }
    assert_eq!(first.warnings(), second.warnings());
}

//! Renderer helpers shared by the scene and segmentation tests.
use super::*;
use crate::image::raw_to_mm_table;
use kinect_v1::accel::GRAVITY;
use kinect_v1::render::{render_raw, BodyShape, Pose, RenderOptions, Scene};

/// Rotation taking level-camera coordinates (y up) to those of a camera pitched down by
/// `pitch_degs` then rolled by `roll_degs` (the module's signs), rows.
pub fn level_to_camera(pitch_degs: f64, roll_degs: f64) -> [[f64; 3]; 3] {
    let (sp, cp) = pitch_degs.to_radians().sin_cos();
    let (sr, cr) = roll_degs.to_radians().sin_cos();
    let rp = [[1.0, 0.0, 0.0], [0.0, cp, sp], [0.0, -sp, cp]];
    let rr = [[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]];
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = (0..3).map(|k| rr[i][k] * rp[k][j]).sum();
        }
    }
    m
}

pub fn apply(m: &[[f64; 3]; 3], p: V3) -> V3 {
    [dot(m[0], p), dot(m[1], p), dot(m[2], p)]
}

/// A pose set up for a level camera, seen by the tilted one: the subject stays upright.
pub fn tilt_pose(pose: &Pose, pitch_degs: f64, roll_degs: f64) -> Pose {
    let m = level_to_camera(pitch_degs, roll_degs);
    let mut p = *pose;
    for j in &mut p.joints {
        *j = apply(&m, *j);
    }
    p
}

/// Gravity (m/s², down) read by that camera.
pub fn gravity(pitch_degs: f64, roll_degs: f64) -> V3 {
    scale(up_from_pitch_roll_degs(pitch_degs, roll_degs), -GRAVITY)
}

pub fn options(pitch_degs: f64, roll_degs: f64, noise: bool) -> RenderOptions {
    RenderOptions {
        gravity_mps2: gravity(pitch_degs, roll_degs),
        noise_sigma_raw: if noise { 0.5 } else { 0.0 },
        dropout: if noise { 0.01 } else { 0.0 },
        ..RenderOptions::default()
    }
}

pub fn to_image(raw: &[u16]) -> DepthImage {
    DepthImage::from_raw(raw, &raw_to_mm_table())
}

pub fn render(pose: &Pose, o: &RenderOptions) -> DepthImage {
    to_image(&render_raw(pose, o, 0))
}

/// Nearer depth per pixel of two images (0 = none).
pub fn merge(a: &DepthImage, b: &DepthImage) -> DepthImage {
    let mm =
        a.mm.iter()
            .zip(&b.mm)
            .map(|(&x, &y)| match (x, y) {
                (0, y) => y,
                (x, 0) => x,
                (x, y) => x.min(y),
            })
            .collect();
    DepthImage { mm, ..a.clone() }
}

/// The true scene of `pose` under `o`.
pub fn truth(pose: &Pose, o: &RenderOptions) -> Scene {
    let up = up_from_gravity(o.gravity_mps2).unwrap();
    Scene::board_under(pose, &BodyShape::default(), up)
}

/// A standing subject seen by a camera `height_m` above the floor, pitched and rolled.
pub fn standing(distance_m: f64, height_m: f64, pitch_degs: f64, roll_degs: f64) -> Pose {
    tilt_pose(&Pose::standing(distance_m, height_m), pitch_degs, roll_degs)
}

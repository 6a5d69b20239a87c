//! Test renderer: a posed capsule body standing on a Balance Board on a floor, ray-cast to an
//! 11-bit depth image with the crate's own depth model, and written as a fakenect recording
//! (docs/spec/kinect-v1.md §2.4) plus a JSON file with the true joints.
//!
//! The body: capsules for trunk (neck → torso → pelvis), shoulder and hip girdles, upper arms,
//! forearms, thighs and shanks (the 9 segments of the model, the trunk as two capsules), spheres
//! for the head and hands, capsules for the feet pointing forward from the foot joints.
//!
//! The room: with [`SceneChoice::Fixed`] (for example [`Scene::from_pose_in_board`], what
//! `sesc render-fakenect --from REC` uses) the floor and the board stay where the recording's
//! camera pose puts them, whatever the body does; [`SceneChoice::BoardOnFloor`] instead puts a
//! board under the feet of every pose (convenient for single frames).
//!
//! The sensor's artefacts ([`Artefacts`], each switchable, all off by default): the IR shadow
//! band beside the person (the projector 7.5 cm from the IR camera), lost and flying pixels at
//! depth edges, clustered holes, and depth noise growing with z² (Khoshelham & Oude Elberink
//! 2012: σ_z = 1.425e-3·z² m) before the 11-bit quantisation (whose step also grows with z²).
//!
//! What it does not model: lens distortion, the RGB stream (no `r` records are written).

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use sesc_types::vec3::{add, cross, dot, norm, normalize_or_keep, reject, scale, sub};

use crate::accel::{mps2_to_counts, AxisMap, GRAVITY};
use crate::depth::{self, Intrinsics, HEIGHT, PIXELS, RAW_NO_VALUE, WIDTH};

/// The joints, from the shared vocabulary: the renderer poses the 15 canonical ones
/// ([`Joint::CANONICAL`], indices 0..15).
pub use sesc_types::Joint;

/// 15 joint positions in the camera frame (m), indexed by [`Joint`] (`Joint::CANONICAL` order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub joints: [[f64; 3]; 15],
}

impl std::ops::Index<Joint> for Pose {
    type Output = [f64; 3];
    fn index(&self, j: Joint) -> &[f64; 3] {
        &self.joints[j as usize]
    }
}

impl std::ops::IndexMut<Joint> for Pose {
    fn index_mut(&mut self, j: Joint) -> &mut [f64; 3] {
        &mut self.joints[j as usize]
    }
}

impl Pose {
    /// A quiet stance of a ~1.75 m adult facing a level camera, standing on a Balance Board
    /// (top 53 mm above the floor), feet centred `distance_m` in front of the camera, the floor
    /// `camera_height_m` below the optical centre. The subject's right is +x. The foot joints sit
    /// on the foot capsules' axes, one default foot radius (40 mm) above the board.
    pub fn standing(distance_m: f64, camera_height_m: f64) -> Pose {
        let base = -camera_height_m + BOARD_SIZE_M[2];
        let z = distance_m;
        let p = |x: f64, h: f64, dz: f64| [x, base + h, z + dz];
        let mut pose = Pose {
            joints: [[0.0; 3]; 15],
        };
        pose[Joint::Head] = p(0.0, 1.63, 0.0);
        pose[Joint::Neck] = p(0.0, 1.46, 0.0);
        pose[Joint::Torso] = p(0.0, 1.18, 0.0);
        pose[Joint::RightShoulder] = p(0.19, 1.42, 0.0);
        pose[Joint::LeftShoulder] = p(-0.19, 1.42, 0.0);
        pose[Joint::RightElbow] = p(0.23, 1.13, 0.02);
        pose[Joint::LeftElbow] = p(-0.23, 1.13, 0.02);
        pose[Joint::RightHand] = p(0.25, 0.86, -0.02);
        pose[Joint::LeftHand] = p(-0.25, 0.86, -0.02);
        pose[Joint::RightHip] = p(0.09, 0.92, 0.0);
        pose[Joint::LeftHip] = p(-0.09, 0.92, 0.0);
        pose[Joint::RightKnee] = p(0.10, 0.50, -0.01);
        pose[Joint::LeftKnee] = p(-0.10, 0.50, -0.01);
        pose[Joint::RightFoot] = p(0.11, 0.04, 0.03);
        pose[Joint::LeftFoot] = p(-0.11, 0.04, 0.03);
        pose
    }

    /// The same pose moved by `d` (m).
    pub fn translated(&self, d: [f64; 3]) -> Pose {
        let mut p = *self;
        for j in &mut p.joints {
            *j = add(*j, d);
        }
        p
    }
}

/// Wii Balance Board outer size (m): long side, short side, height (approximate).
pub const BOARD_SIZE_M: [f64; 3] = [0.511, 0.316, 0.053];

/// Segment radii (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BodyShape {
    pub head: f64,
    pub neck: f64,
    pub trunk: f64,
    pub shoulder_girdle: f64,
    pub pelvis: f64,
    pub upper_arm: f64,
    pub forearm: f64,
    pub hand: f64,
    pub thigh: f64,
    pub shank: f64,
    pub foot: f64,
    pub foot_length: f64,
}

impl Default for BodyShape {
    fn default() -> Self {
        BodyShape {
            head: 0.10,
            neck: 0.055,
            trunk: 0.13,
            shoulder_girdle: 0.06,
            pelvis: 0.09,
            upper_arm: 0.045,
            forearm: 0.038,
            hand: 0.05,
            thigh: 0.075,
            shank: 0.055,
            foot: 0.04,
            foot_length: 0.17,
        }
    }
}

/// A plane `normal · p = offset` with `normal` pointing up (unit length).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Plane {
    pub normal: [f64; 3],
    pub offset: f64,
}

/// An oriented box: centre, three orthonormal axes, half extents along them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OrientedBox {
    pub center: [f64; 3],
    pub axes: [[f64; 3]; 3],
    pub half: [f64; 3],
}

/// Everything but the body.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Scene {
    pub floor: Option<Plane>,
    pub board: Option<OrientedBox>,
}

impl Scene {
    /// A board under the feet (its top touching the lowest foot capsule) on a floor, both
    /// perpendicular to `up`, the board's long side along the subject's left-right axis.
    pub fn board_under(pose: &Pose, shape: &BodyShape, up: [f64; 3]) -> Scene {
        let up = normalize_or_keep(up);
        let lf = pose[Joint::LeftFoot];
        let rf = pose[Joint::RightFoot];
        let top = dot(lf, up).min(dot(rf, up)) - shape.foot;
        let floor_h = top - BOARD_SIZE_M[2];
        let lateral = reject(sub(pose[Joint::RightHip], pose[Joint::LeftHip]), up);
        let lateral = normalize_or_keep(lateral);
        let forward = cross(up, lateral);
        let mid = scale(add(lf, rf), 0.5);
        let mid_on_top = add(mid, scale(up, top - dot(mid, up)));
        let center = add(mid_on_top, scale(up, -BOARD_SIZE_M[2] / 2.0));
        Scene {
            floor: Some(Plane {
                normal: up,
                offset: floor_h,
            }),
            board: Some(OrientedBox {
                center,
                axes: [lateral, forward, up],
                half: BOARD_SIZE_M.map(|s| s / 2.0),
            }),
        }
    }
}

impl Scene {
    /// The room of a recording header's `camera.pose_in_board` (`p_board = R·p_camera + t`,
    /// the board frame's origin at the centre of the board's top, z up, x along its long side):
    /// the board (its real outer size) lying on the floor, the floor plane
    /// [`BOARD_SIZE_M`]`[2]` below the board frame's origin. With `board: false`, the floor only.
    pub fn from_pose_in_board(
        rotation: [[f64; 3]; 3],
        translation_m: [f64; 3],
        board: bool,
    ) -> Scene {
        // camera-frame images of the board frame's axes and origin
        let axes = [rotation[0], rotation[1], rotation[2]];
        let origin = std::array::from_fn(|i| {
            -(rotation[0][i] * translation_m[0]
                + rotation[1][i] * translation_m[1]
                + rotation[2][i] * translation_m[2])
        });
        let up = normalize_or_keep(axes[2]);
        let floor = Plane {
            normal: up,
            offset: dot(up, origin) - BOARD_SIZE_M[2],
        };
        Scene {
            floor: Some(floor),
            board: board.then(|| OrientedBox {
                center: add(origin, scale(up, -BOARD_SIZE_M[2] / 2.0)),
                axes: [normalize_or_keep(axes[0]), normalize_or_keep(axes[1]), up],
                half: BOARD_SIZE_M.map(|s| s / 2.0),
            }),
        }
    }
}

/// The Kinect v1's depth artefacts the renderer can add, each switchable (all off by default;
/// [`Artefacts::KINECT_V1`] switches them all on with the literature's magnitudes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Artefacts {
    /// The IR projector's position on the camera's x axis (m): points the projector cannot see
    /// (hidden from it by a nearer surface) have no depth, the shadow band beside the person.
    /// The Kinect v1's baseline is 7.5 cm (Khoshelham & Oude Elberink 2012), the projector on
    /// the camera's own right looking out (−x here: the shadow falls on the person's +x side
    /// in the image, the image's left as displayed). `None`: no shadow.
    pub projector_x_m: Option<f64>,
    /// Depth noise: σ_z = `noise_z2_per_m` · z² (m, z in m), added before quantisation.
    /// Khoshelham & Oude Elberink 2012 (eq. 15, m/f = 2.85e-5, σ_d = 0.5 px): 1.425e-3 / m.
    pub noise_z2_per_m: f64,
    /// At a depth edge (a 4-neighbour more than `edge_jump_m` farther or nearer), the pixel is
    /// lost with probability `edge_dropout`, or else becomes a flying pixel (a depth between
    /// its own and the neighbour's, uniformly) with probability `flying`.
    pub edge_jump_m: f64,
    pub edge_dropout: f64,
    pub flying: f64,
    /// Clustered holes: this many discs per frame at random places, radius 1–`hole_radius_px`.
    pub holes_per_frame: usize,
    pub hole_radius_px: f64,
}

impl Artefacts {
    /// Nothing added.
    pub const NONE: Artefacts = Artefacts {
        projector_x_m: None,
        noise_z2_per_m: 0.0,
        edge_jump_m: 0.05,
        edge_dropout: 0.0,
        flying: 0.0,
        holes_per_frame: 0,
        hole_radius_px: 0.0,
    };
    /// All on: the shadow of a projector 7.5 cm to the camera's −x, σ_z = 1.425e-3·z², a
    /// third of the edge pixels lost and a third flying, 20 holes of up to 4 px a frame.
    pub const KINECT_V1: Artefacts = Artefacts {
        projector_x_m: Some(-0.075),
        noise_z2_per_m: 1.425e-3,
        edge_jump_m: 0.05,
        edge_dropout: 0.33,
        flying: 0.33,
        holes_per_frame: 20,
        hole_radius_px: 4.0,
    };
}

impl Default for Artefacts {
    fn default() -> Self {
        Artefacts::NONE
    }
}

/// What surrounds the body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SceneChoice {
    /// [`Scene::board_under`] each pose, `up` = −gravity of the options.
    BoardOnFloor,
    /// The body alone (everything else is no-return, 2047).
    BodyOnly,
    Fixed(Scene),
}

/// Renderer and recording settings.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    pub intrinsics: Intrinsics,
    pub shape: BodyShape,
    pub scene: SceneChoice,
    /// Gaussian noise added to the fractional raw value before rounding (raw units; 0 = none).
    pub noise_sigma_raw: f64,
    /// Probability that a pixel with a return is dropped to 2047.
    pub dropout: f64,
    pub seed: u64,
    /// Nearer or farther returns become 2047.
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Gravity in the camera frame (m/s², pointing down), written to the `.dump` records and
    /// used for the floor's orientation.
    pub gravity_mps2: [f64; 3],
    /// freenect axes → camera frame; the `.dump` counts are written through its inverse.
    pub accel_axes: AxisMap,
    /// Motor angle written to the `.dump` records (stored as 2× degrees).
    pub tilt_degs: f64,
    /// Recorder wall-clock time of the first record (s).
    pub start_time_s: f64,
    /// Time between frames in the file names; 0 makes fakenect play as fast as it can.
    pub frame_interval_s: f64,
    /// Device timestamp of frame 0 and its step per frame.
    pub first_timestamp: u32,
    pub timestamp_step: u32,
    /// The sensor's artefacts (none by default).
    pub artefacts: Artefacts,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            intrinsics: Intrinsics::BURRUS_DEPTH,
            shape: BodyShape::default(),
            scene: SceneChoice::BoardOnFloor,
            noise_sigma_raw: 0.0,
            dropout: 0.0,
            seed: 1,
            min_range_m: 0.4,
            max_range_m: 8.0,
            gravity_mps2: [0.0, -GRAVITY, 0.0],
            accel_axes: AxisMap::IDENTITY,
            tilt_degs: 0.0,
            start_time_s: 1_290_000_000.0,
            frame_interval_s: 1.0 / 30.0,
            first_timestamp: 7,
            timestamp_step: 1000,
            artefacts: Artefacts::NONE,
        }
    }
}

enum Prim {
    Capsule { a: [f64; 3], b: [f64; 3], r: f64 },
    Plane(Plane),
    Box(OrientedBox),
}

struct Bounded {
    prim: Prim,
    /// Bounding sphere (centre, radius); `None` for unbounded primitives.
    bound: Option<([f64; 3], f64)>,
}

fn body_prims(p: &Pose, s: &BodyShape, up: [f64; 3]) -> Vec<Prim> {
    use Joint::*;
    let cap = |a: Joint, b: Joint, r: f64| Prim::Capsule {
        a: p[a],
        b: p[b],
        r,
    };
    let ball = |c: [f64; 3], r: f64| Prim::Capsule { a: c, b: c, r };
    let pelvis = scale(add(p[LeftHip], p[RightHip]), 0.5);
    let lateral = normalize_or_keep(reject(sub(p[RightHip], p[LeftHip]), up));
    let forward = cross(up, lateral);
    let foot = |j: Joint| Prim::Capsule {
        a: add(p[j], scale(forward, -0.03)),
        b: add(p[j], scale(forward, s.foot_length)),
        r: s.foot,
    };
    vec![
        ball(p[Head], s.head),
        cap(Neck, Head, s.neck),
        cap(Neck, Torso, s.trunk),
        Prim::Capsule {
            a: p[Torso],
            b: pelvis,
            r: s.trunk,
        },
        cap(LeftShoulder, RightShoulder, s.shoulder_girdle),
        cap(LeftHip, RightHip, s.pelvis),
        cap(LeftShoulder, LeftElbow, s.upper_arm),
        cap(RightShoulder, RightElbow, s.upper_arm),
        cap(LeftElbow, LeftHand, s.forearm),
        cap(RightElbow, RightHand, s.forearm),
        ball(p[LeftHand], s.hand),
        ball(p[RightHand], s.hand),
        cap(LeftHip, LeftKnee, s.thigh),
        cap(RightHip, RightKnee, s.thigh),
        cap(LeftKnee, LeftFoot, s.shank),
        cap(RightKnee, RightFoot, s.shank),
        foot(LeftFoot),
        foot(RightFoot),
    ]
}

fn bound(prim: Prim) -> Bounded {
    let bound = match &prim {
        Prim::Capsule { a, b, r } => Some((scale(add(*a, *b), 0.5), norm(sub(*b, *a)) / 2.0 + r)),
        Prim::Box(bx) => Some((bx.center, norm(bx.half))),
        Prim::Plane(_) => None,
    };
    Bounded { prim, bound }
}

/// Ray from the origin along unit `d`: distance to the first hit.
fn hit(prim: &Prim, d: [f64; 3]) -> Option<f64> {
    match prim {
        Prim::Capsule { a, b, r } => hit_capsule(*a, *b, *r, d),
        Prim::Plane(pl) => {
            let nd = dot(pl.normal, d);
            if nd.abs() < 1e-12 {
                return None;
            }
            let t = pl.offset / nd;
            (t > 0.0).then_some(t)
        }
        Prim::Box(bx) => hit_box(bx, d),
    }
}

fn hit_sphere(c: [f64; 3], r: f64, d: [f64; 3]) -> Option<f64> {
    // |t d − c|² = r², |d| = 1
    let b = dot(d, c);
    let disc = b * b - (dot(c, c) - r * r);
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    let t = if b - s > 0.0 { b - s } else { b + s };
    (t > 0.0).then_some(t)
}

fn hit_capsule(a: [f64; 3], b: [f64; 3], r: f64, d: [f64; 3]) -> Option<f64> {
    let axis = sub(b, a);
    let len2 = dot(axis, axis);
    let mut best: Option<f64> = None;
    let mut take = |t: Option<f64>| {
        if let Some(t) = t {
            if best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        }
    };
    if len2 > 1e-18 {
        // Cylinder: points q = t d with |(q − a) − ((q − a)·w) w| = r, w = axis/|axis|.
        let len = len2.sqrt();
        let w = scale(axis, 1.0 / len);
        let oa = scale(a, -1.0); // origin − a
        let dw = dot(d, w);
        let ow = dot(oa, w);
        let dp = sub(d, scale(w, dw));
        let op = sub(oa, scale(w, ow));
        let qa = dot(dp, dp);
        let qb = 2.0 * dot(dp, op);
        let qc = dot(op, op) - r * r;
        if qa > 1e-18 {
            let disc = qb * qb - 4.0 * qa * qc;
            if disc >= 0.0 {
                let s = disc.sqrt();
                for t in [(-qb - s) / (2.0 * qa), (-qb + s) / (2.0 * qa)] {
                    let along = ow + t * dw;
                    if t > 0.0 && (0.0..=len).contains(&along) {
                        take(Some(t));
                        break;
                    }
                }
            }
        }
        take(hit_sphere(b, r, d));
    }
    take(hit_sphere(a, r, d));
    best
}

fn hit_box(bx: &OrientedBox, d: [f64; 3]) -> Option<f64> {
    let o = scale(bx.center, -1.0);
    let (mut tmin, mut tmax) = (f64::NEG_INFINITY, f64::INFINITY);
    for i in 0..3 {
        let ol = dot(o, bx.axes[i]);
        let dl = dot(d, bx.axes[i]);
        if dl.abs() < 1e-12 {
            if ol.abs() > bx.half[i] {
                return None;
            }
            continue;
        }
        let t1 = (-bx.half[i] - ol) / dl;
        let t2 = (bx.half[i] - ol) / dl;
        tmin = tmin.max(t1.min(t2));
        tmax = tmax.min(t1.max(t2));
    }
    if tmax < tmin.max(0.0) {
        return None;
    }
    let t = if tmin > 0.0 { tmin } else { tmax };
    (t > 0.0).then_some(t)
}

/// Small deterministic PRNG (splitmix64) so the crate needs no `rand`; the depth tracker's
/// held-out evaluation draws its scenes with it too.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
    /// Uniform in 0..n.
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    /// Standard normal (Box–Muller).
    pub fn gaussian(&mut self) -> f64 {
        let u1 = self.uniform(0.0, 1.0).max(1e-300);
        let u2 = self.uniform(0.0, 1.0);
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The primitives of one frame: the body, then the board and the floor.
fn scene_prims(pose: &Pose, options: &RenderOptions) -> (Vec<Bounded>, usize) {
    let up = normalize_or_keep(scale(options.gravity_mps2, -1.0));
    let scene = match options.scene {
        SceneChoice::BoardOnFloor => Scene::board_under(pose, &options.shape, up),
        SceneChoice::BodyOnly => Scene::default(),
        SceneChoice::Fixed(s) => s,
    };
    let mut prims: Vec<Bounded> = body_prims(pose, &options.shape, up)
        .into_iter()
        .map(bound)
        .collect();
    if let Some(b) = scene.board {
        prims.push(bound(Prim::Box(b)));
    }
    // everything before the floor can cast a shadow
    let occluders = prims.len();
    if let Some(f) = scene.floor {
        prims.push(bound(Prim::Plane(f)));
    }
    (prims, occluders)
}

/// Nearest hit along the unit ray `d` from the origin, skipping primitives whose bounding
/// sphere the ray misses or that cannot beat `limit`.
fn cast(prims: &[Bounded], d: [f64; 3], limit: f64) -> f64 {
    let mut best = limit;
    for p in prims {
        if let Some((c, r)) = p.bound {
            let along = dot(c, d);
            let perp2 = dot(c, c) - along * along;
            if perp2 > r * r || along - r > best || along + r < 0.0 {
                continue;
            }
        }
        if let Some(t) = hit(&p.prim, d) {
            best = best.min(t);
        }
    }
    best
}

/// `prim` moved by `d`.
fn shifted(b: &Bounded, d: [f64; 3]) -> Bounded {
    let prim = match &b.prim {
        Prim::Capsule { a, b, r } => Prim::Capsule {
            a: add(*a, d),
            b: add(*b, d),
            r: *r,
        },
        Prim::Box(bx) => Prim::Box(OrientedBox {
            center: add(bx.center, d),
            ..*bx
        }),
        Prim::Plane(pl) => Prim::Plane(Plane {
            normal: pl.normal,
            offset: pl.offset + dot(pl.normal, d),
        }),
    };
    bound(prim)
}

/// The true depth z (m) per pixel, `None` where the ray hits nothing (or, with
/// [`Artefacts::projector_x_m`], where the projector cannot light the point).
pub fn render_depth_m(pose: &Pose, options: &RenderOptions) -> Vec<Option<f64>> {
    let (prims, occluders) = scene_prims(pose, options);
    // the occluders seen from the projector (moved so that the projector is the origin)
    let projector = options.artefacts.projector_x_m.map(|x| [x, 0.0, 0.0]);
    let from_projector: Vec<Bounded> = match projector {
        Some(e) => prims[..occluders]
            .iter()
            .map(|b| shifted(b, scale(e, -1.0)))
            .collect(),
        None => Vec::new(),
    };
    let k = &options.intrinsics;
    let mut out = vec![None; PIXELS];
    for v in 0..HEIGHT {
        for u in 0..WIDTH {
            let ray = k.ray(u as f64, v as f64);
            let d = normalize_or_keep(ray);
            let best = cast(&prims, d, f64::INFINITY);
            if !best.is_finite() {
                continue;
            }
            let p = scale(d, best);
            if let Some(e) = projector {
                // lit only if nothing lies between the projector and the point
                let q = sub(p, e);
                let len = norm(q);
                let t = cast(&from_projector, scale(q, 1.0 / len), f64::INFINITY);
                if t < len - 0.003 {
                    continue;
                }
            }
            out[v * WIDTH + u] = Some(p[2]);
        }
    }
    out
}

/// Edge dropouts, flying pixels and holes on a depth image (m), in place.
fn apply_edge_and_hole_artefacts(z: &mut [Option<f64>], a: &Artefacts, rng: &mut SplitMix64) {
    if a.edge_dropout > 0.0 || a.flying > 0.0 {
        let orig = z.to_vec();
        for v in 0..HEIGHT {
            for u in 0..WIDTH {
                let i = v * WIDTH + u;
                let Some(zi) = orig[i] else { continue };
                // the neighbour across the largest jump
                let mut far: Option<f64> = None;
                for (du, dv) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                    let (nu, nv) = (u as i64 + du, v as i64 + dv);
                    if nu < 0 || nv < 0 || nu >= WIDTH as i64 || nv >= HEIGHT as i64 {
                        continue;
                    }
                    if let Some(zn) = orig[nv as usize * WIDTH + nu as usize] {
                        if (zn - zi).abs() > a.edge_jump_m
                            && far.is_none_or(|f| (zn - zi).abs() > (f - zi).abs())
                        {
                            far = Some(zn);
                        }
                    }
                }
                let Some(zn) = far else { continue };
                let x = rng.uniform(0.0, 1.0);
                if x < a.edge_dropout {
                    z[i] = None;
                } else if x < a.edge_dropout + a.flying {
                    z[i] = Some(zi + rng.uniform(0.0, 1.0) * (zn - zi));
                }
            }
        }
    }
    for _ in 0..a.holes_per_frame {
        let cu = rng.uniform(0.0, 1.0) * WIDTH as f64;
        let cv = rng.uniform(0.0, 1.0) * HEIGHT as f64;
        let r = 1.0 + rng.uniform(0.0, 1.0) * (a.hole_radius_px - 1.0).max(0.0);
        let (u0, u1) = (
            (cu - r).floor().max(0.0) as usize,
            ((cu + r).ceil() as usize).min(WIDTH - 1),
        );
        let (v0, v1) = (
            (cv - r).floor().max(0.0) as usize,
            ((cv + r).ceil() as usize).min(HEIGHT - 1),
        );
        for v in v0..=v1 {
            for u in u0..=u1 {
                let (du, dv) = (u as f64 - cu, v as f64 - cv);
                if du * du + dv * dv <= r * r {
                    z[v * WIDTH + u] = None;
                }
            }
        }
    }
}

/// Renders one raw 11-bit frame (artefacts, noise, dropout, range limits and quantisation
/// applied).
pub fn render_raw(pose: &Pose, options: &RenderOptions, frame_index: u64) -> Vec<u16> {
    let mut rng = SplitMix64(
        options
            .seed
            .wrapping_mul(0x2545_F491_4F6C_DD1D)
            .wrapping_add(frame_index),
    );
    let a = &options.artefacts;
    let mut z = render_depth_m(pose, options);
    apply_edge_and_hole_artefacts(&mut z, a, &mut rng);
    z.into_iter()
        .map(|z| match z {
            Some(z) if z >= options.min_range_m && z <= options.max_range_m => {
                if options.dropout > 0.0 && rng.uniform(0.0, 1.0) < options.dropout {
                    return RAW_NO_VALUE;
                }
                let z = if a.noise_z2_per_m > 0.0 {
                    z + a.noise_z2_per_m * z * z * rng.gaussian()
                } else {
                    z
                };
                let mut r = depth::m_to_raw_f64(z);
                if options.noise_sigma_raw > 0.0 {
                    r += options.noise_sigma_raw * rng.gaussian();
                }
                depth::quantise_raw(r)
            }
            _ => RAW_NO_VALUE,
        })
        .collect()
}

/// One written frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RenderedFrame {
    pub index: usize,
    pub depth_file: String,
    pub accel_file: String,
    pub record_time_s: f64,
    pub device_timestamp: u32,
    pub accel_counts: [i16; 3],
    /// Joint name → camera-frame position (m).
    pub joints: std::collections::BTreeMap<String, [f64; 3]>,
}

/// What [`render_fakenect_dir`] wrote.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RenderedRecording {
    pub format: String,
    pub version: u32,
    pub dir: PathBuf,
    pub intrinsics: Intrinsics,
    pub depth_model: String,
    pub gravity_mps2: [f64; 3],
    pub tilt_degs: f64,
    pub frames: Vec<RenderedFrame>,
}

/// Name of the ground-truth file written into the recording directory (fakenect ignores it).
pub const TRUTH_FILE: &str = "sesc-truth.json";

/// Encodes a depth record as Debian 0.5.3's fakenect reads it: one header line, then the raw
/// values as host-order (little-endian) `u16`.
pub fn encode_depth_pgm(raw: &[u16]) -> Vec<u8> {
    let mut out = Vec::with_capacity(20 + raw.len() * 2);
    out.extend_from_slice(format!("P5 {WIDTH} {HEIGHT} 65535\n").as_bytes());
    for v in raw {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// The 12-byte `freenect_raw_tilt_state` as stored in `.dump` records.
pub fn encode_accel_dump(counts: [i16; 3], tilt_degs: f64, status: i32) -> [u8; 12] {
    let mut b = [0u8; 12];
    b[0..2].copy_from_slice(&counts[0].to_le_bytes());
    b[2..4].copy_from_slice(&counts[1].to_le_bytes());
    b[4..6].copy_from_slice(&counts[2].to_le_bytes());
    b[6] = ((tilt_degs * 2.0).round().clamp(-128.0, 127.0) as i8) as u8;
    b[8..12].copy_from_slice(&status.to_le_bytes());
    b
}

/// The recorder's file-name format `"%c-%f-%u.%s"`.
pub fn record_name(kind: char, time_s: f64, timestamp: u32, ext: &str) -> String {
    format!("{kind}-{time_s:.6}-{timestamp}.{ext}")
}

/// Renders `frames` and writes a fakenect recording into `dir` (created if missing): per frame
/// an `a` record (accelerometer) then a `d` record (depth), `INDEX.txt` written last, and
/// [`TRUTH_FILE`] with the true joints.
pub fn render_fakenect_dir(
    dir: &Path,
    frames: &[Pose],
    options: &RenderOptions,
) -> io::Result<RenderedRecording> {
    fs::create_dir_all(dir)?;
    let counts = mps2_to_counts(options.accel_axes.to_freenect(options.gravity_mps2));
    let dump = encode_accel_dump(counts, options.tilt_degs, 0);
    let mut index = String::new();
    let mut written = Vec::with_capacity(frames.len());
    for (i, pose) in frames.iter().enumerate() {
        let t = options.start_time_s + i as f64 * options.frame_interval_s;
        let ts = options
            .first_timestamp
            .wrapping_add((i as u32).wrapping_mul(options.timestamp_step));
        let prev_ts = if i == 0 {
            0
        } else {
            ts.wrapping_sub(options.timestamp_step)
        };
        let accel_file = record_name('a', t, prev_ts, "dump");
        let depth_file = record_name('d', t, ts, "pgm");
        fs::write(dir.join(&accel_file), dump)?;
        let raw = render_raw(pose, options, i as u64);
        fs::write(dir.join(&depth_file), encode_depth_pgm(&raw))?;
        index.push_str(&accel_file);
        index.push('\n');
        index.push_str(&depth_file);
        index.push('\n');
        written.push(RenderedFrame {
            index: i,
            depth_file,
            accel_file,
            record_time_s: t,
            device_timestamp: ts,
            accel_counts: counts,
            joints: Joint::CANONICAL
                .iter()
                .map(|j| (j.name().to_string(), pose[*j]))
                .collect(),
        });
    }
    let rec = RenderedRecording {
        format: "sesc-kinect-truth".into(),
        version: 1,
        dir: dir.to_path_buf(),
        intrinsics: options.intrinsics,
        depth_model: "magnenat-tan: z_m = 0.1236 * tan(raw / 2842.5 + 1.1863)".into(),
        gravity_mps2: options.gravity_mps2,
        tilt_degs: options.tilt_degs,
        frames: written,
    };
    let mut truth = fs::File::create(dir.join(TRUTH_FILE))?;
    serde_json::to_writer_pretty(&mut truth, &rec).map_err(io::Error::other)?;
    truth.write_all(b"\n")?;
    let tmp = dir.join("INDEX.txt.tmp");
    fs::write(&tmp, index)?;
    fs::rename(tmp, dir.join("INDEX.txt"))?;
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capsule_and_box_hits() {
        // sphere of r 0.1 at z 2 on the axis: hit at 1.9
        let t = hit_capsule([0.0, 0.0, 2.0], [0.0, 0.0, 2.0], 0.1, [0.0, 0.0, 1.0]).unwrap();
        assert!((t - 1.9).abs() < 1e-12);
        // horizontal capsule across the axis at z 3: hit its side at 2.9
        let t = hit_capsule([-1.0, 0.0, 3.0], [1.0, 0.0, 3.0], 0.1, [0.0, 0.0, 1.0]).unwrap();
        assert!((t - 2.9).abs() < 1e-12);
        // capsule along the axis, seen end-on: the near cap
        let t = hit_capsule([0.0, 0.0, 2.0], [0.0, 0.0, 3.0], 0.2, [0.0, 0.0, 1.0]).unwrap();
        assert!((t - 1.8).abs() < 1e-12);
        assert!(hit_capsule([1.0, 0.0, 3.0], [2.0, 0.0, 3.0], 0.1, [0.0, 0.0, 1.0]).is_none());
        let bx = OrientedBox {
            center: [0.0, 0.0, 4.0],
            axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            half: [0.5, 0.5, 0.25],
        };
        assert!((hit_box(&bx, [0.0, 0.0, 1.0]).unwrap() - 3.75).abs() < 1e-12);
    }

    #[test]
    fn body_board_and_floor_appear_where_expected() {
        let pose = Pose::standing(2.5, 0.8);
        let o = RenderOptions::default();
        let z = render_depth_m(&pose, &o);
        let k = o.intrinsics;
        let at = |p: [f64; 3]| {
            let (u, v, _) = k.point_to_pixel(p).unwrap();
            z[v.round() as usize * WIDTH + u.round() as usize]
        };
        // torso: front surface = joint z − trunk radius
        let zt = at(pose[Joint::Torso]).unwrap();
        assert!((zt - (2.5 - 0.13)).abs() < 0.01, "torso {zt}");
        // the subject's right hand is at +x → left half of the image
        let (u, _, _) = k.point_to_pixel(pose[Joint::RightHand]).unwrap();
        assert!(u < k.cx);
        // floor far below-right of the body: ~ on the plane y = −0.8
        let (uf, vf, _) = k.point_to_pixel([1.0, -0.8, 2.0]).unwrap();
        let zf = z[vf.round() as usize * WIDTH + uf.round() as usize].unwrap();
        let p = k.pixel_to_point(uf.round(), vf.round(), zf);
        assert!((p[1] + 0.8).abs() < 1e-6, "floor y {}", p[1]);
        // board top between the feet is 53 mm above the floor
        let mid = scale(add(pose[Joint::LeftFoot], pose[Joint::RightFoot]), 0.5);
        let front_top = [mid[0], -0.8 + 0.053, 2.5 - 0.15];
        let zb = at(front_top).unwrap();
        assert!(zb < 2.5 && zb > 2.2, "board {zb}");
        // sky above the head: nothing
        assert_eq!(at([0.0, 1.5, 2.5]), None);
    }

    #[test]
    fn the_room_of_a_camera_pose_is_the_board_under_a_standing_pose() {
        let pose = Pose::standing(2.5, 0.8);
        let fixed = Scene::from_pose_in_board(
            [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
            [0.0, 2.5, 0.8 - BOARD_SIZE_M[2]],
            true,
        );
        let under = Scene::board_under(&pose, &BodyShape::default(), [0.0, 1.0, 0.0]);
        let (f, u) = (fixed.floor.unwrap(), under.floor.unwrap());
        assert!((f.offset - u.offset).abs() < 1e-9 && (f.offset + 0.8).abs() < 1e-9);
        let (fb, ub) = (fixed.board.unwrap(), under.board.unwrap());
        assert!((fb.center[1] - ub.center[1]).abs() < 1e-9);
        assert!((fb.center[2] - 2.5).abs() < 1e-9, "{:?}", fb.center);
        assert_eq!(fb.half, ub.half);
        assert!(Scene::from_pose_in_board(
            [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
            [0.0, 2.5, 0.747],
            false
        )
        .board
        .is_none());
    }

    #[test]
    fn the_shadow_band_lies_on_one_side_of_the_body_and_artefacts_are_switchable() {
        let pose = Pose::standing(2.5, 0.8);
        let plain = RenderOptions::default();
        let shadowed = RenderOptions {
            artefacts: Artefacts {
                projector_x_m: Some(-0.075),
                ..Artefacts::NONE
            },
            ..RenderOptions::default()
        };
        let a = render_depth_m(&pose, &plain);
        let b = render_depth_m(&pose, &shadowed);
        // a shadow pixel has the occluder on the projector's side (−x: higher u) and the far
        // surface it darkens on the other
        let (mut shadow, mut beside_occluder) = (0usize, 0usize);
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!(y.is_none() || y == x, "the shadow only removes returns");
            if x.is_none() || y.is_some() {
                continue;
            }
            shadow += 1;
            let (u, row) = (i % WIDTH, i - i % WIDTH);
            let toward_projector = (u + 1..WIDTH)
                .find_map(|uu| b[row + uu])
                .unwrap_or(f64::INFINITY);
            let away = (0..u)
                .rev()
                .find_map(|uu| b[row + uu])
                .unwrap_or(f64::INFINITY);
            if toward_projector < away {
                beside_occluder += 1;
            }
        }
        assert!(shadow > 500, "shadow pixels {shadow}");
        assert!(
            beside_occluder * 10 > shadow * 9,
            "{beside_occluder} of {shadow} shadow pixels have the occluder on the projector side"
        );
        // every artefact off = the plain image; on = different, same seed same image
        assert_eq!(
            render_raw(&pose, &plain, 3),
            render_raw(
                &pose,
                &RenderOptions {
                    artefacts: Artefacts::NONE,
                    ..plain.clone()
                },
                3
            )
        );
        let all = RenderOptions {
            artefacts: Artefacts::KINECT_V1,
            ..RenderOptions::default()
        };
        assert_ne!(render_raw(&pose, &plain, 3), render_raw(&pose, &all, 3));
        assert_eq!(render_raw(&pose, &all, 3), render_raw(&pose, &all, 3));
    }

    #[test]
    fn encodings() {
        let pgm = encode_depth_pgm(&[1, 0x0203]);
        assert_eq!(&pgm[..17], b"P5 640 480 65535\n");
        assert_eq!(&pgm[17..], &[1, 0, 3, 2]);
        let d = encode_accel_dump([10, -819, 20], 3.0, 0);
        assert_eq!(d, [10, 0, 0xCD, 0xFC, 20, 0, 6, 0, 0, 0, 0, 0]);
        assert_eq!(
            record_name('d', 1290000000.0333333, 1007, "pgm"),
            "d-1290000000.033333-1007.pgm"
        );
    }
}

//! The scene around the person: gravity from the accelerometer, the floor plane (RANSAC
//! around gravity, then weighted least squares), the Balance Board lying on it, and from both
//! the camera's pose in the board frame (shared/docs/recording-format.md, "Frames").
//!
//! All points are in the camera frame (m): +z optical axis, +y up, +x = y × z.
//!
//! Signs used throughout:
//! - `up` is the unit vector opposite to gravity, in the camera frame (level camera: [0, 1, 0]).
//! - **pitch** (degrees) = asin(−up_z): positive when the camera looks **down** (its optical
//!   axis below the horizon).
//! - **roll** (degrees) = atan2(−up_x, up_y): positive when the camera's +x side (its own left,
//!   the facing subject's right) is **lower**.
//! - a plane is `normal · p = offset` with `normal` pointing up, so a point's height above the
//!   floor is `normal · p − offset` and the camera's height above the floor is `−offset`.

use kinect_v1::render::BOARD_SIZE_M;
use kinect_v1::Intrinsics;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::image::DepthImage;

/// Height of the board's top surface above the floor (m).
pub const BOARD_TOP_M: f64 = BOARD_SIZE_M[2];
/// The board's long side (the subject's left-right), m.
pub const BOARD_LENGTH_M: f64 = BOARD_SIZE_M[0];
/// The board's short side (the subject's front-back), m.
pub const BOARD_WIDTH_M: f64 = BOARD_SIZE_M[1];

/// Depth step of one raw unit at depth `z_m` (shared/docs/kinect-v1.md §3.3: ≈ 0.00307·z² m).
pub fn depth_step_m(z_m: f64) -> f64 {
    0.00307 * z_m * z_m
}

pub(crate) type V3 = [f64; 3];

pub(crate) fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub(crate) fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub(crate) fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
/// `None` for a (near) zero or non-finite vector.
pub(crate) fn normalize(a: V3) -> Option<V3> {
    let n = norm(a);
    (n.is_finite() && n > 1e-12).then(|| scale(a, 1.0 / n))
}
/// `a` with its component along the unit vector `n` removed.
pub(crate) fn reject(a: V3, n: V3) -> V3 {
    sub(a, scale(n, dot(a, n)))
}
/// Angle between two unit vectors, degrees.
pub fn angle_degs(a: V3, b: V3) -> f64 {
    dot(a, b).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Small deterministic PRNG (xorshift64*): RANSAC must give the same answer on the same frame.
#[derive(Debug, Clone)]
pub(crate) struct XorShift(u64);

impl XorShift {
    pub(crate) fn new(seed: u64) -> XorShift {
        XorShift(seed ^ 0x9E37_79B9_7F4A_7C15 | 1)
    }
    pub(crate) fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in `0..n` (`n` > 0).
    pub(crate) fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }
}

// ---------------------------------------------------------------------------------------------
// Gravity

/// Running mean of accelerometer samples (m/s², camera frame, pointing down).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GravityMean {
    sum_mps2: V3,
    count: u64,
}

impl GravityMean {
    pub fn new() -> GravityMean {
        GravityMean::default()
    }

    /// Adds a sample; refuses (returns false) non-finite ones and those whose magnitude is
    /// outside 0.5–1.5 g, which are bumps or a moving camera rather than gravity.
    pub fn push(&mut self, mps2: V3) -> bool {
        let g = norm(mps2);
        let ok = g.is_finite() && (0.5 * 9.80665..=1.5 * 9.80665).contains(&g);
        if ok {
            self.sum_mps2 = add(self.sum_mps2, mps2);
            self.count += 1;
        }
        ok
    }

    /// Samples accepted so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The mean gravity vector (m/s²), `None` before the first sample.
    pub fn mean_mps2(&self) -> Option<V3> {
        (self.count > 0).then(|| scale(self.sum_mps2, 1.0 / self.count as f64))
    }

    /// `up` = −gravity, normalised.
    pub fn up(&self) -> Option<V3> {
        self.mean_mps2().and_then(up_from_gravity)
    }

    pub fn reset(&mut self) {
        *self = GravityMean::default();
    }
}

/// `up` (unit) from a gravity reading pointing down; `None` for a zero vector.
pub fn up_from_gravity(gravity_mps2: V3) -> Option<V3> {
    normalize(scale(gravity_mps2, -1.0))
}

/// (pitch, roll) in degrees of the camera whose `up` vector is given (signs: module docs).
pub fn pitch_roll_degs(up: V3) -> (f64, f64) {
    let pitch = (-up[2]).clamp(-1.0, 1.0).asin().to_degrees();
    let roll = (-up[0]).atan2(up[1]).to_degrees();
    (pitch, roll)
}

/// The inverse of [`pitch_roll_degs`]: `up` of a camera pitched and rolled by these angles.
pub fn up_from_pitch_roll_degs(pitch_degs: f64, roll_degs: f64) -> V3 {
    let (sp, cp) = pitch_degs.to_radians().sin_cos();
    let (sr, cr) = roll_degs.to_radians().sin_cos();
    [-cp * sr, cp * cr, -sp]
}

// ---------------------------------------------------------------------------------------------
// Floor

/// What went wrong fitting the scene.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    #[error("floor: only {points} depth points in range (need {needed})")]
    TooFewPoints { points: usize, needed: usize },
    #[error("no floor visible: the best plane within {cone_degs:.0}° of up has {best_inliers} inliers (need {needed})")]
    NoFloor {
        best_inliers: usize,
        needed: usize,
        cone_degs: f64,
    },
}

/// RANSAC floor-fit settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorSettings {
    /// Sample every `stride_px`-th pixel in both directions.
    pub stride_px: usize,
    pub iterations: usize,
    /// Hypotheses whose normal is farther than this from the accelerometer's up are skipped.
    pub max_tilt_from_up_degs: f64,
    /// The same without an accelerometer, around the camera's +y.
    pub max_tilt_without_accel_degs: f64,
    /// Inlier distance `tolerance_m + tolerance_per_m2 · z²`: the depth noise grows as z², and
    /// on a floor seen at a grazing angle only part of it shows across the plane.
    pub tolerance_m: f64,
    pub tolerance_per_m2: f64,
    /// Fewer inliers (of the subsampled points) than this: no floor.
    pub min_inliers: usize,
    /// A plane at least `lower_plane_gap_m` below the one with most inliers, within
    /// `parallel_degs` of it, with at least this fraction of its inliers and about as flat,
    /// wins: the floor under a large table or stage.
    pub lowest_plane_fraction: f64,
    pub parallel_degs: f64,
    pub lower_plane_gap_m: f64,
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Least-squares passes (inliers re-selected with the refined plane each time).
    pub refine_passes: usize,
    pub seed: u64,
}

impl Default for FloorSettings {
    fn default() -> Self {
        FloorSettings {
            stride_px: 4,
            iterations: 400,
            max_tilt_from_up_degs: 10.0,
            max_tilt_without_accel_degs: 35.0,
            tolerance_m: 0.012,
            tolerance_per_m2: 0.0015,
            min_inliers: 400,
            lowest_plane_fraction: 0.6,
            parallel_degs: 2.0,
            lower_plane_gap_m: 0.04,
            min_range_m: 0.4,
            max_range_m: 6.0,
            refine_passes: 3,
            seed: 0x5E5C,
        }
    }
}

/// The floor: `normal · p = offset_m` (camera frame), `normal` a unit vector pointing up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorPlane {
    pub normal: V3,
    pub offset_m: f64,
    /// Inliers of the final least-squares pass (subsampled points).
    pub inliers: usize,
    /// RMS distance of those inliers from the plane (m).
    pub rms_m: f64,
}

impl FloorPlane {
    /// Height of `p` above the floor (m).
    pub fn height_m(&self, p: V3) -> f64 {
        dot(self.normal, p) - self.offset_m
    }

    /// The camera's height above the floor (m) = −offset.
    pub fn camera_height_m(&self) -> f64 {
        -self.offset_m
    }

    /// (pitch, roll) in degrees of the camera relative to this floor.
    pub fn pitch_roll_degs(&self) -> (f64, f64) {
        pitch_roll_degs(self.normal)
    }
}

fn fit_plane_weighted(points: &[(V3, f64)]) -> Option<(V3, f64)> {
    let wsum: f64 = points.iter().map(|(_, w)| w).sum();
    if points.len() < 3 || wsum <= 0.0 {
        return None;
    }
    let mut c = [0.0; 3];
    for (p, w) in points {
        c = add(c, scale(*p, *w));
    }
    let c = scale(c, 1.0 / wsum);
    let mut m = Matrix3::<f64>::zeros();
    for (p, w) in points {
        let d = Vector3::from(sub(*p, c));
        m += d * d.transpose() * *w;
    }
    let eig = SymmetricEigen::new(m);
    let (i, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let n = eig.eigenvectors.column(i);
    let n = normalize([n[0], n[1], n[2]])?;
    Some((n, dot(n, c)))
}

/// Fits the floor on `image`. `up_prior` is the accelerometer's up (or `None`: the camera's +y
/// with the wider cone). Returns the plane near up with most inliers, or a large parallel one
/// below it, refined by weighted least squares.
pub fn fit_floor(
    image: &DepthImage,
    intrinsics: &Intrinsics,
    up_prior: Option<V3>,
    settings: &FloorSettings,
) -> Result<FloorPlane, SceneError> {
    let (prior, cone_degs) = match up_prior.and_then(normalize) {
        Some(up) => (up, settings.max_tilt_from_up_degs),
        None => ([0.0, 1.0, 0.0], settings.max_tilt_without_accel_degs),
    };
    let cos_cone = cone_degs.to_radians().cos();
    let stride = settings.stride_px.max(1);
    let min_mm = (settings.min_range_m * 1000.0).max(1.0);
    let max_mm = settings.max_range_m * 1000.0;
    let mut points: Vec<V3> = Vec::with_capacity(image.mm.len() / (stride * stride) + 1);
    for v in (0..image.height).step_by(stride) {
        for u in (0..image.width).step_by(stride) {
            let z = image.mm[v * image.width + u] as f64;
            if z >= min_mm && z <= max_mm {
                points.push(intrinsics.pixel_to_point(u as f64, v as f64, z / 1000.0));
            }
        }
    }
    let needed = settings.min_inliers.max(3);
    if points.len() < needed {
        return Err(SceneError::TooFewPoints {
            points: points.len(),
            needed,
        });
    }
    let tol = |p: &V3| settings.tolerance_m + settings.tolerance_per_m2 * p[2] * p[2];
    let count = |n: V3, d: f64| {
        points
            .iter()
            .filter(|p| (dot(n, **p) - d).abs() < tol(p))
            .count()
    };

    let mut rng = XorShift::new(settings.seed);
    let mut hypotheses: Vec<(usize, V3, f64)> = Vec::new();
    for _ in 0..settings.iterations {
        let a = points[rng.below(points.len())];
        let b = points[rng.below(points.len())];
        let c = points[rng.below(points.len())];
        let Some(mut n) = normalize(cross(sub(b, a), sub(c, a))) else {
            continue;
        };
        if dot(n, prior) < 0.0 {
            n = scale(n, -1.0);
        }
        if dot(n, prior) < cos_cone {
            continue;
        }
        let d = dot(n, a);
        let k = count(n, d);
        hypotheses.push((k, n, d));
    }
    let best = hypotheses.iter().map(|h| h.0).max().unwrap_or(0);
    if best < needed {
        return Err(SceneError::NoFloor {
            best_inliers: best,
            needed,
            cone_degs,
        });
    }
    let refine = |mut n: V3, mut d: f64| -> FloorPlane {
        let mut inliers: Vec<(V3, f64)> = Vec::with_capacity(best * 2);
        let mut rms = f64::INFINITY;
        for _ in 0..settings.refine_passes.max(1) {
            inliers.clear();
            // Tukey's biweight on top of 1/tol²: points at the edge of the band (a wall's
            // foot, the board's front face) pull less
            inliers.extend(points.iter().filter_map(|p| {
                let t = tol(p);
                let r = (dot(n, *p) - d) / t;
                (r.abs() < 1.0).then(|| (*p, (1.0 - r * r).powi(2) / (t * t)))
            }));
            let Some((n2, d2)) = fit_plane_weighted(&inliers) else {
                break;
            };
            (n, d) = if dot(n2, prior) < 0.0 {
                (scale(n2, -1.0), -d2)
            } else {
                (n2, d2)
            };
            let ss: f64 = inliers.iter().map(|(p, _)| (dot(n, *p) - d).powi(2)).sum();
            rms = (ss / inliers.len().max(1) as f64).sqrt();
        }
        FloorPlane {
            normal: n,
            offset_m: d,
            inliers: inliers.len(),
            rms_m: rms,
        }
    };
    let (_, n0, d0) = *hypotheses
        .iter()
        .max_by_key(|h| h.0)
        .expect("best > 0 means a hypothesis");
    let mut floor = refine(n0, d0);
    // A distinct lower plane parallel to the best one (the floor under a large table or a
    // stage) wins if it is nearly as large and as flat. Only parallel ones: a slanted
    // hypothesis through the floor also has a low offset.
    let floor_count = (best as f64 * settings.lowest_plane_fraction).ceil() as usize;
    let lower: Vec<(V3, f64)> = hypotheses
        .iter()
        .filter(|h| {
            h.0 >= floor_count
                && angle_degs(h.1, floor.normal) < settings.parallel_degs
                && h.2 < floor.offset_m - settings.lower_plane_gap_m
        })
        .map(|h| (h.1, h.2))
        .collect();
    if let Some(&(n1, d1)) = lower.iter().min_by(|a, b| a.1.total_cmp(&b.1)) {
        let low = refine(n1, d1);
        if low.inliers >= floor_count
            && low.rms_m <= 1.5 * floor.rms_m + 0.003
            && angle_degs(low.normal, floor.normal) < settings.parallel_degs
            && low.offset_m < floor.offset_m - settings.lower_plane_gap_m
        {
            floor = low;
        }
    }
    if floor.inliers < needed {
        return Err(SceneError::NoFloor {
            best_inliers: floor.inliers,
            needed,
            cone_degs,
        });
    }
    Ok(floor)
}

// ---------------------------------------------------------------------------------------------
// Board

/// Board-finding settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardSettings {
    pub top_height_m: f64,
    pub length_m: f64,
    pub width_m: f64,
    /// Points from `band_below_m` below to `band_m + band_per_m2 · z²` above the top height
    /// are top candidates (tight below: the front face's upper rows would pull the front edge
    /// toward the camera).
    pub band_m: f64,
    pub band_below_m: f64,
    pub band_per_m2: f64,
    /// Points from `face_min_m` above the floor to `face_gap_m` below the top, between the
    /// ends, are the front face; their median position is the front edge.
    pub face_min_m: f64,
    pub face_gap_m: f64,
    /// Fewer face points than this: the front edge comes from the top's front-most points.
    pub min_face_points: usize,
    /// Candidates are clustered on the floor on a grid of this cell size...
    pub cell_m: f64,
    /// ...linking cells up to this many cells apart (bridges the gaps the feet cut in the top).
    pub link_cells: i64,
    /// Fewer top points than this: no board.
    pub min_points: usize,
    pub max_range_m: f64,
    /// Sample every `stride_px`-th pixel (1 = all; the top is only ~20 rows tall at 2.5 m).
    pub stride_px: usize,
    /// Bin width (m) for the per-bin edge extremes.
    pub edge_bin_m: f64,
    /// A candidate is refused when its measured top is farther than this from `top_height_m`…
    pub max_top_error_m: f64,
    /// …or when more than this share of the points below `floor_check_max_m` inside its
    /// footprint (shrunk by `floor_check_margin_m`) lie on the floor: a real board hides the
    /// floor under it, two feet standing on the floor do not.
    pub max_floor_inside: f64,
    pub floor_check_max_m: f64,
    pub floor_check_margin_m: f64,
}

impl Default for BoardSettings {
    fn default() -> Self {
        BoardSettings {
            top_height_m: BOARD_TOP_M,
            length_m: BOARD_LENGTH_M,
            width_m: BOARD_WIDTH_M,
            band_m: 0.02,
            band_below_m: 0.008,
            band_per_m2: 0.002,
            face_min_m: 0.008,
            face_gap_m: 0.012,
            min_face_points: 30,
            cell_m: 0.04,
            link_cells: 3,
            min_points: 150,
            max_range_m: 5.0,
            stride_px: 1,
            edge_bin_m: 0.02,
            max_top_error_m: 0.02,
            max_floor_inside: 0.15,
            floor_check_max_m: 0.25,
            floor_check_margin_m: 0.04,
        }
    }
}

/// The board found on the floor (camera frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardFit {
    /// Centre of the top surface (m).
    pub center_m: V3,
    /// Long axis in the floor plane, toward the right-hand sensors (≈ camera +x).
    pub x_axis: V3,
    /// `normal × x_axis`: toward the TL/TR edge, i.e. toward the camera when the subject faces it.
    pub y_axis: V3,
    /// The floor normal (board +z).
    pub normal: V3,
    /// Angle (degrees) from the camera's +x projected on the floor to `x_axis`, about up
    /// (positive = counter-clockwise seen from above).
    pub heading_degs: f64,
    /// Extents of the visible top along x and y (m); the feet and the legs' shadow hide part.
    pub visible_length_m: f64,
    pub visible_width_m: f64,
    /// Median height of the top points above the floor (m), measured.
    pub top_height_m: f64,
    /// Top points used.
    pub points: usize,
    /// True when one end of the long side looked cut off (image border) and the centre was
    /// placed from the other end and the known length.
    pub end_clipped: bool,
}

impl BoardFit {
    /// A camera-frame point in the board's axes relative to the top centre (m): x along the
    /// long side, y toward the front edge, z up from the top.
    pub fn to_board(&self, p: V3) -> V3 {
        let d = sub(p, self.center_m);
        [
            dot(d, self.x_axis),
            dot(d, self.y_axis),
            dot(d, self.normal),
        ]
    }
}

/// Median of `v` (reorders it); `None` when empty.
fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    Some(*m)
}

/// Per-bin extremes: the points `(key, value)` binned by `key` (bin width `bin`), the max (or
/// min) `value` of each bin with at least `min_count` points.
fn bin_extremes(points: &[(f64, f64)], bin: f64, max: bool, min_count: usize) -> Vec<(f64, f64)> {
    if points.is_empty() {
        return Vec::new();
    }
    let lo = points.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let hi = points.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    let n = (((hi - lo) / bin).floor() as usize + 1).min(10_000);
    let mut best = vec![
        (
            0usize,
            if max {
                f64::NEG_INFINITY
            } else {
                f64::INFINITY
            }
        );
        n
    ];
    for &(k, val) in points {
        let i = (((k - lo) / bin) as usize).min(n - 1);
        let b = &mut best[i];
        b.0 += 1;
        if (max && val > b.1) || (!max && val < b.1) {
            b.1 = val;
        }
    }
    best.iter()
        .enumerate()
        .filter(|(_, b)| b.0 >= min_count)
        .map(|(i, b)| (lo + (i as f64 + 0.5) * bin, b.1))
        .collect()
}

/// Finds the board on `floor`. How the centre is placed (the feet hide the middle of the top
/// and the legs' shadow its back edge, so a centroid is biased toward the camera):
/// 1. top candidates: points whose height is within a band of the board top, clustered on the
///    floor (grid cells linked across foot-sized gaps), the largest board-sized cluster kept;
/// 2. each candidate pixel's ray is intersected with the top plane (floor + top height), which
///    removes the depth noise (it is mostly along the ray) and keeps only the pixel's size;
/// 3. heading: PCA of those points on the floor, then refined by a line through the front
///    edge (per-bin front-most points);
/// 4. centre: across, the front edge minus half the known width, the front edge being the
///    median position of the front face's points (heights 8 mm to top − 12 mm, between the
///    ends; the top's front-most points if fewer than 30); along, the middle of the two median
///    end edges (or one end and the known length when the other is cut off by the image
///    border).
///
/// Measured on renders with the person standing on it (tests `board_under_the_person`,
/// `board_turned_and_off_centre`; 2.0–3.2 m, camera 0.8–1.8 m high, pitch 0–15°, with and
/// without noise σ 0.5 raw and 1 % dropout): centre within 10 mm (≤ 6 mm at 2.0–2.5 m; the
/// error is across the board, from the front face's depth quantisation), heading within 1°.
pub fn fit_board(
    image: &DepthImage,
    intrinsics: &Intrinsics,
    floor: &FloorPlane,
    settings: &BoardSettings,
) -> Option<BoardFit> {
    let n = floor.normal;
    // floor axes: e1 = camera +x on the floor, e2 = n × e1 (toward the camera)
    let e1 =
        normalize(reject([1.0, 0.0, 0.0], n)).or_else(|| normalize(cross(n, [0.0, 0.0, 1.0])))?;
    let e2 = cross(n, e1);
    let top_offset = floor.offset_m + settings.top_height_m;
    let stride = settings.stride_px.max(1);
    let max_mm = settings.max_range_m * 1000.0;

    let mut cands: Vec<Cand> = Vec::new();
    let mut faces: Vec<(f64, f64)> = Vec::new();
    // points up to the height of a foot, on the floor grid, every other pixel: a board hides
    // the floor under it, feet on the floor do not
    let mut lows: Vec<(f64, f64, f64)> = Vec::new();
    for v in (0..image.height).step_by(stride) {
        for u in (0..image.width).step_by(stride) {
            let zmm = image.mm[v * image.width + u];
            if zmm == 0 || zmm as f64 > max_mm {
                continue;
            }
            let z = zmm as f64 / 1000.0;
            let p = intrinsics.pixel_to_point(u as f64, v as f64, z);
            let h = floor.height_m(p);
            if h < settings.floor_check_max_m && (u + v) % 2 == 0 {
                lows.push((dot(p, e1), dot(p, e2), h));
            }
            let above = h - settings.top_height_m;
            if h >= settings.face_min_m && above <= -settings.face_gap_m {
                faces.push((dot(p, e1), dot(p, e2)));
                continue;
            }
            if above > settings.band_m + settings.band_per_m2 * z * z
                || above < -(settings.band_below_m + settings.band_per_m2 * z * z)
            {
                continue;
            }
            let r = intrinsics.ray(u as f64, v as f64);
            let nr = dot(n, r);
            if nr.abs() < 1e-9 {
                continue;
            }
            let t = top_offset / nr;
            if t.is_nan() || t <= 0.0 {
                continue;
            }
            let q = scale(r, t);
            cands.push(Cand {
                q: (dot(q, e1), dot(q, e2)),
                height_m: h,
                u,
            });
        }
    }
    if cands.len() < settings.min_points {
        return None;
    }

    // cluster on a floor grid
    let cell = settings.cell_m.max(1e-3);
    let key = |c: &Cand| ((c.q.0 / cell).floor() as i64, (c.q.1 / cell).floor() as i64);
    let (mut i0, mut j0, mut i1, mut j1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
    for c in &cands {
        let (i, j) = key(c);
        i0 = i0.min(i);
        j0 = j0.min(j);
        i1 = i1.max(i);
        j1 = j1.max(j);
    }
    let gw = (i1 - i0 + 1).clamp(1, 1000) as usize;
    let gh = (j1 - j0 + 1).clamp(1, 1000) as usize;
    let cell_of = |c: &Cand| {
        let (i, j) = key(c);
        let i = ((i - i0).max(0) as usize).min(gw - 1);
        let j = ((j - j0).max(0) as usize).min(gh - 1);
        j * gw + i
    };
    let mut occupied = vec![0u32; gw * gh];
    for c in &cands {
        occupied[cell_of(c)] += 1;
    }
    let mut parent: Vec<usize> = (0..gw * gh).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let link = settings.link_cells.max(1);
    for j in 0..gh as i64 {
        for i in 0..gw as i64 {
            let a = j as usize * gw + i as usize;
            if occupied[a] == 0 {
                continue;
            }
            for dj in 0..=link {
                for di in -link..=link {
                    if dj == 0 && di <= 0 {
                        continue;
                    }
                    let (ni, nj) = (i + di, j + dj);
                    if ni < 0 || ni >= gw as i64 || nj >= gh as i64 {
                        continue;
                    }
                    let b = nj as usize * gw + ni as usize;
                    if occupied[b] > 0 {
                        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                        if ra != rb {
                            parent[ra] = rb;
                        }
                    }
                }
            }
        }
    }
    let roots: Vec<usize> = cands
        .iter()
        .map(|c| {
            let k = cell_of(c);
            find(&mut parent, k)
        })
        .collect();
    // clusters by size, keep the largest whose extent fits a board
    let mut sizes: std::collections::HashMap<usize, usize> = std::collections::HashMap::new();
    for r in &roots {
        *sizes.entry(*r).or_default() += 1;
    }
    let mut order: Vec<(usize, usize)> = sizes.into_iter().collect();
    order.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let diag = settings.length_m.hypot(settings.width_m);
    for (root, size) in order {
        if size < settings.min_points {
            break;
        }
        let pts: Vec<&Cand> = cands
            .iter()
            .zip(&roots)
            .filter(|(_, r)| **r == root)
            .map(|(c, _)| c)
            .collect();
        if let Some(fit) = fit_rectangle(&pts, &faces, image.width, floor, e1, e2, settings) {
            let too_big = fit.visible_length_m > diag + 0.1 || fit.visible_width_m > diag;
            let too_small =
                fit.visible_length_m < if fit.end_clipped { 0.4 } else { 0.8 } * settings.length_m;
            if !too_big && !too_small {
                let mut heights: Vec<f64> = pts.iter().map(|c| c.height_m).collect();
                let top = median(&mut heights).unwrap_or(settings.top_height_m);
                let floor_share = floor_inside_share(&fit, &lows, e1, e2, settings);
                let right_height = (top - settings.top_height_m).abs() <= settings.max_top_error_m;
                if right_height && floor_share <= settings.max_floor_inside {
                    return Some(BoardFit {
                        top_height_m: top,
                        ..fit
                    });
                }
                tracing::debug!(
                    "board candidate refused: top {:.0} mm, floor seen inside {:.0} %",
                    top * 1e3,
                    floor_share * 100.0
                );
            }
        }
    }
    None
}
/// Of the low points (floor coordinates e1, e2 and height) inside the fitted board's footprint
/// shrunk by `floor_check_margin_m`, the share lower than half the board's top: the floor
/// seen where the board should hide it (feet standing on the floor, a mat, a patch of noise).
fn floor_inside_share(
    fit: &BoardFit,
    lows: &[(f64, f64, f64)],
    e1: V3,
    e2: V3,
    s: &BoardSettings,
) -> f64 {
    // the board's axes and centre in floor coordinates
    let (ax, ay) = (dot(fit.x_axis, e1), dot(fit.x_axis, e2));
    let (cx, cy) = (dot(fit.center_m, e1), dot(fit.center_m, e2));
    let half_l = s.length_m / 2.0 - s.floor_check_margin_m;
    let half_w = s.width_m / 2.0 - s.floor_check_margin_m;
    let (mut inside, mut low) = (0usize, 0usize);
    for &(x, y, h) in lows {
        let (dx, dy) = (x - cx, y - cy);
        let along = dx * ax + dy * ay;
        let across = -dx * ay + dy * ax;
        if along.abs() < half_l && across.abs() < half_w {
            inside += 1;
            if h < 0.5 * s.top_height_m {
                low += 1;
            }
        }
    }
    if inside < 20 {
        return 0.0;
    }
    low as f64 / inside as f64
}

/// A board-top candidate pixel.
struct Cand {
    /// Its ray's intersection with the top plane, in floor coordinates (e1, e2).
    q: (f64, f64),
    height_m: f64,
    u: usize,
}

fn fit_rectangle(
    pts: &[&Cand],
    faces: &[(f64, f64)],
    width_px: usize,
    floor: &FloorPlane,
    e1: V3,
    e2: V3,
    s: &BoardSettings,
) -> Option<BoardFit> {
    let m = pts.len() as f64;
    let (mx, my) = pts
        .iter()
        .fold((0.0, 0.0), |acc, c| (acc.0 + c.q.0, acc.1 + c.q.1));
    let (mx, my) = (mx / m, my / m);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for c in pts {
        let (dx, dy) = (c.q.0 - mx, c.q.1 - my);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    // principal axis angle in (e1, e2)
    let mut theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    // long axis toward camera +x (e1)
    if theta.cos() < 0.0 {
        theta += std::f64::consts::PI;
    }
    let project = |theta: f64| -> Vec<(f64, f64)> {
        let (sn, cs) = theta.sin_cos();
        // a = (cs, sn), b = n × a = (−sn, cs) in (e1, e2)
        pts.iter()
            .map(|c| (c.q.0 * cs + c.q.1 * sn, -c.q.0 * sn + c.q.1 * cs))
            .collect()
    };
    // refine heading with a line through the front edge
    for _ in 0..2 {
        let sw = project(theta);
        let front = bin_extremes(&sw, s.edge_bin_m, true, 2);
        if front.len() < 5 {
            break;
        }
        let mut line = line_fit(&front)?;
        // drop bins off the line (toes over the edge, the shadow's edge) and refit
        let kept: Vec<(f64, f64)> = front
            .iter()
            .copied()
            .filter(|(k, w)| (w - (line.0 + line.1 * k)).abs() < 0.02)
            .collect();
        if kept.len() >= 5 {
            line = line_fit(&kept)?;
        }
        theta += line.1.atan();
    }
    let sw = project(theta);
    let mut front: Vec<f64> = bin_extremes(&sw, s.edge_bin_m, true, 2)
        .into_iter()
        .map(|b| b.1)
        .collect();
    let mut back: Vec<f64> = bin_extremes(&sw, s.edge_bin_m, false, 2)
        .into_iter()
        .map(|b| b.1)
        .collect();
    let ws: Vec<(f64, f64)> = sw.iter().map(|&(a, b)| (b, a)).collect();
    let mut left: Vec<f64> = bin_extremes(&ws, s.edge_bin_m, false, 2)
        .into_iter()
        .map(|b| b.1)
        .collect();
    let mut right: Vec<f64> = bin_extremes(&ws, s.edge_bin_m, true, 2)
        .into_iter()
        .map(|b| b.1)
        .collect();
    let w_front_top = median(&mut front)?;
    let w_back = median(&mut back)?;
    let s_left = median(&mut left)?;
    let s_right = median(&mut right)?;
    let visible_length = s_right - s_left;
    // an end at the image border is cut off
    let at_border = |end_s: f64| {
        sw.iter()
            .zip(pts)
            .any(|(q, c)| (q.0 - end_s).abs() < 0.03 && (c.u <= 1 || c.u + 2 >= width_px))
    };
    let (left_cut, right_cut) = (at_border(s_left), at_border(s_right));
    let (s_c, end_clipped) = match (left_cut, right_cut) {
        (true, false) => (s_right - s.length_m / 2.0, true),
        (false, true) => (s_left + s.length_m / 2.0, true),
        _ => ((s_left + s_right) / 2.0, left_cut && right_cut),
    };
    // the front face: behind the top's front-most points (which include its upper rows)
    let mut face_w: Vec<f64> = faces
        .iter()
        .map(|&(a, b)| {
            (
                a * theta.cos() + b * theta.sin(),
                -a * theta.sin() + b * theta.cos(),
            )
        })
        .filter(|&(fs, fw)| {
            fs > s_left + 0.03
                && fs < s_right - 0.03
                && fw < w_front_top + 0.03
                && fw > w_front_top - 0.15
        })
        .map(|q| q.1)
        .collect();
    let w_front = if face_w.len() >= s.min_face_points {
        median(&mut face_w)?
    } else {
        w_front_top
    };
    let visible_width = w_front - w_back;
    let w_c = w_front - s.width_m / 2.0;
    let (sn, cs) = theta.sin_cos();
    let a = add(scale(e1, cs), scale(e2, sn));
    let b = add(scale(e1, -sn), scale(e2, cs));
    let n = floor.normal;
    let center = add(
        add(scale(a, s_c), scale(b, w_c)),
        scale(n, floor.offset_m + s.top_height_m),
    );
    Some(BoardFit {
        center_m: center,
        x_axis: a,
        y_axis: cross(n, a),
        normal: n,
        heading_degs: theta.to_degrees(),
        visible_length_m: visible_length,
        visible_width_m: visible_width,
        top_height_m: s.top_height_m,
        points: pts.len(),
        end_clipped,
    })
}

/// Least-squares line `w = α + β·k` through `(k, w)`.
fn line_fit(p: &[(f64, f64)]) -> Option<(f64, f64)> {
    let m = p.len() as f64;
    let (mk, mw) = p
        .iter()
        .fold((0.0, 0.0), |a, q| (a.0 + q.0 / m, a.1 + q.1 / m));
    let (mut skk, mut skw) = (0.0, 0.0);
    for (k, w) in p {
        skk += (k - mk) * (k - mk);
        skw += (k - mk) * (w - mw);
    }
    (skk > 1e-12).then(|| {
        let beta = skw / skk;
        (mw - beta * mk, beta)
    })
}

// ---------------------------------------------------------------------------------------------
// Camera pose

/// Where to put the board frame when no board is found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacementFallback {
    /// The origin is this far ahead of the camera, horizontally (m)...
    pub board_distance_m: f64,
    /// ...at this height above the floor (the board top, m).
    pub board_top_m: f64,
}

impl Default for PlacementFallback {
    fn default() -> Self {
        PlacementFallback {
            board_distance_m: 2.5,
            board_top_m: BOARD_TOP_M,
        }
    }
}

/// The camera's pose in the board frame: `p_board = rotation · p_camera + translation_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPoseInBoard {
    /// Row by row, as in the recording header.
    pub rotation: [[f64; 3]; 3],
    pub translation_m: V3,
    pub height_above_floor_m: f64,
    pub pitch_degs: f64,
    pub roll_degs: f64,
    /// False: x from the camera's +x and the origin from [`PlacementFallback`].
    pub board_found: bool,
}

impl CameraPoseInBoard {
    /// Camera-frame point → board frame.
    pub fn camera_to_board(&self, p: V3) -> V3 {
        let r = &self.rotation;
        [0, 1, 2].map(|i| dot(r[i], p) + self.translation_m[i])
    }
}

/// The camera pose from the floor and (if found) the board. Board z = floor normal; board x =
/// the board's long axis, or without a board the camera's +x projected on the floor; board
/// y = z × x (toward the camera when the subject faces it). Origin: the board's top centre, or
/// a point `board_distance_m` ahead of the camera along its horizontal forward direction at the
/// board-top height.
pub fn camera_pose_in_board(
    floor: &FloorPlane,
    board: Option<&BoardFit>,
    fallback: PlacementFallback,
) -> CameraPoseInBoard {
    let z = floor.normal;
    let (x, origin) = match board {
        Some(b) => (b.x_axis, b.center_m),
        None => {
            let x = normalize(reject([1.0, 0.0, 0.0], z)).unwrap_or([1.0, 0.0, 0.0]);
            let forward = scale(cross(z, x), -1.0);
            let below = scale(z, floor.offset_m + fallback.board_top_m);
            (x, add(below, scale(forward, fallback.board_distance_m)))
        }
    };
    // re-orthogonalise x against z (the board's axis already lies in the floor)
    let x = normalize(reject(x, z)).unwrap_or([1.0, 0.0, 0.0]);
    let y = cross(z, x);
    let rotation = [x, y, z];
    let ro = [dot(x, origin), dot(y, origin), dot(z, origin)];
    let (pitch, roll) = floor.pitch_roll_degs();
    CameraPoseInBoard {
        rotation,
        translation_m: scale(ro, -1.0),
        height_above_floor_m: floor.camera_height_m(),
        pitch_degs: pitch,
        roll_degs: roll,
        board_found: board.is_some(),
    }
}

// ---------------------------------------------------------------------------------------------
// Estimator

/// Settings of the [`SceneEstimator`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneSettings {
    pub floor: FloorSettings,
    pub board: BoardSettings,
    pub fallback: PlacementFallback,
    /// Refit floor and board every this many depth frames (the floor does not move).
    pub refit_every_frames: u64,
    /// Until the first successful fit, retry every this many frames.
    pub retry_every_frames: u64,
    /// A refit that misses the board keeps the previous board if the floor moved less than
    /// this (degrees, m): the person's legs or a passer-by can hide it for a moment.
    pub keep_board_degs: f64,
    pub keep_board_m: f64,
}

impl Default for SceneSettings {
    fn default() -> Self {
        SceneSettings {
            floor: FloorSettings::default(),
            board: BoardSettings::default(),
            fallback: PlacementFallback::default(),
            refit_every_frames: 30,
            retry_every_frames: 3,
            keep_board_degs: 2.0,
            keep_board_m: 0.03,
        }
    }
}

/// The current scene: what segmentation and the joint stages need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneEstimate {
    pub floor: FloorPlane,
    pub board: Option<BoardFit>,
    pub camera: CameraPoseInBoard,
    /// The accelerometer's up used as the prior (`None` without samples).
    pub accel_up: Option<V3>,
    /// Depth frame (count from 0) the fit was made on.
    pub fitted_at_frame: u64,
}

/// Keeps the gravity mean and the latest floor/board fits; refits every N frames.
#[derive(Debug, Clone)]
pub struct SceneEstimator {
    pub settings: SceneSettings,
    intrinsics: Intrinsics,
    gravity: GravityMean,
    estimate: Option<SceneEstimate>,
    frames: u64,
    last_attempt: Option<u64>,
    last_error: Option<SceneError>,
    /// Centres of boards refused (nobody stood on them): a refit finding one again is ignored.
    refused: Vec<V3>,
    /// Consistent board fits averaged into the current board (capped).
    board_fits: u32,
}

/// A refit's board within this of a refused one (m) is refused too.
const REFUSED_RADIUS_M: f64 = 0.15;
/// Consistent fits of the floor and the board are averaged, each new one weighted at least
/// 1 / this.
const AVERAGE_FITS: u32 = 8;

/// `a` and `b` averaged with weights `1 − w` and `w`, normalised.
fn blend_unit(a: V3, b: V3, w: f64) -> V3 {
    normalize(add(scale(a, 1.0 - w), scale(b, w))).unwrap_or(a)
}

impl SceneEstimator {
    pub fn new(intrinsics: Intrinsics, settings: SceneSettings) -> SceneEstimator {
        SceneEstimator {
            settings,
            intrinsics,
            gravity: GravityMean::new(),
            estimate: None,
            frames: 0,
            last_attempt: None,
            last_error: None,
            refused: Vec::new(),
            board_fits: 0,
        }
    }

    /// Drops the current board (nobody stands on it: a wrong candidate): the camera pose falls
    /// back to the floor rule, and later refits ignore a board found at the same place.
    pub fn refuse_board(&mut self) {
        let Some(e) = self.estimate.as_mut() else {
            return;
        };
        if let Some(b) = e.board.take() {
            tracing::info!("board at {:.2?} m refused: nobody stands on it", b.center_m);
            self.refused.push(b.center_m);
            self.board_fits = 0;
            e.camera = camera_pose_in_board(&e.floor, None, self.settings.fallback);
        }
    }

    /// Boards refused so far.
    pub fn refused_boards(&self) -> usize {
        self.refused.len()
    }

    /// One accelerometer sample (m/s², camera frame, pointing down).
    pub fn push_accel(&mut self, mps2: V3) -> bool {
        self.gravity.push(mps2)
    }

    pub fn gravity(&self) -> &GravityMean {
        &self.gravity
    }

    /// One depth frame: refits when due, returns the current estimate.
    pub fn push_depth(&mut self, image: &DepthImage) -> Option<&SceneEstimate> {
        let frame = self.frames;
        self.frames += 1;
        let every = if self.estimate.is_some() {
            self.settings.refit_every_frames
        } else {
            self.settings.retry_every_frames
        }
        .max(1);
        let due = self.last_attempt.is_none_or(|a| frame - a >= every);
        if due {
            let _ = self.refit_at(image, frame);
        }
        self.estimate.as_ref()
    }

    /// Fits floor and board on `image` now.
    pub fn refit(&mut self, image: &DepthImage) -> Result<&SceneEstimate, SceneError> {
        let frame = self.frames;
        self.frames += 1;
        self.refit_at(image, frame)
    }

    fn refit_at(&mut self, image: &DepthImage, frame: u64) -> Result<&SceneEstimate, SceneError> {
        self.last_attempt = Some(frame);
        let up = self.gravity.up();
        let floor = match fit_floor(image, &self.intrinsics, up, &self.settings.floor) {
            Ok(f) => f,
            Err(e) => {
                tracing::debug!("scene refit: {e}");
                self.last_error = Some(e.clone());
                return Err(e);
            }
        };
        let mut floor = floor;
        // a refit must not replace a good floor with a worse one: a floor close to the last
        // one is averaged with it; a different one replaces it only with as many inliers
        if let Some(prev) = &self.estimate {
            let close = angle_degs(prev.floor.normal, floor.normal) < self.settings.keep_board_degs
                && (prev.floor.offset_m - floor.offset_m).abs() < self.settings.keep_board_m;
            if close {
                let w = 1.0 / f64::from(self.board_fits.clamp(1, AVERAGE_FITS) + 1);
                floor = FloorPlane {
                    normal: blend_unit(prev.floor.normal, floor.normal, w),
                    offset_m: prev.floor.offset_m + w * (floor.offset_m - prev.floor.offset_m),
                    ..floor
                };
            } else if (floor.inliers as f64) < 0.8 * prev.floor.inliers as f64 {
                floor = prev.floor;
            }
        }
        let mut board =
            fit_board(image, &self.intrinsics, &floor, &self.settings.board).filter(|b| {
                !self
                    .refused
                    .iter()
                    .any(|r| norm(sub(*r, b.center_m)) < REFUSED_RADIUS_M)
            });
        let prev_board = self.estimate.as_ref().and_then(|e| e.board);
        match (&mut board, prev_board) {
            (Some(b), Some(prev)) => {
                let moved = norm(sub(b.center_m, prev.center_m));
                let turned = angle_degs(b.x_axis, prev.x_axis);
                if moved < 2.0 * self.settings.keep_board_m
                    && turned < 2.0 * self.settings.keep_board_degs
                {
                    // the same board: average (a board does not move)
                    self.board_fits = (self.board_fits + 1).min(AVERAGE_FITS);
                    let w = 1.0 / f64::from(self.board_fits + 1);
                    let x = blend_unit(prev.x_axis, b.x_axis, w);
                    let x = normalize(reject(x, floor.normal)).unwrap_or(x);
                    let c = add(prev.center_m, scale(sub(b.center_m, prev.center_m), w));
                    // keep the centre on the (averaged) top plane
                    let c = add(
                        c,
                        scale(
                            floor.normal,
                            floor.offset_m + self.settings.board.top_height_m
                                - dot(floor.normal, c),
                        ),
                    );
                    *b = BoardFit {
                        center_m: c,
                        x_axis: x,
                        y_axis: cross(floor.normal, x),
                        normal: floor.normal,
                        ..*b
                    };
                } else {
                    // a board somewhere else: the earlier one, validated by the person standing
                    // on it, is kept (tracker: `refuse_board` drops it when nobody does)
                    *b = prev;
                }
            }
            (Some(_), None) => self.board_fits = 1,
            (None, Some(prev)) => {
                let e = self.estimate.as_ref().expect("a previous board");
                let same_floor = angle_degs(e.floor.normal, floor.normal)
                    < self.settings.keep_board_degs
                    && (e.floor.offset_m - floor.offset_m).abs() < self.settings.keep_board_m;
                if same_floor {
                    board = Some(prev);
                }
            }
            (None, None) => {}
        }
        let camera = camera_pose_in_board(&floor, board.as_ref(), self.settings.fallback);
        self.last_error = None;
        Ok(self.estimate.insert(SceneEstimate {
            floor,
            board,
            camera,
            accel_up: up,
            fitted_at_frame: frame,
        }))
    }

    pub fn estimate(&self) -> Option<&SceneEstimate> {
        self.estimate.as_ref()
    }

    /// Why the last fit failed (`None` after a success).
    pub fn last_error(&self) -> Option<&SceneError> {
        self.last_error.as_ref()
    }

    /// Depth frames seen.
    pub fn frames(&self) -> u64 {
        self.frames
    }
}

/// Renderer helpers shared by the scene and segmentation tests.
#[cfg(test)]
pub(crate) mod test_support {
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
}

#[cfg(test)]
mod tests {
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
        let origin = cp.camera_to_board([0.0, -0.8 + BOARD_TOP_M, 2.5]);
        assert!(norm(origin) < 0.01, "{origin:?}");
        for (r, e) in cp
            .rotation
            .iter()
            .zip([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
        {
            assert!(norm(sub(*r, e)) < 0.01, "{:?}", cp.rotation);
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
            eprintln!("example: {:?} {:?}", cp.rotation, cp.translation_m);
            let want = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
            for (r, e) in cp.rotation.iter().zip(want) {
                assert!(norm(sub(*r, e)) < 0.02, "{:?}", cp.rotation);
            }
            assert!(
                norm(sub(cp.translation_m, [0.0, 2.8, 0.8])) < 0.02,
                "{:?}",
                cp.translation_m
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
            let c = cp.camera_to_board(top_center(&truth));
            assert!(norm(c) < 0.02, "board centre → {c:?}");
            let fl = truth.floor.unwrap();
            // floor points around the board
            for d in [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.5], [0.5, 0.0, -0.8]] {
                let level = [d[0], -height, 2.5 + d[2]];
                let p = apply(&level_to_camera(pitch, roll), level);
                assert!((dot(fl.normal, p) - fl.offset).abs() < 1e-9);
                let q = cp.camera_to_board(p);
                assert!((q[2] + BOARD_TOP_M).abs() < 0.01, "floor → {q:?}");
            }
            assert!((cp.pitch_degs - pitch).abs() < 0.5 && (cp.roll_degs - roll).abs() < 0.5);
            assert!((cp.height_above_floor_m - height).abs() < 0.01);
            // board +x ≈ camera +x, y toward the camera
            assert!(cp.rotation[0][0] > 0.9 && cp.rotation[1][2] < -0.9);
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
}

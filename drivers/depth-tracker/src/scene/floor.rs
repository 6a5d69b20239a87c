//! The floor: RANSAC around gravity, then weighted least squares.

#[allow(unused_imports)]
use super::*;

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

pub(super) fn fit_plane_weighted(points: &[(V3, f64)]) -> Option<(V3, f64)> {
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

//! The Balance Board lying on the floor, and the rules that refuse a candidate that is not one.

#[allow(unused_imports)]
use super::*;

/// Board-finding settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardSettings {
    pub top_height_m: f64,
    pub length_m: f64,
    pub width_m: f64,
    /// Points from `band_below_m + band_per_m2 · z²` below to `band_m + band_per_m2 · z² ·
    /// |n·r̂|` above the top height (r̂ the pixel's ray) are top candidates (tight below: the
    /// front face's upper rows would pull the front edge toward the camera; above, the depth
    /// noise's height component: the feet standing on the top are not the top).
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
    /// A candidate is refused when fewer than `min_on_top` of its top points lie inside the
    /// fitted board's outline grown by `on_top_margin_m` (boards seen on the fifth pass's
    /// tuning rooms: 81–100 %; the board's ends beside the legs joined to the floor's noise
    /// behind, hidden-board rooms 7034 and 7043: 46–55 %).
    pub min_on_top: f64,
    pub on_top_margin_m: f64,
    /// The heading from a robust line through the front face's points (else from the top's
    /// front edge alone).
    pub heading_from_face: bool,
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
            min_on_top: 0.7,
            on_top_margin_m: 0.04,
            heading_from_face: true,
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
pub(super) fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    Some(*m)
}

/// Per-bin extremes: the points `(key, value)` binned by `key` (bin width `bin`), the max (or
/// min) `value` of each bin with at least `min_count` points.
pub(super) fn bin_extremes(
    points: &[(f64, f64)],
    bin: f64,
    max: bool,
    min_count: usize,
) -> Vec<(f64, f64)> {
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
///    floor (grid cells linked across foot-sized gaps), the largest board-sized cluster kept
///    whose points lie on the fitted board's outline;
/// 2. each candidate pixel's ray is intersected with the top plane (floor + top height), which
///    removes the depth noise (it is mostly along the ray) and keeps only the pixel's size;
/// 3. heading: PCA of those points on the floor (the long axis: the longer 5–95 % span),
///    refined by the line most of the top's per-bin front-most points agree on (the back-most
///    when the front is below the image), then taken from a robust line (Tukey, residual scale
///    at least the depth step) through the front face's points, which are not contaminated by
///    toes over the edge and are many (the top's edge is a few rows of a grazing view); when
///    the front edge lies below the image's bottom row, from the back edge and the two ends
///    instead (robust lines, weighted by the inverse variance of their slopes);
/// 4. centre: across, the front edge minus half the known width, the front edge being the
///    median position of the front face's points (heights 8 mm to top − 12 mm, between the
///    ends; the top's front-most points if fewer than 30), or the median back edge plus half
///    the width when the front is below the image; along, the middle of the two median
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
            let r = intrinsics.ray(u as f64, v as f64);
            let nr = dot(n, r);
            // above the top, the depth noise's height component only (it lies along the ray,
            // so |n·r̂| of it): a foot's sole 20–45 mm above the top is not the top, and its
            // ray meets the top plane up to 0.3 m behind the board at a grazing view (seed
            // 7213: the cluster's long span was then across, the heading 160° off)
            let grazing = (nr.abs() / norm(r)).min(1.0);
            if above > settings.band_m + settings.band_per_m2 * z * z * grazing
                || above < -(settings.band_below_m + settings.band_per_m2 * z * z)
            {
                continue;
            }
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
                v,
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
        if let Some(fit) = fit_rectangle(
            &pts,
            &faces,
            (image.width, image.height),
            floor,
            e1,
            e2,
            settings,
        ) {
            let on_top = share_on_top(&fit, &pts, e1, e2, settings);
            let too_big = fit.visible_length_m > diag + 0.1 || fit.visible_width_m > diag;
            let too_small =
                fit.visible_length_m < if fit.end_clipped { 0.4 } else { 0.8 } * settings.length_m;
            if !too_big && !too_small {
                let mut heights: Vec<f64> = pts.iter().map(|c| c.height_m).collect();
                let top = median(&mut heights).unwrap_or(settings.top_height_m);
                let floor_share = floor_inside_share(&fit, &lows, e1, e2, settings);
                let right_height = (top - settings.top_height_m).abs() <= settings.max_top_error_m;
                if right_height
                    && floor_share <= settings.max_floor_inside
                    && on_top >= settings.min_on_top
                {
                    return Some(BoardFit {
                        top_height_m: top,
                        ..fit
                    });
                }
                tracing::debug!(
                    "board candidate refused: top {:.0} mm, floor seen inside {:.0} %, {:.0} % of its top on the board",
                    top * 1e3,
                    floor_share * 100.0,
                    on_top * 100.0
                );
            }
        }
    }
    None
}
/// Of the low points (floor coordinates e1, e2 and height) inside the fitted board's footprint
/// shrunk by `floor_check_margin_m`, the share lower than half the board's top: the floor
/// seen where the board should hide it (feet standing on the floor, a mat, a patch of noise).
pub(super) fn floor_inside_share(
    fit: &BoardFit,
    lows: &[(f64, f64, f64)],
    e1: V3,
    e2: V3,
    s: &BoardSettings,
) -> f64 {
    let to_board = board_frame(fit, e1, e2);
    let half_l = s.length_m / 2.0 - s.floor_check_margin_m;
    let half_w = s.width_m / 2.0 - s.floor_check_margin_m;
    let (mut inside, mut low) = (0usize, 0usize);
    for &(x, y, h) in lows {
        let (along, across) = to_board(x, y);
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

/// The share of the candidate's top points inside the fitted board's outline (its known size
/// plus `on_top_margin_m`): a board's top points are on it, a cluster that joins the board's
/// visible ends to the floor's noise or a foot's sole is not.
pub(super) fn share_on_top(
    fit: &BoardFit,
    pts: &[&Cand],
    e1: V3,
    e2: V3,
    s: &BoardSettings,
) -> f64 {
    let to_board = board_frame(fit, e1, e2);
    let half_l = s.length_m / 2.0 + s.on_top_margin_m;
    let half_w = s.width_m / 2.0 + s.on_top_margin_m;
    let inside = pts
        .iter()
        .filter(|c| {
            let (along, across) = to_board(c.q.0, c.q.1);
            along.abs() <= half_l && across.abs() <= half_w
        })
        .count();
    inside as f64 / pts.len().max(1) as f64
}

/// A point in floor coordinates (e1, e2) to the fitted board's (along its long axis, across
/// it), m, from its centre.
fn board_frame(fit: &BoardFit, e1: V3, e2: V3) -> impl Fn(f64, f64) -> (f64, f64) {
    let (ax, ay) = (dot(fit.x_axis, e1), dot(fit.x_axis, e2));
    let (cx, cy) = (dot(fit.center_m, e1), dot(fit.center_m, e2));
    move |x, y| {
        let (dx, dy) = (x - cx, y - cy);
        (dx * ax + dy * ay, -dx * ay + dy * ax)
    }
}

/// A board-top candidate pixel.
pub(super) struct Cand {
    /// Its ray's intersection with the top plane, in floor coordinates (e1, e2).
    q: (f64, f64),
    height_m: f64,
    u: usize,
    v: usize,
}

pub(super) fn fit_rectangle(
    pts: &[&Cand],
    faces: &[(f64, f64)],
    (width_px, height_px): (usize, usize),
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
    // the long axis is the one with the longer span (5th to 95th percentile): the variance is
    // not, when the legs cut the top into blocks and points behind the back edge widen it
    // (seed 7213: the principal axis was the short one, the heading ended 160° off)
    let span = |theta: f64| {
        let (sn, cs) = theta.sin_cos();
        let mut v: Vec<f64> = pts.iter().map(|c| c.q.0 * cs + c.q.1 * sn).collect();
        let n = v.len();
        v.sort_by(f64::total_cmp);
        v[(n * 95 / 100).min(n - 1)] - v[n * 5 / 100]
    };
    if span(theta + std::f64::consts::FRAC_PI_2) > span(theta) {
        theta += std::f64::consts::FRAC_PI_2;
    }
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
    // the front edge below the image's bottom row (the board's front is nearest the camera,
    // so lowest in the image): the top's front-most points are the border, not the edge, and
    // the heading and the centre across come from the back edge instead
    let front_clipped = pts.iter().filter(|c| c.v + 2 >= height_px).count() >= 5;
    // refine heading with a line through the front edge (the back edge when it is clipped)
    for _ in 0..2 {
        let sw = project(theta);
        let front = if front_clipped {
            bin_extremes(&sw, s.edge_bin_m, false, 2)
        } else {
            bin_extremes(&sw, s.edge_bin_m, true, 2)
        };
        if front.len() < 5 {
            break;
        }
        // the line most bins agree on: the bins in the legs' gaps (their extreme is a foot or
        // the image's bottom row), toes over the edge and flying pixels behind it are off it,
        // and a least-squares start would be pulled by them (seeds 7304, 7311: 26° and 8° off)
        let Some((line, inliers)) = consensus_line_fit(&front, EDGE_TOLERANCE_M) else {
            break;
        };
        if inliers < 5 || 3 * inliers < front.len() {
            break;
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
    let w_c = if front_clipped {
        // the back edge: the legs hide parts of it, but the median of the per-bin back-most
        // points is the edge where most of it is seen
        w_back + s.width_m / 2.0
    } else {
        w_front - s.width_m / 2.0
    };
    let mut theta_final = theta;
    if front_clipped {
        // the heading from the back edge and the two ends, each a robust line through the
        // per-bin extremes, weighted by the inverse variance of their slopes
        let back_bins = bin_extremes(&sw, s.edge_bin_m, false, 2);
        // an end is a line only between the corners: bins beyond the back edge are flying
        // pixels and feet seen past it, and the bins at the back corner are cut by the back
        // edge's coarse rows (1.6 cm of the top per image row at 3 m: seed 7311's left end
        // was 2–3 cm short there, its line 3–7° off)
        let between_corners = |bins: Vec<(f64, f64)>| -> Vec<(f64, f64)> {
            bins.into_iter()
                .filter(|&(w, _)| w > w_back + 2.0 * s.edge_bin_m && w < w_front_top - s.edge_bin_m)
                .collect()
        };
        let left_bins = between_corners(bin_extremes(&ws, s.edge_bin_m, false, 2));
        let right_bins = between_corners(bin_extremes(&ws, s.edge_bin_m, true, 2));
        let mut acc = (0.0, 0.0);
        let floor_px = 0.005;
        if back_bins.len() >= 5 {
            if let Some((_, b, se)) = edge_line_fit_se(&back_bins, floor_px) {
                acc.0 += b.atan() / (se * se);
                acc.1 += 1.0 / (se * se);
            }
        }
        for (bins, cut) in [(&left_bins, left_cut), (&right_bins, right_cut)] {
            if bins.len() >= 4 && !cut {
                if let Some((_, b, se)) = edge_line_fit_se(bins, floor_px) {
                    // an end edge s = α + β·w is perpendicular to the long axis
                    acc.0 += -b.atan() / (se * se);
                    acc.1 += 1.0 / (se * se);
                }
            }
        }
        if acc.1 > 0.0 {
            theta_final = theta + acc.0 / acc.1;
        }
    }
    // the centre was measured in the axes of this heading
    let (sn_c, cs_c) = theta.sin_cos();
    let center_floor = (s_c * cs_c - w_c * sn_c, s_c * sn_c + w_c * cs_c);
    // the heading from the front face: a robust line through its points on the floor
    if s.heading_from_face && !front_clipped {
        let (sn, cs) = theta.sin_cos();
        let face_pts: Vec<(f64, f64)> = faces
            .iter()
            .map(|&(a, b)| (a * cs + b * sn, -a * sn + b * cs))
            .filter(|&(fs, fw)| {
                fs > s_left + 0.03 && fs < s_right - 0.03 && (fw - w_front).abs() < 0.06
            })
            .collect();
        if face_pts.len() >= s.min_face_points {
            // the residuals' floor: the depth quantisation at the board's distance (a face
            // seen over two or three depth steps must not lock onto one of them)
            let z = (center_floor.0.hypot(center_floor.1)).hypot(floor.offset_m);
            if let Some((_, slope)) = robust_line_fit(&face_pts, depth_step_m(z)) {
                theta_final = theta + slope.atan();
            }
        }
    }
    // the long axis toward camera +x (e1) again: the refinements turn it by up to ±90°
    let theta = if theta_final.cos() < 0.0 {
        theta_final + std::f64::consts::PI
    } else {
        theta_final
    };
    let (sn, cs) = theta.sin_cos();
    let a = add(scale(e1, cs), scale(e2, sn));
    let n = floor.normal;
    let center = add(
        add(scale(e1, center_floor.0), scale(e2, center_floor.1)),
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

/// Per-bin edge points farther than this (m) from an edge line are not on it (the old
/// least-squares-then-cut rule's 2 cm; a row of the image spans about 1.6 cm of the top at 3 m).
pub(super) const EDGE_TOLERANCE_M: f64 = 0.02;

/// The line `w = α + β·k` through the most points of `p` within `tol_m` (every pair of points
/// at least a tenth of the span apart tried; ties to the smaller summed residual), refitted by
/// least squares on those points; with their count. The per-bin extremes of an edge are few
/// (one per 2 cm) and up to half of them may be off it, so no least-squares start.
pub(super) fn consensus_line_fit(p: &[(f64, f64)], tol_m: f64) -> Option<((f64, f64), usize)> {
    if p.len() < 2 {
        return None;
    }
    let lo = p.iter().map(|q| q.0).fold(f64::INFINITY, f64::min);
    let hi = p.iter().map(|q| q.0).fold(f64::NEG_INFINITY, f64::max);
    let min_gap = 0.1 * (hi - lo);
    // a long candidate (a refused one is up to a few metres) is sampled, not paired in full
    let step = (p.len() / 64).max(1);
    let mut best: Option<(usize, f64, (f64, f64))> = None;
    for i in (0..p.len()).step_by(step) {
        for j in (i + 1..p.len()).step_by(step) {
            let (a, b) = (p[i], p[j]);
            if (b.0 - a.0).abs() < min_gap.max(1e-9) {
                continue;
            }
            let slope = (b.1 - a.1) / (b.0 - a.0);
            let icpt = a.1 - slope * a.0;
            let (mut n, mut sum) = (0usize, 0.0);
            for q in p {
                let r = (q.1 - (icpt + slope * q.0)).abs();
                if r < tol_m {
                    n += 1;
                    sum += r;
                }
            }
            if best.is_none_or(|(bn, bs, _)| n > bn || (n == bn && sum < bs)) {
                best = Some((n, sum, (icpt, slope)));
            }
        }
    }
    let (_, _, (icpt, slope)) = best?;
    let on: Vec<(f64, f64)> = p
        .iter()
        .copied()
        .filter(|q| (q.1 - (icpt + slope * q.0)).abs() < tol_m)
        .collect();
    let line = line_fit(&on).unwrap_or((icpt, slope));
    Some((line, on.len()))
}

/// Robust line `w = α + β·k` through `(k, w)`: least squares, then iteratively reweighted with
/// Tukey's biweight (scale 4.685 × the larger of 1.4826 × the residuals' MAD and `min_sigma_m`),
/// so the floor's noisy points in front of the face and the feet's points above it do not tilt
/// it.
pub(super) fn robust_line_fit(p: &[(f64, f64)], min_sigma_m: f64) -> Option<(f64, f64)> {
    robust_line_fit_se(p, min_sigma_m).map(|(a, b, _)| (a, b))
}

/// [`robust_line_fit`] with the slope's standard error (from the weighted residuals).
pub(super) fn robust_line_fit_se(p: &[(f64, f64)], min_sigma_m: f64) -> Option<(f64, f64, f64)> {
    robust_line_fit_se_from(p, line_fit(p)?, min_sigma_m)
}

/// An edge's robust line through its per-bin extremes, started from the line most of them
/// agree on ([`consensus_line_fit`]) rather than least squares.
fn edge_line_fit_se(p: &[(f64, f64)], min_sigma_m: f64) -> Option<(f64, f64, f64)> {
    let (start, _) = consensus_line_fit(p, EDGE_TOLERANCE_M)?;
    robust_line_fit_se_from(p, start, min_sigma_m)
}

/// [`robust_line_fit_se`] from the line `start`.
fn robust_line_fit_se_from(
    p: &[(f64, f64)],
    start: (f64, f64),
    min_sigma_m: f64,
) -> Option<(f64, f64, f64)> {
    let mut line = start;
    let mut w = vec![1.0; p.len()];
    for _ in 0..6 {
        let mut r: Vec<f64> = p
            .iter()
            .map(|(k, v)| (v - (line.0 + line.1 * k)).abs())
            .collect();
        let mad = median(&mut r.clone())?;
        let c = 4.685 * (1.4826 * mad).max(min_sigma_m);
        for (wi, ri) in w.iter_mut().zip(r.iter_mut()) {
            let u = *ri / c;
            *wi = if u < 1.0 { (1.0 - u * u).powi(2) } else { 0.0 };
        }
        line = weighted_line_fit(p, &w)?;
    }
    let sw: f64 = w.iter().sum();
    let mk = p.iter().zip(&w).map(|(q, wi)| wi * q.0).sum::<f64>() / sw.max(1e-12);
    let (mut skk, mut srr) = (0.0, 0.0);
    for ((k, v), wi) in p.iter().zip(&w) {
        skk += wi * (k - mk) * (k - mk);
        let r = v - (line.0 + line.1 * k);
        srr += wi * r * r;
    }
    if sw <= 3.0 || skk <= 1e-12 {
        return None;
    }
    // residuals at least the floor's scale (quantised edges have near-zero residuals)
    let sigma = (srr / (sw - 2.0)).sqrt().max(min_sigma_m / 2.0);
    Some((line.0, line.1, sigma / skk.sqrt()))
}

/// Weighted least-squares line `w = α + β·k`.
fn weighted_line_fit(p: &[(f64, f64)], wt: &[f64]) -> Option<(f64, f64)> {
    let sw: f64 = wt.iter().sum();
    if sw <= 0.0 {
        return None;
    }
    let (mk, mw) = p.iter().zip(wt).fold((0.0, 0.0), |a, (q, w)| {
        (a.0 + w * q.0 / sw, a.1 + w * q.1 / sw)
    });
    let (mut skk, mut skw) = (0.0, 0.0);
    for ((k, v), w) in p.iter().zip(wt) {
        skk += w * (k - mk) * (k - mk);
        skw += w * (k - mk) * (v - mw);
    }
    (skk > 1e-12).then(|| {
        let beta = skw / skk;
        (mw - beta * mk, beta)
    })
}

/// Least-squares line `w = α + β·k` through `(k, w)`.
pub(super) fn line_fit(p: &[(f64, f64)]) -> Option<(f64, f64)> {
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

//! The person: floor and board removed, connected components on the image grid split at depth
//! discontinuities, the component standing on the board kept; everything else becomes
//! [`BACKGROUND_MM`] for the forest.

use kinect_v1::Intrinsics;

use crate::image::{DepthImage, BACKGROUND_MM};
use crate::scene::{depth_step_m, BoardFit, SceneEstimate, BOARD_TOP_M};

/// Segmentation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentSettings {
    /// Points lower than `floor_tolerance_m + floor_tolerance_per_m2 · z²` are floor.
    pub floor_tolerance_m: f64,
    pub floor_tolerance_per_m2: f64,
    /// The board's box grown by this on every side (m) is removed.
    pub board_margin_m: f64,
    /// ... and its top by this (m) plus `floor_tolerance_per_m2 · z²` (the soles of the feet
    /// go with it, about 2 cm).
    pub board_top_margin_m: f64,
    /// With a board, keep `|z − z_board| ≤ depth_range_m` (m).
    pub depth_range_m: f64,
    /// Without a board, keep `min_depth_m..=max_depth_m`.
    pub min_depth_m: f64,
    pub max_depth_m: f64,
    /// Neighbours join when their depths differ by less than
    /// `edge_threshold_mm + edge_steps · depth step(z)` (the quantisation step grows as z²).
    pub edge_threshold_mm: f64,
    pub edge_steps: f64,
    /// Pixels lower than the board top + this (m) are the component's "feet"...
    pub feet_band_m: f64,
    /// ...and at least `feet_on_board_fraction` of them must lie within the board's footprint
    /// grown by `footprint_margin_m` for the component to stand on the board.
    pub footprint_margin_m: f64,
    pub feet_on_board_fraction: f64,
    /// Without a board: the component's lowest point must be within this of the floor (m).
    pub floor_touch_m: f64,
    /// Smaller components are ignored.
    pub min_pixels: usize,
    /// A component bordering the person and nearer than it by less than this joins it (m)...
    pub attach_max_in_front_m: f64,
    /// ...if it has at most this share of the person's pixels.
    pub attach_max_fraction: f64,
    /// Without a board, when no component touches the floor, the largest one at least this
    /// share of the image's height tall is the person.
    pub fallback_min_height_share: f64,
}

impl Default for SegmentSettings {
    fn default() -> Self {
        SegmentSettings {
            floor_tolerance_m: 0.02,
            floor_tolerance_per_m2: 0.002,
            board_margin_m: 0.03,
            board_top_margin_m: 0.015,
            depth_range_m: 1.0,
            min_depth_m: 0.5,
            max_depth_m: 4.5,
            edge_threshold_mm: 30.0,
            edge_steps: 2.5,
            feet_band_m: 0.15,
            footprint_margin_m: 0.06,
            feet_on_board_fraction: 0.5,
            floor_touch_m: 0.15,
            min_pixels: 500,
            attach_max_in_front_m: 0.7,
            attach_max_fraction: 0.15,
            fallback_min_height_share: 0.4,
        }
    }
}

/// Inclusive pixel bounding box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PixelBox {
    pub u_min: u32,
    pub v_min: u32,
    pub u_max: u32,
    pub v_max: u32,
}

/// The segmented person.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PersonSegment {
    pub width: usize,
    pub height: usize,
    /// Pixel indices `v·width + u`, increasing.
    pub pixels: Vec<u32>,
    /// The image (mm) with [`BACKGROUND_MM`] everywhere except the person.
    pub forest_input: Vec<u16>,
    pub bbox: PixelBox,
    pub pixel_count: usize,
    /// Lowest person point above the floor (m).
    pub lowest_height_above_floor_m: f64,
    /// The same above the board top (measured top height, or the nominal 53 mm without board).
    pub lowest_height_above_board_top_m: f64,
    /// True when picked as the component standing on the board.
    pub on_board: bool,
    /// Candidate components seen (at least `min_pixels`).
    pub components: usize,
}

/// Why no person was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SegmentError {
    #[error("image is {got} pixels, {width}×{height} expected")]
    SizeMismatch {
        got: usize,
        width: usize,
        height: usize,
    },
    #[error("no person: {components} components of at least {min_pixels} px, none standing on the board or the floor")]
    NoPerson {
        components: usize,
        min_pixels: usize,
    },
}

#[derive(Debug, Clone, Copy, Default)]
struct Comp {
    count: u32,
    u_min: u32,
    v_min: u32,
    u_max: u32,
    v_max: u32,
    min_h: f32,
    feet: u32,
    feet_on_board: u32,
}

const NONE: u32 = u32::MAX;

/// What one frame's scene and the settings fix for the per-pixel passes, in the `f32` the
/// loops use.
#[derive(Debug, Clone, Copy)]
struct FrameGeometry {
    floor_normal: [f32; 3],
    floor_offset_m: f32,
    has_board: bool,
    /// The board's box (in use, or seen but not in use) is removed.
    remove_box: bool,
    board_top_m: f32,
    /// The depth window kept (mm): around the board, else the settings' range.
    z_lo_mm: f32,
    z_hi_mm: f32,
    floor_tol0_m: f32,
    floor_tol2_per_m2: f32,
    /// The board's top centre and its long (x) and short (y) axes, camera frame.
    board_centre: [f32; 3],
    board_x: [f32; 3],
    board_y: [f32; 3],
    /// Half sizes of the board's box that is removed (0 without a board).
    box_half_length_m: f32,
    box_half_width_m: f32,
    /// Half sizes of the footprint the feet must stand in.
    foot_half_length_m: f32,
    foot_half_width_m: f32,
    top_margin_m: f32,
    /// Pixels lower than this above the floor are "feet".
    feet_band_top_m: f32,
    /// Depth-edge threshold: `edge0_mm + edge_k_per_mm2 · z_mm²`.
    edge0_mm: f32,
    edge_k_per_mm2: f32,
}

impl FrameGeometry {
    fn new(
        scene: &SceneEstimate,
        unused_board: Option<&BoardFit>,
        settings: &SegmentSettings,
    ) -> FrameGeometry {
        let floor = &scene.floor;
        let board = scene.board.as_ref();
        // the box removed: the board in use, else one that is there but nobody stands on
        let boxed = board.or(unused_board);
        let top = boxed.map_or(BOARD_TOP_M, |b| b.top_height_m) as f32;
        let (z_lo_mm, z_hi_mm) = match board {
            Some(b) => (
                ((b.center_m[2] - settings.depth_range_m) * 1000.0).max(1.0),
                (b.center_m[2] + settings.depth_range_m) * 1000.0,
            ),
            None => (
                (settings.min_depth_m * 1000.0).max(1.0),
                settings.max_depth_m * 1000.0,
            ),
        };
        let (board_centre, board_x, board_y) = match boxed {
            Some(b) => (
                b.center_m.map(|c| c as f32),
                b.x_axis.map(|c| c as f32),
                b.y_axis.map(|c| c as f32),
            ),
            None => ([0.0; 3], [0.0; 3], [0.0; 3]),
        };
        let (box_half_length_m, box_half_width_m) = match boxed {
            Some(_) => (
                (crate::scene::BOARD_LENGTH_M / 2.0 + settings.board_margin_m) as f32,
                (crate::scene::BOARD_WIDTH_M / 2.0 + settings.board_margin_m) as f32,
            ),
            None => (0.0, 0.0),
        };
        FrameGeometry {
            floor_normal: floor.normal.map(|c| c as f32),
            floor_offset_m: floor.offset_m as f32,
            has_board: board.is_some(),
            remove_box: boxed.is_some(),
            board_top_m: top,
            z_lo_mm: z_lo_mm as f32,
            z_hi_mm: z_hi_mm as f32,
            floor_tol0_m: settings.floor_tolerance_m as f32,
            floor_tol2_per_m2: settings.floor_tolerance_per_m2 as f32,
            board_centre,
            board_x,
            board_y,
            box_half_length_m,
            box_half_width_m,
            foot_half_length_m: (crate::scene::BOARD_LENGTH_M / 2.0 + settings.footprint_margin_m)
                as f32,
            foot_half_width_m: (crate::scene::BOARD_WIDTH_M / 2.0 + settings.footprint_margin_m)
                as f32,
            top_margin_m: settings.board_top_margin_m as f32,
            feet_band_top_m: top + settings.feet_band_m as f32,
            edge0_mm: settings.edge_threshold_mm as f32,
            // per mm²
            edge_k_per_mm2: (settings.edge_steps * depth_step_m(1.0) * 1000.0) as f32 / 1e6,
        }
    }

    /// A camera-frame point's coordinates along the board's long and short axes, from its
    /// top centre.
    fn on_board(&self, p: [f32; 3]) -> (f32, f32) {
        let (c, x, y) = (self.board_centre, self.board_x, self.board_y);
        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        (
            d[0] * x[0] + d[1] * x[1] + d[2] * x[2],
            d[0] * y[0] + d[1] * y[1] + d[2] * y[2],
        )
    }
}

/// Segmenter with scratch space reused between frames.
#[derive(Debug, Clone, Default)]
pub struct Segmenter {
    intrinsics: Option<Intrinsics>,
    width: usize,
    height: usize,
    /// Per pixel: x/z and y/z of its ray.
    ray_x: Vec<f32>,
    ray_y: Vec<f32>,
    /// Per pixel: height above the floor (m), kept pixels only.
    height_m: Vec<f32>,
    /// Per pixel: provisional label, then component id (`NONE` = dropped).
    labels: Vec<u32>,
    parent: Vec<u32>,
    comp_of: Vec<u32>,
    comps: Vec<Comp>,
    /// Components joined to the chosen one (pass 3).
    attached: Vec<bool>,
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[parent[x as usize] as usize];
        parent[x as usize] = p;
        x = p;
    }
    x
}

impl Segmenter {
    pub fn new() -> Segmenter {
        Segmenter::default()
    }

    fn prepare(&mut self, intrinsics: &Intrinsics, width: usize, height: usize) {
        if self.intrinsics.as_ref() == Some(intrinsics)
            && self.width == width
            && self.height == height
        {
            return;
        }
        self.intrinsics = Some(*intrinsics);
        self.width = width;
        self.height = height;
        let n = width * height;
        self.ray_x.clear();
        self.ray_y.clear();
        for v in 0..height {
            for u in 0..width {
                let r = intrinsics.ray(u as f64, v as f64);
                self.ray_x.push(r[0] as f32);
                self.ray_y.push(r[1] as f32);
            }
        }
        self.height_m.resize(n, 0.0);
        self.labels.resize(n, NONE);
    }

    /// Segments one frame into a new [`PersonSegment`].
    pub fn segment(
        &mut self,
        image: &DepthImage,
        intrinsics: &Intrinsics,
        scene: &SceneEstimate,
        settings: &SegmentSettings,
    ) -> Result<PersonSegment, SegmentError> {
        let mut out = PersonSegment::default();
        self.segment_into(image, intrinsics, scene, settings, &mut out)?;
        Ok(out)
    }

    /// Segments one frame into `out`, reusing its buffers.
    pub fn segment_into(
        &mut self,
        image: &DepthImage,
        intrinsics: &Intrinsics,
        scene: &SceneEstimate,
        settings: &SegmentSettings,
        out: &mut PersonSegment,
    ) -> Result<(), SegmentError> {
        self.segment_into_removing(image, intrinsics, scene, None, settings, out)
    }

    /// [`Self::segment_into`], with the box of a board that is there but not in use (nobody
    /// stands on it; `scene.board` is `None`) removed as well: otherwise its pixels, joined to
    /// the feet through the floor's noisy pixels between them, become the person's "feet".
    /// Only the box goes; the person is chosen by the floor rule.
    pub fn segment_into_removing(
        &mut self,
        image: &DepthImage,
        intrinsics: &Intrinsics,
        scene: &SceneEstimate,
        unused_board: Option<&BoardFit>,
        settings: &SegmentSettings,
        out: &mut PersonSegment,
    ) -> Result<(), SegmentError> {
        let (w, h) = (image.width, image.height);
        if image.mm.len() != w * h {
            return Err(SegmentError::SizeMismatch {
                got: image.mm.len(),
                width: w,
                height: h,
            });
        }
        self.prepare(intrinsics, w, h);
        let g = FrameGeometry::new(scene, unused_board, settings);
        self.label_kept_pixels(image, &g);
        self.component_statistics(image, &g);
        let (chosen, candidates) = self.choose_person(&g, settings, h)?;
        let person = self.attach_nearer_parts(image, chosen, settings);
        self.write_output(image, chosen, &person, &g, candidates, out);
        Ok(())
    }

    /// Pass 1: drops what is not the person's (no depth, outside the depth window, the floor,
    /// the board's box) and labels the rest provisionally, joining 4-neighbours whose depths
    /// differ by less than the edge threshold (union-find in `parent`).
    fn label_kept_pixels(&mut self, image: &DepthImage, g: &FrameGeometry) {
        let (w, h) = (image.width, image.height);
        self.parent.clear();
        let mm = &image.mm;
        for v in 0..h {
            let row = v * w;
            for u in 0..w {
                let i = row + u;
                self.labels[i] = NONE;
                let zmm = mm[i];
                let zf = zmm as f32;
                if zmm == 0 || zf < g.z_lo_mm || zf > g.z_hi_mm {
                    continue;
                }
                let z = zf * 0.001;
                let p = [self.ray_x[i] * z, self.ray_y[i] * z, z];
                let n = g.floor_normal;
                let hgt = n[0] * p[0] + n[1] * p[1] + n[2] * p[2] - g.floor_offset_m;
                if hgt < g.floor_tol0_m + g.floor_tol2_per_m2 * z * z {
                    continue;
                }
                if g.remove_box
                    && hgt < g.board_top_m + g.top_margin_m + g.floor_tol2_per_m2 * z * z
                {
                    let (lx, ly) = g.on_board(p);
                    if lx.abs() < g.box_half_length_m && ly.abs() < g.box_half_width_m {
                        continue;
                    }
                }
                self.height_m[i] = hgt;
                let thr = g.edge0_mm + g.edge_k_per_mm2 * zf * zf;
                let left = if u > 0 { self.labels[i - 1] } else { NONE };
                let up = if v > 0 { self.labels[i - w] } else { NONE };
                let join_left = left != NONE && (zf - mm[i - 1] as f32).abs() < thr;
                let join_up = up != NONE && (zf - mm[i - w] as f32).abs() < thr;
                self.labels[i] = match (join_left, join_up) {
                    (false, false) => {
                        let l = self.parent.len() as u32;
                        self.parent.push(l);
                        l
                    }
                    (true, false) => left,
                    (false, true) => up,
                    (true, true) => {
                        let (a, b) = (find(&mut self.parent, left), find(&mut self.parent, up));
                        if a != b {
                            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                            self.parent[hi as usize] = lo;
                        }
                        left
                    }
                };
            }
        }
    }

    /// Pass 2: final component ids, and per component its size, box, lowest point and how many
    /// of its low ("feet") pixels stand inside the board's footprint.
    fn component_statistics(&mut self, image: &DepthImage, g: &FrameGeometry) {
        let (w, h) = (image.width, image.height);
        let mm = &image.mm;
        self.comp_of.clear();
        self.comp_of.resize(self.parent.len(), NONE);
        self.comps.clear();
        for v in 0..h {
            let row = v * w;
            for u in 0..w {
                let i = row + u;
                let l = self.labels[i];
                if l == NONE {
                    continue;
                }
                let r = find(&mut self.parent, l);
                let mut c = self.comp_of[r as usize];
                if c == NONE {
                    c = self.comps.len() as u32;
                    self.comp_of[r as usize] = c;
                    self.comps.push(Comp {
                        u_min: u32::MAX,
                        v_min: u32::MAX,
                        min_h: f32::INFINITY,
                        ..Comp::default()
                    });
                }
                self.labels[i] = c;
                let s = &mut self.comps[c as usize];
                s.count += 1;
                s.u_min = s.u_min.min(u as u32);
                s.u_max = s.u_max.max(u as u32);
                s.v_min = s.v_min.min(v as u32);
                s.v_max = s.v_max.max(v as u32);
                let hgt = self.height_m[i];
                s.min_h = s.min_h.min(hgt);
                if g.has_board && hgt < g.feet_band_top_m {
                    s.feet += 1;
                    let z = mm[i] as f32 * 0.001;
                    let (lx, ly) = g.on_board([self.ray_x[i] * z, self.ray_y[i] * z, z]);
                    if lx.abs() < g.foot_half_length_m && ly.abs() < g.foot_half_width_m {
                        s.feet_on_board += 1;
                    }
                }
            }
        }
    }

    /// The person: the largest component standing on the board (enough of its feet inside the
    /// footprint), or without a board the largest touching the floor, else the largest tall
    /// one. Returns it and the number of components large enough to count.
    fn choose_person(
        &self,
        g: &FrameGeometry,
        settings: &SegmentSettings,
        h: usize,
    ) -> Result<(u32, usize), SegmentError> {
        let min_px = settings.min_pixels as u32;
        let candidates = self.comps.iter().filter(|c| c.count >= min_px).count();
        let frac = settings.feet_on_board_fraction as f32;
        let pick_by = |c: &Comp| -> bool {
            if c.count < min_px {
                return false;
            }
            if g.has_board {
                c.feet > 0
                    && c.feet_on_board as f32 >= frac * c.feet as f32
                    && c.feet_on_board >= 20
            } else {
                (c.min_h as f64) < settings.floor_touch_m
            }
        };
        let largest = |pick: &dyn Fn(&Comp) -> bool| {
            self.comps
                .iter()
                .enumerate()
                .filter(|(_, c)| pick(c))
                .max_by_key(|(_, c)| c.count)
                .map(|(i, _)| i as u32)
        };
        // without a board and nothing touching the floor (the feet below the image, the floor
        // misfitted): the largest tall component, so that the person is not dropped because of
        // the scene
        let min_rows = (settings.fallback_min_height_share * h as f64) as u32;
        let chosen = largest(&pick_by).or_else(|| {
            if g.has_board {
                return None;
            }
            largest(&|c: &Comp| c.count >= min_px && c.v_max - c.v_min >= min_rows)
        });
        match chosen {
            Some(chosen) => Ok((chosen, candidates)),
            None => Err(SegmentError::NoPerson {
                components: candidates,
                min_pixels: settings.min_pixels,
            }),
        }
    }

    /// Pass 3: parts of the person cut off by a depth edge in front of it (a hand held
    /// towards the camera hides its forearm and floats before the trunk). A component joins
    /// when it borders the person in the image and is nearer there, by less than
    /// `attach_max_in_front_m`, and is small next to the person (another person in front
    /// is not a hand). Returns the person's statistics with the joined parts.
    fn attach_nearer_parts(
        &mut self,
        image: &DepthImage,
        chosen: u32,
        settings: &SegmentSettings,
    ) -> Comp {
        let (w, h) = (image.width, image.height);
        let mm = &image.mm;
        let mut c = self.comps[chosen as usize];
        self.attached.clear();
        self.attached.resize(self.comps.len(), false);
        let in_front_mm = (settings.attach_max_in_front_m * 1000.0) as f32;
        let max_count = (settings.attach_max_fraction * c.count as f64) as u32;
        for v in 0..h {
            let row = v * w;
            for u in 0..w {
                let i = row + u;
                let l = self.labels[i];
                if l == NONE || l == chosen || self.attached[l as usize] {
                    continue;
                }
                if self.comps[l as usize].count > max_count {
                    continue;
                }
                let zi = mm[i] as f32;
                let borders = [
                    (u > 0).then(|| i - 1),
                    (u + 1 < w).then(|| i + 1),
                    (v > 0).then(|| i - w),
                    (v + 1 < h).then(|| i + w),
                ]
                .into_iter()
                .flatten()
                .any(|j| {
                    self.labels[j] == chosen && {
                        let d = mm[j] as f32 - zi;
                        d > 0.0 && d < in_front_mm
                    }
                });
                if borders {
                    self.attached[l as usize] = true;
                }
            }
        }
        for (k, a) in self.attached.iter().enumerate() {
            if *a {
                let o = self.comps[k];
                c.count += o.count;
                c.u_min = c.u_min.min(o.u_min);
                c.v_min = c.v_min.min(o.v_min);
                c.u_max = c.u_max.max(o.u_max);
                c.v_max = c.v_max.max(o.v_max);
                c.min_h = c.min_h.min(o.min_h);
            }
        }
        c
    }

    /// Pass 4: the person's pixels, the forest's input (everything else background) and the
    /// segment's summary.
    fn write_output(
        &self,
        image: &DepthImage,
        chosen: u32,
        c: &Comp,
        g: &FrameGeometry,
        candidates: usize,
        out: &mut PersonSegment,
    ) {
        let (w, h) = (image.width, image.height);
        let mm = &image.mm;
        out.width = w;
        out.height = h;
        out.pixels.clear();
        out.pixels.reserve(c.count as usize);
        out.forest_input.clear();
        out.forest_input.resize(w * h, BACKGROUND_MM);
        for (i, &l) in self.labels.iter().enumerate() {
            if l == chosen || (l != NONE && self.attached[l as usize]) {
                out.pixels.push(i as u32);
                out.forest_input[i] = mm[i];
            }
        }
        out.bbox = PixelBox {
            u_min: c.u_min,
            v_min: c.v_min,
            u_max: c.u_max,
            v_max: c.v_max,
        };
        out.pixel_count = c.count as usize;
        out.lowest_height_above_floor_m = c.min_h as f64;
        out.lowest_height_above_board_top_m = c.min_h as f64 - g.board_top_m as f64;
        out.on_board = g.has_board;
        out.components = candidates;
    }
}

/// Segments one frame (allocates its scratch; use a [`Segmenter`] per stream instead).
pub fn segment_person(
    image: &DepthImage,
    intrinsics: &Intrinsics,
    scene: &SceneEstimate,
    settings: &SegmentSettings,
) -> Result<PersonSegment, SegmentError> {
    Segmenter::new().segment(image, intrinsics, scene, settings)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::test_support::*;
    use crate::scene::{
        camera_pose_in_board, fit_board, fit_floor, up_from_gravity, BoardSettings, FloorSettings,
        PlacementFallback,
    };
    use kinect_v1::render::{render_depth_m, Pose, RenderOptions, Scene, SceneChoice};

    const K: Intrinsics = Intrinsics::BURRUS_DEPTH;

    fn estimate(img: &DepthImage, o: &RenderOptions) -> SceneEstimate {
        let up = up_from_gravity(o.gravity_mps2);
        let floor = fit_floor(img, &K, up, &FloorSettings::default()).unwrap();
        let board = fit_board(img, &K, &floor, &BoardSettings::default());
        SceneEstimate {
            floor,
            board,
            camera: camera_pose_in_board(&floor, board.as_ref(), PlacementFallback::default()),
            accel_up: up,
            fitted_at_frame: 0,
        }
    }

    /// Per pixel, the true depth of the body alone / the board alone / the floor alone.
    fn layers(pose: &Pose, o: &RenderOptions) -> [Vec<Option<f64>>; 3] {
        let t = truth(pose, o);
        let alone = |scene| render_depth_m(pose, &RenderOptions { scene, ..o.clone() });
        // a far-away pose keeps the body out of the board and floor layers
        let away = |scene| {
            render_depth_m(
                &pose.translated([0.0, 0.0, -100.0]),
                &RenderOptions { scene, ..o.clone() },
            )
        };
        [
            alone(SceneChoice::BodyOnly),
            away(SceneChoice::Fixed(Scene {
                floor: None,
                board: t.board,
            })),
            away(SceneChoice::Fixed(Scene {
                floor: t.floor,
                board: None,
            })),
        ]
    }

    fn iou(seg: &PersonSegment, truth: &[bool]) -> f64 {
        let mut mine = vec![false; truth.len()];
        for &i in &seg.pixels {
            mine[i as usize] = true;
        }
        let inter = mine.iter().zip(truth).filter(|(a, b)| **a && **b).count();
        let union = mine.iter().zip(truth).filter(|(a, b)| **a || **b).count();
        inter as f64 / union.max(1) as f64
    }

    /// (IoU, person pixels that are truly board, truly floor).
    fn run(pitch: f64, roll: f64, height: f64, dist: f64, noise: bool) -> (f64, usize, usize) {
        let pose = standing(dist, height, pitch, roll);
        let o = options(pitch, roll, noise);
        let img = render(&pose, &o);
        let scene = estimate(&img, &o);
        assert!(scene.board.is_some());
        let seg = segment_person(&img, &K, &scene, &SegmentSettings::default()).unwrap();
        let [body, board, floor] = layers(&pose, &o);
        let nearest = |i: usize, layer: &[Option<f64>]| {
            layer[i].is_some_and(|d| {
                [&body, &board, &floor]
                    .iter()
                    .all(|l| l[i].is_none_or(|e| d <= e))
            })
        };
        let truth: Vec<bool> = (0..img.mm.len())
            .map(|i| nearest(i, &body) && img.mm[i] != 0)
            .collect();
        let on_board = seg
            .pixels
            .iter()
            .filter(|&&i| nearest(i as usize, &board))
            .count();
        let on_floor = seg
            .pixels
            .iter()
            .filter(|&&i| nearest(i as usize, &floor))
            .count();
        let j = iou(&seg, &truth);
        eprintln!(
            "segment pitch {pitch} roll {roll} h {height} d {dist} noise {noise}: IoU {j:.4}, {} px (truth {}), board px {on_board}, floor px {on_floor}, lowest {:.3} m above the top, {} comps",
            seg.pixel_count,
            truth.iter().filter(|t| **t).count(),
            seg.lowest_height_above_board_top_m,
            seg.components
        );
        assert_eq!(seg.pixel_count, seg.pixels.len());
        assert!(seg.on_board);
        for &i in &seg.pixels {
            assert_eq!(seg.forest_input[i as usize], img.mm[i as usize]);
        }
        let kept = seg
            .forest_input
            .iter()
            .filter(|&&m| m != BACKGROUND_MM)
            .count();
        assert_eq!(kept, seg.pixel_count);
        (j, on_board, on_floor)
    }

    #[test]
    fn person_matches_the_body_only_render() {
        for (pitch, roll, height, dist) in [
            (0.0, 0.0, 0.8, 2.5),
            (12.0, 0.0, 1.5, 2.5),
            (14.0, 2.0, 1.4, 2.5),
            (0.0, 0.0, 0.8, 3.2),
            (8.0, 0.0, 1.0, 2.0),
            (15.0, -1.0, 1.8, 3.0),
        ] {
            let (j, b, f) = run(pitch, roll, height, dist, false);
            assert!(j >= 0.95, "IoU {j}");
            assert_eq!((b, f), (0, 0), "board / floor pixels in the person");
            let (j, b, f) = run(pitch, roll, height, dist, true);
            assert!(j >= 0.98, "IoU with noise {j}");
            assert_eq!(b, 0, "board pixels in the person (noise)");
            assert!(f < 50, "floor pixels in the person (noise): {f}");
        }
    }

    #[test]
    fn a_second_body_is_not_picked() {
        let pose = standing(2.5, 0.8, 0.0, 0.0);
        let o = options(0.0, 0.0, true);
        let img = render(&pose, &o);
        let body_only = RenderOptions {
            scene: SceneChoice::BodyOnly,
            ..o.clone()
        };
        let truth: Vec<bool> = render(&pose, &body_only)
            .mm
            .iter()
            .map(|&m| m != 0)
            .collect();
        // another person standing on the floor to the side and behind, and one in front
        for d in [[0.9, -0.053, 0.4], [-0.8, -0.053, -0.6]] {
            let other = render(&pose.translated(d), &body_only);
            let both = merge(&img, &other);
            let scene = estimate(&both, &o);
            let seg = segment_person(&both, &K, &scene, &SegmentSettings::default()).unwrap();
            let mine = vec![false; truth.len()];
            let mut mine = mine;
            for &i in &seg.pixels {
                mine[i as usize] = true;
            }
            let stolen = other
                .mm
                .iter()
                .enumerate()
                .filter(|(i, &m)| m != 0 && mine[*i] && !truth[*i])
                .count();
            let j = iou(&seg, &truth);
            eprintln!(
                "second body at {d:?}: IoU {j:.4}, {stolen} of its pixels taken, {} comps",
                seg.components
            );
            assert!(stolen < 20);
            assert!(j > 0.85, "IoU {j}");
        }
    }

    /// A forearm pointing at the camera puts the hand in front of the trunk, more than one
    /// depth edge away from it: it must still be part of the person.
    #[test]
    fn a_hand_held_in_front_of_the_trunk_stays_with_the_person() {
        use kinect_v1::render::Joint as J;
        for noise in [false, true] {
            let mut pose = standing(2.5, 0.8, 0.0, 0.0);
            let torso = pose[J::Torso];
            // the forearm along the camera's ray: the hand hides it, seen alone
            let elbow = [0.14, torso[1] + 0.04, torso[2] - 0.2];
            let k = (torso[2] - 0.45) / elbow[2];
            pose[J::RightElbow] = elbow;
            pose[J::RightHand] = elbow.map(|c| c * k);
            let o = options(0.0, 0.0, noise);
            let img = render(&pose, &o);
            let scene = estimate(&img, &o);
            let person = Segmenter::new()
                .segment(&img, &K, &scene, &SegmentSettings::default())
                .unwrap();
            let hand = pose[J::RightHand];
            let near_hand: Vec<usize> = (0..img.mm.len())
                .filter(|&i| {
                    img.point(&K, i).is_some_and(|p| {
                        let d = [p[0] - hand[0], p[1] - hand[1], p[2] - hand[2]];
                        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() < 0.08
                    })
                })
                .collect();
            assert!(near_hand.len() > 100, "{} hand pixels", near_hand.len());
            let kept = near_hand
                .iter()
                .filter(|&&i| person.forest_input[i] != BACKGROUND_MM)
                .count();
            let share = kept as f64 / near_hand.len() as f64;
            eprintln!(
                "noise {noise}: {kept} of {} hand pixels kept",
                near_hand.len()
            );
            assert!(share > 0.9, "noise {noise}: {share:.2} of the hand kept");
        }
    }

    #[test]
    fn without_a_board_the_person_on_the_floor() {
        let pose = standing(2.5, 0.8, 0.0, 0.0);
        let o = options(0.0, 0.0, true);
        let floor_only = RenderOptions {
            scene: SceneChoice::Fixed(Scene {
                floor: truth(&pose, &o).floor,
                board: None,
            }),
            ..o.clone()
        };
        let pose = pose.translated([0.0, -0.053, 0.0]);
        let img = render(&pose, &floor_only);
        let scene = estimate(&img, &o);
        assert!(scene.board.is_none());
        let seg = segment_person(&img, &K, &scene, &SegmentSettings::default()).unwrap();
        let truth: Vec<bool> = render(
            &pose,
            &RenderOptions {
                scene: SceneChoice::BodyOnly,
                ..o.clone()
            },
        )
        .mm
        .iter()
        .map(|&m| m != 0)
        .collect();
        let j = iou(&seg, &truth);
        eprintln!("no board: IoU {j:.4}");
        assert!(!seg.on_board && j > 0.93);
    }

    /// Issue 10's hidden board: the person on the floor, the board just behind the heels, not
    /// in use (nobody stands on it). By the floor rule alone the board's pixels join the feet;
    /// with its box removed (`segment_into_removing`) none is left in the person.
    #[test]
    fn a_board_behind_the_heels_not_in_use_is_cut_off_the_person() {
        let pose = standing(2.5, 0.8, 0.0, 0.0);
        let o = options(0.0, 0.0, true);
        let under = truth(&pose, &o);
        let mut board = under.board.unwrap();
        // the heels are 40 mm behind the foot joints; the board's front face 5 mm behind them
        let behind = 0.04 + 0.005 + crate::scene::BOARD_WIDTH_M / 2.0;
        board.center[2] += behind;
        let room = RenderOptions {
            scene: SceneChoice::Fixed(Scene {
                floor: under.floor,
                board: Some(board),
            }),
            ..o.clone()
        };
        let pose = pose.translated([0.0, -0.053, 0.0]);
        let img = render(&pose, &room);
        let scene = estimate(&img, &o);
        // the board as the scene would give it (its fit is not what is tested here)
        let [x_axis, y_axis, normal] = board.axes;
        let seen = BoardFit {
            center_m: std::array::from_fn(|k| board.center[k] + normal[k] * board.half[2]),
            x_axis,
            y_axis,
            normal,
            heading_degs: 0.0,
            visible_length_m: crate::scene::BOARD_LENGTH_M,
            visible_width_m: crate::scene::BOARD_WIDTH_M,
            top_height_m: 2.0 * board.half[2],
            points: 1000,
            end_clipped: false,
        };
        let floor_only = SceneEstimate {
            board: None,
            ..scene
        };
        let board_layer = render_depth_m(
            &pose.translated([0.0, 0.0, -100.0]),
            &RenderOptions {
                scene: SceneChoice::Fixed(Scene {
                    floor: None,
                    board: Some(board),
                }),
                ..o.clone()
            },
        );
        let body_layer = render_depth_m(
            &pose,
            &RenderOptions {
                scene: SceneChoice::BodyOnly,
                ..o.clone()
            },
        );
        let board_pixels = |seg: &PersonSegment| {
            seg.pixels
                .iter()
                .filter(|&&i| {
                    let i = i as usize;
                    board_layer[i].is_some_and(|b| body_layer[i].is_none_or(|d| b < d))
                })
                .count()
        };
        let settings = SegmentSettings::default();
        let mut segmenter = Segmenter::new();
        let mut plain = PersonSegment::default();
        segmenter
            .segment_into(&img, &K, &floor_only, &settings, &mut plain)
            .unwrap();
        let mut cut = PersonSegment::default();
        segmenter
            .segment_into_removing(&img, &K, &floor_only, Some(&seen), &settings, &mut cut)
            .unwrap();
        let (before, after) = (board_pixels(&plain), board_pixels(&cut));
        eprintln!(
            "board pixels in the person: {before} by the floor rule, {after} with the box cut"
        );
        assert!(
            before > 200,
            "the board did not join the person ({before} px)"
        );
        assert_eq!(after, 0);
        assert!(!cut.on_board);
        // the person keeps the feet: at least 90 % of the floor rule's other pixels
        assert!(cut.pixel_count as f64 >= 0.9 * (plain.pixel_count - before) as f64);
    }

    #[test]
    fn segmenter_reuses_its_buffers() {
        let pose = standing(2.5, 0.8, 0.0, 0.0);
        let o = options(0.0, 0.0, true);
        let img = render(&pose, &o);
        let scene = estimate(&img, &o);
        let mut s = Segmenter::new();
        let mut out = PersonSegment::default();
        s.segment_into(&img, &K, &scene, &SegmentSettings::default(), &mut out)
            .unwrap();
        let first = out.clone();
        let other = render(&pose.translated([0.1, 0.0, 0.1]), &o);
        s.segment_into(&other, &K, &scene, &SegmentSettings::default(), &mut out)
            .unwrap();
        assert_ne!(first.pixels, out.pixels);
        s.segment_into(&img, &K, &scene, &SegmentSettings::default(), &mut out)
            .unwrap();
        assert_eq!(first, out);
    }

    #[test]
    fn junk_frames_do_not_panic() {
        let pose = standing(2.5, 0.8, 0.0, 0.0);
        let o = options(0.0, 0.0, false);
        let scene = estimate(&render(&pose, &o), &o);
        let mut no_board = scene;
        no_board.board = None;
        let mut state = 99u64;
        let noise: Vec<u16> = (0..640 * 480)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state % 2048) as u16
            })
            .collect();
        let frames = [
            to_image(&vec![0u16; 640 * 480]),
            to_image(&vec![2047u16; 640 * 480]),
            to_image(&noise),
            DepthImage {
                width: 640,
                height: 480,
                mm: vec![u16::MAX; 640 * 480],
            },
        ];
        let mut s = Segmenter::new();
        for img in &frames {
            for sc in [&scene, &no_board] {
                let _ = s.segment(img, &K, sc, &SegmentSettings::default());
            }
        }
        let zero = s.segment(&frames[0], &K, &scene, &SegmentSettings::default());
        assert!(matches!(zero, Err(SegmentError::NoPerson { .. })));
        let bad = DepthImage {
            width: 640,
            height: 480,
            mm: vec![0; 10],
        };
        assert!(matches!(
            s.segment(&bad, &K, &scene, &SegmentSettings::default()),
            Err(SegmentError::SizeMismatch { .. })
        ));
    }
}

//! The estimator: the gravity mean and the latest floor and board fits, refitted every N frames, averaged, never replaced by a worse fit.

#[allow(unused_imports)]
use super::*;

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
    pub camera: CameraPoseEstimate,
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
    /// The last refit's board at a refused place: there, but nobody stands on it.
    unused_board: Option<BoardFit>,
    /// Consistent board fits averaged into the current board (capped).
    board_fits: u32,
}

/// A refit's board within this of a refused one (m) is refused too.
pub(super) const REFUSED_RADIUS_M: f64 = 0.15;
/// Consistent fits of the floor and the board are averaged, each new one weighted at least
/// 1 / this.
pub(super) const AVERAGE_FITS: u32 = 8;

/// `a` and `b` averaged with weights `1 − w` and `w`, normalised.
pub(super) fn blend_unit(a: V3, b: V3, w: f64) -> V3 {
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
            unused_board: None,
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
            self.unused_board = Some(b);
            self.board_fits = 0;
            e.camera = camera_pose_in_board(&e.floor, None, self.settings.fallback);
        }
    }

    /// Boards refused so far.
    pub fn refused_boards(&self) -> usize {
        self.refused.len()
    }

    /// A board the last refit found where one was refused: it is there, but nobody stands on
    /// it (the segmentation removes its box all the same).
    pub fn unused_board(&self) -> Option<&BoardFit> {
        self.unused_board.as_ref()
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
        let found = fit_board(image, &self.intrinsics, &floor, &self.settings.board);
        let refused = |b: &BoardFit| {
            self.refused
                .iter()
                .any(|r| norm(sub(*r, b.center_m)) < REFUSED_RADIUS_M)
        };
        let unused = found.filter(|b| refused(b));
        let mut board = found.filter(|b| !refused(b));
        self.unused_board = unused;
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

//! Depth images in millimetres, the form every stage after the driver works on.

use kinect_v1::depth::{self, HEIGHT, WIDTH};
use kinect_v1::Intrinsics;

/// What the forest must read where there is no person: "far away" (PCL uses the int16
/// maximum, so that probes falling off the body see a large depth difference).
pub const BACKGROUND_MM: u16 = 32767;

/// A depth image in millimetres, row-major, `0` = no return.
#[derive(Clone, PartialEq)]
pub struct DepthImage {
    pub width: usize,
    pub height: usize,
    pub mm: Vec<u16>,
}

impl std::fmt::Debug for DepthImage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "DepthImage({}×{})", self.width, self.height)
    }
}

/// raw → mm lookup for the driver's depth model (0 = no value), rounded to whole mm.
pub fn raw_to_mm_table() -> Vec<u16> {
    depth::mm_table()
        .into_iter()
        .map(|mm| mm.round().clamp(0.0, u16::MAX as f32) as u16)
        .collect()
}

impl DepthImage {
    /// Converts one 640×480 11-bit frame with a table from [`raw_to_mm_table`].
    pub fn from_raw(raw: &[u16], table: &[u16]) -> DepthImage {
        let mut image = DepthImage {
            width: WIDTH,
            height: HEIGHT,
            mm: Vec::with_capacity(WIDTH * HEIGHT),
        };
        image.fill_from_raw(raw, table);
        image
    }

    /// [`DepthImage::from_raw`] into an existing image, reusing its buffer.
    pub fn fill_from_raw(&mut self, raw: &[u16], table: &[u16]) {
        self.width = WIDTH;
        self.height = HEIGHT;
        self.mm.clear();
        self.mm.extend(
            raw.iter()
                .map(|&r| table.get(r as usize).copied().unwrap_or(0)),
        );
        // a short frame (a driver bug) is padded with "no return" rather than trusted
        self.mm.resize(WIDTH * HEIGHT, 0);
    }

    /// Depth (mm, 0 = none) at column `u`, row `v`.
    pub fn at(&self, u: usize, v: usize) -> u16 {
        self.mm[v * self.width + u]
    }

    /// The camera-frame point (m) of pixel index `i`, `None` without a return.
    pub fn point(&self, intrinsics: &Intrinsics, i: usize) -> Option<[f64; 3]> {
        let z = self.mm[i];
        (z != 0).then(|| {
            intrinsics.pixel_to_point(
                (i % self.width) as f64,
                (i / self.width) as f64,
                z as f64 / 1000.0,
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_frames_convert_with_the_driver_model() {
        let table = raw_to_mm_table();
        let mut raw = vec![depth::RAW_NO_VALUE; WIDTH * HEIGHT];
        raw[0] = depth::m_to_raw(2.5);
        let img = DepthImage::from_raw(&raw, &table);
        assert!(
            (img.at(0, 0) as f64 - 2500.0).abs() < 20.0,
            "{}",
            img.at(0, 0)
        );
        assert_eq!(img.at(1, 0), 0);
        let p = img.point(&Intrinsics::BURRUS_DEPTH, 0).unwrap();
        assert!(
            p[0] > 0.0 && p[1] > 0.0,
            "top-left pixel is up and to +x: {p:?}"
        );
    }
}

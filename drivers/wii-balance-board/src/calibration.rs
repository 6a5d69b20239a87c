//! Factory calibration: the 0xA40020..=0xA4003F block plus 0xA40060..=0xA40061, its CRC-32, and
//! the raw-count → kilogram conversion.
//!
//! Layout (relative to 0xA40000): 0x20 unknown, 0x21 reference battery, 0x22–0x23 zero,
//! 0x24–0x2B 0 kg, 0x2C–0x33 17 kg, 0x34–0x3B 34 kg (each TR, BR, TL, BL as u16 big-endian),
//! 0x3C–0x3F CRC-32 (big-endian, IEEE/zlib) over 0x24–0x3B ‖ 0x20–0x21 ‖ 0x60–0x61,
//! 0x60 reference temperature, 0x61 = 0x01.

use thiserror::Error;

/// Number of sensors, always in the board's order TR, BR, TL, BL.
pub const SENSORS: usize = 4;

/// Kilograms between two calibration points.
pub const SEGMENT_KG: f64 = 17.0;

/// A real board's block (C. Kenner's, WiiBrew; test vector TV1), 0xA40020..=0xA4003F.
pub const TV1_BLOCK: [u8; 32] = [
    0x10, 0x69, 0x00, 0x00, // header
    0x07, 0xC3, 0x3C, 0xF8, 0x04, 0x8C, 0x29, 0x6B, // 0 kg
    0x0E, 0xD2, 0x43, 0x84, 0x0B, 0x3A, 0x30, 0x69, // 17 kg
    0x15, 0xE9, 0x4A, 0x10, 0x11, 0xEF, 0x37, 0x6E, // 34 kg
    0x5E, 0x40, 0xE9, 0xB6, // CRC-32
];

/// 0xA40060..=0xA40061 for [`TV1_BLOCK`]: the only tail with which its CRC matches.
pub const TV1_TAIL: [u8; 2] = [0x1A, 0x01];

/// Calibration errors.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CalibrationError {
    /// The block is not 32 bytes.
    #[error("calibration block must be 32 bytes (0xA40020..=0xA4003F), got {0}")]
    BlockLength(usize),
    /// The tail is not 2 bytes.
    #[error("calibration tail must be 2 bytes (0xA40060..=0xA40061), got {0}")]
    TailLength(usize),
    /// Stored and computed CRC differ: misaligned read, corrupt block or not a board.
    #[error("calibration CRC mismatch: stored 0x{stored:08X}, computed 0x{computed:08X}")]
    CrcMismatch {
        /// CRC stored at 0xA4003C.
        stored: u32,
        /// CRC computed over the block.
        computed: u32,
    },
}

/// CRC-32 (IEEE, zlib) over block bytes 0x24–0x3B, then 0x20–0x21, then the tail 0x60–0x61.
pub fn compute_crc(block: &[u8; 32], tail: &[u8; 2]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(&block[0x04..0x1C]);
    h.update(&block[0x00..0x02]);
    h.update(tail);
    h.finalize()
}

/// Options of the raw → kg conversion.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Conversion {
    /// Apply `0.999 · (1 − 0.0007 · (T − T_ref))` per sensor (WMRS/ESPH, from WiiBrew), where T
    /// is the report's temperature byte and T_ref the byte at 0xA40060. Off by default: no
    /// kernel or mainstream driver does it and its provenance is unclear.
    pub temperature_compensation: bool,
}

/// The temperature factor `0.999 · (1 − 0.0007 · (T − T_ref))`.
pub fn temperature_factor(temperature: u8, reference: u8) -> f64 {
    0.999 * (1.0 - 0.0007 * (f64::from(temperature) - f64::from(reference)))
}

/// A parsed calibration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Calibration {
    /// Bytes 0x20 and 0x21 (0x21 is the reference battery level).
    pub header: [u8; 2],
    /// Raw counts at 0, 17 and 34 kg; `points[k][s]` with s in TR, BR, TL, BL.
    pub points: [[u16; SENSORS]; 3],
    /// CRC stored at 0x3C–0x3F.
    pub crc: u32,
    /// Byte 0x60: reference temperature.
    pub reference_temperature: u8,
    /// Byte 0x61 (0x01 on known boards).
    pub tail_61: u8,
}

impl Calibration {
    /// Parses and checks the CRC. `block` = 0xA40020..=0xA4003F, `tail` = 0xA40060..=0xA40061.
    pub fn parse(block: &[u8], tail: &[u8]) -> Result<Self, CalibrationError> {
        let cal = Self::parse_unchecked(block, tail)?;
        let computed = cal.computed_crc();
        if computed != cal.crc {
            return Err(CalibrationError::CrcMismatch {
                stored: cal.crc,
                computed,
            });
        }
        Ok(cal)
    }

    /// Parses without checking the CRC (for diagnostics only).
    pub fn parse_unchecked(block: &[u8], tail: &[u8]) -> Result<Self, CalibrationError> {
        let block: &[u8; 32] = block
            .try_into()
            .map_err(|_| CalibrationError::BlockLength(block.len()))?;
        let tail: &[u8; 2] = tail
            .try_into()
            .map_err(|_| CalibrationError::TailLength(tail.len()))?;
        let be = |i: usize| u16::from_be_bytes([block[i], block[i + 1]]);
        let mut points = [[0u16; SENSORS]; 3];
        for (k, row) in points.iter_mut().enumerate() {
            for (s, p) in row.iter_mut().enumerate() {
                *p = be(0x04 + 8 * k + 2 * s);
            }
        }
        Ok(Self {
            header: [block[0], block[1]],
            points,
            crc: u32::from_be_bytes([block[0x1C], block[0x1D], block[0x1E], block[0x1F]]),
            reference_temperature: tail[0],
            tail_61: tail[1],
        })
    }

    /// Builds a calibration with a correct CRC (for emulators and tests).
    pub fn from_points(
        header: [u8; 2],
        points: [[u16; SENSORS]; 3],
        reference_temperature: u8,
    ) -> Self {
        let mut cal = Self {
            header,
            points,
            crc: 0,
            reference_temperature,
            tail_61: 0x01,
        };
        cal.crc = cal.computed_crc();
        cal
    }

    /// The real block TV1 with tail `1A 01`.
    pub fn tv1() -> Self {
        Self::parse(&TV1_BLOCK, &TV1_TAIL).expect("TV1 is a valid block")
    }

    /// The 32-byte block and 2-byte tail as stored on the board.
    pub fn to_bytes(&self) -> ([u8; 32], [u8; 2]) {
        let mut block = [0u8; 32];
        block[0] = self.header[0];
        block[1] = self.header[1];
        for (k, row) in self.points.iter().enumerate() {
            for (s, p) in row.iter().enumerate() {
                let i = 0x04 + 8 * k + 2 * s;
                block[i..i + 2].copy_from_slice(&p.to_be_bytes());
            }
        }
        block[0x1C..0x20].copy_from_slice(&self.crc.to_be_bytes());
        (block, [self.reference_temperature, self.tail_61])
    }

    /// CRC computed over this calibration's bytes.
    pub fn computed_crc(&self) -> u32 {
        let (block, tail) = self.to_bytes();
        compute_crc(&block, &tail)
    }

    /// Reference battery level (byte 0x21).
    pub fn reference_battery(&self) -> u8 {
        self.header[1]
    }

    /// True when every sensor has 0 kg < 17 kg < 34 kg counts, as any sane board does.
    pub fn is_monotonic(&self) -> bool {
        (0..SENSORS)
            .all(|s| self.points[0][s] < self.points[1][s] && self.points[1][s] < self.points[2][s])
    }

    /// Slopes (kg per count) of the two segments of sensor `s`; a degenerate segment borrows the
    /// other's slope, and both degenerate gives 0 (no division by zero, no NaN).
    fn slopes(&self, s: usize) -> (f64, f64) {
        let [c0, c17, c34] = [0, 1, 2].map(|k| f64::from(self.points[k][s]));
        let slope = |lo: f64, hi: f64| {
            if hi != lo {
                Some(SEGMENT_KG / (hi - lo))
            } else {
                None
            }
        };
        match (slope(c0, c17), slope(c17, c34)) {
            (Some(a), Some(b)) => (a, b),
            (Some(a), None) => (a, a),
            (None, Some(b)) => (b, b),
            (None, None) => (0.0, 0.0),
        }
    }

    /// Kilograms on sensor `s` (0..4 = TR, BR, TL, BL) for `raw` counts: piecewise-linear through
    /// the 0/17/34 kg points, extrapolated below 0 kg and above 34 kg (no clamping).
    pub fn sensor_kg(&self, s: usize, raw: u16) -> f64 {
        let s = s.min(SENSORS - 1);
        let (a, b) = self.slopes(s);
        let raw = f64::from(raw);
        let c0 = f64::from(self.points[0][s]);
        let c17 = f64::from(self.points[1][s]);
        if raw < c17 {
            (raw - c0) * a
        } else {
            SEGMENT_KG + (raw - c17) * b
        }
    }

    /// Kilograms on the four sensors, TR, BR, TL, BL, without temperature compensation.
    pub fn to_kg(&self, raw: [u16; SENSORS]) -> [f64; SENSORS] {
        std::array::from_fn(|s| self.sensor_kg(s, raw[s]))
    }

    /// Kilograms with options (temperature compensation needs the report's temperature byte).
    pub fn convert(
        &self,
        raw: [u16; SENSORS],
        temperature: Option<u8>,
        conversion: Conversion,
    ) -> [f64; SENSORS] {
        let mut kg = self.to_kg(raw);
        if conversion.temperature_compensation {
            if let Some(t) = temperature {
                let f = temperature_factor(t, self.reference_temperature);
                kg.iter_mut().for_each(|k| *k *= f);
            }
        }
        kg
    }

    /// Inverse of [`sensor_kg`](Self::sensor_kg), in fractional counts (same segments).
    pub fn sensor_counts(&self, s: usize, kg: f64) -> f64 {
        let s = s.min(SENSORS - 1);
        let (a, b) = self.slopes(s);
        let c0 = f64::from(self.points[0][s]);
        let c17 = f64::from(self.points[1][s]);
        if kg < SEGMENT_KG {
            if a == 0.0 {
                c0
            } else {
                c0 + kg / a
            }
        } else if b == 0.0 {
            c17
        } else {
            c17 + (kg - SEGMENT_KG) / b
        }
    }

    /// Raw counts for loads in kg (rounded, saturated to 0..=65535): what a board would send.
    pub fn to_raw(&self, kg: [f64; SENSORS]) -> [u16; SENSORS] {
        std::array::from_fn(|s| {
            let c = self.sensor_counts(s, kg[s]).round();
            if c.is_nan() {
                0
            } else {
                c.clamp(0.0, 65535.0) as u16
            }
        })
    }
}

#[cfg(test)]
// Loops over the four sensors index several arrays at once.
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    /// The kernel's integer conversion (hid-wiimote-modules.c), 10 g units, for comparison.
    fn kernel_10g(cal: &Calibration, s: usize, raw: u16) -> i64 {
        let [c0, c17, c34] = [0, 1, 2].map(|k| i64::from(cal.points[k][s]));
        let v = i64::from(raw);
        if v <= c0 {
            0
        } else if v < c17 {
            1700 * (v - c0) / (c17 - c0)
        } else if c34 == c17 {
            1700
        } else {
            1700 * (v - c17) / (c34 - c17) + 1700
        }
    }

    #[test]
    fn tv1_crc_and_values() {
        assert_eq!(compute_crc(&TV1_BLOCK, &TV1_TAIL), 0x5E40_E9B6);
        let cal = Calibration::parse(&TV1_BLOCK, &TV1_TAIL).unwrap();
        assert_eq!(cal.crc, 0x5E40_E9B6);
        assert_eq!(cal.header, [0x10, 0x69]);
        assert_eq!(cal.reference_battery(), 0x69);
        assert_eq!(cal.reference_temperature, 0x1A);
        assert_eq!(cal.points[0], [1987, 15608, 1164, 10603]);
        assert_eq!(cal.points[1], [3794, 17284, 2874, 12393]);
        assert_eq!(cal.points[2], [5609, 18960, 4591, 14190]);
        assert!(cal.is_monotonic());
        assert_eq!(cal.to_bytes(), (TV1_BLOCK, TV1_TAIL));
    }

    #[test]
    fn crc_mismatch_is_an_error() {
        // Any other tail fails (the doc's brute force found only 1A 01).
        let err = Calibration::parse(&TV1_BLOCK, &[0x19, 0x01]).unwrap_err();
        assert!(matches!(
            err,
            CalibrationError::CrcMismatch {
                stored: 0x5E40_E9B6,
                ..
            }
        ));
        // A block read one byte off (wjoy#35) fails too.
        let mut shifted = [0u8; 32];
        shifted[..31].copy_from_slice(&TV1_BLOCK[1..]);
        assert!(Calibration::parse(&shifted, &TV1_TAIL).is_err());
        // One flipped calibration bit.
        let mut b = TV1_BLOCK;
        b[0x10] ^= 0x01;
        assert!(Calibration::parse(&b, &TV1_TAIL).is_err());
        assert_eq!(
            Calibration::parse(&TV1_BLOCK[..24], &TV1_TAIL),
            Err(CalibrationError::BlockLength(24))
        );
        assert_eq!(
            Calibration::parse(&TV1_BLOCK, &[1]),
            Err(CalibrationError::TailLength(1))
        );
    }

    #[test]
    fn tv5_dolphin_default_crcs() {
        let c2022 = Calibration::from_points([0x01, 0x69], [[0; 4], [17000; 4], [34000; 4]], 0x19);
        assert_eq!(c2022.crc, 0x1325_BEFB);
        let c2025 =
            Calibration::from_points([0x01, 0x69], [[10000; 4], [11700; 4], [13400; 4]], 0x19);
        assert_eq!(c2025.crc, 0xDC71_0D7D);
    }

    #[test]
    fn kg_at_calibration_points_and_midpoints() {
        let cal = Calibration::tv1();
        for s in 0..SENSORS {
            for (k, kg) in [0.0, 17.0, 34.0].into_iter().enumerate() {
                let raw = cal.points[k][s];
                assert!((cal.sensor_kg(s, raw) - kg).abs() < 1e-12, "s{s} k{k}");
                assert_eq!(kernel_10g(&cal, s, raw), (kg * 100.0) as i64);
            }
        }
        // Integer midpoints of the first segment: kernel says 849, 850, 850, 850.
        let mids = [2890u16, 16446, 2019, 11498];
        let kernel: Vec<i64> = (0..4).map(|s| kernel_10g(&cal, s, mids[s])).collect();
        assert_eq!(kernel, vec![849, 850, 850, 850]);
        for s in 0..SENSORS {
            let ours = cal.sensor_kg(s, mids[s]);
            // The kernel truncates to 10 g: ours lies within [kernel, kernel + 10 g).
            let k = kernel[s] as f64 / 100.0;
            assert!(ours >= k && ours < k + 0.01, "s{s}: {ours} vs {k}");
        }
        // Second-segment midpoints.
        for s in 0..SENSORS {
            let mid = (cal.points[1][s] as f64 + cal.points[2][s] as f64) / 2.0;
            let kg = cal.sensor_kg(s, mid.floor() as u16);
            assert!((kg - 25.5).abs() < 0.01, "s{s}: {kg}");
        }
    }

    #[test]
    fn extrapolates_above_34_kg_and_below_0_kg() {
        let cal = Calibration::tv1();
        // TV2's raws through TV1: kernel gives 473 / 3823 / 6591 / 5308 (10 g).
        let raw = [2490u16, 19378, 7814, 16207];
        let kernel: Vec<i64> = (0..4).map(|s| kernel_10g(&cal, s, raw[s])).collect();
        assert_eq!(kernel, vec![473, 3823, 6591, 5308]);
        let kg = cal.to_kg(raw);
        for s in 0..SENSORS {
            let k = kernel[s] as f64 / 100.0;
            assert!(kg[s] >= k && kg[s] < k + 0.01, "s{s}: {} vs {k}", kg[s]);
        }
        assert!(
            kg[1] > 34.0 && kg[2] > 34.0 && kg[3] > 34.0,
            "not clamped: {kg:?}"
        );
        // Below the 0 kg point: negative, same slope as the first segment (kernel clamps to 0).
        let below = cal.sensor_kg(0, 1987 - 100);
        assert!((below - (-100.0 * 17.0 / 1807.0)).abs() < 1e-9);
        assert_eq!(kernel_10g(&cal, 0, 1887), 0);
        assert!(cal.sensor_kg(0, 0) < -18.0);
    }

    #[test]
    fn degenerate_segments_do_not_divide_by_zero() {
        let cal = Calibration::from_points([1, 0x69], [[100; 4], [100; 4], [200; 4]], 0x19);
        assert!(!cal.is_monotonic());
        let kg = cal.sensor_kg(0, 150);
        assert!((kg - (17.0 + 50.0 * 0.17)).abs() < 1e-9);
        let flat = Calibration::from_points([1, 0x69], [[100; 4], [100; 4], [100; 4]], 0x19);
        for raw in [0, 100, 65535] {
            assert!(flat.sensor_kg(2, raw).is_finite());
        }
        assert_eq!(flat.to_raw([5.0; 4]), [100; 4]);
    }

    #[test]
    fn inverse_round_trips_within_a_count() {
        let cal = Calibration::tv1();
        for kg in [-3.0, 0.0, 0.005, 8.5, 16.99, 17.0, 25.0, 34.0, 60.0] {
            let raw = cal.to_raw([kg; 4]);
            let back = cal.to_kg(raw);
            for (s, b) in back.iter().enumerate() {
                let per_count = 17.0 / 1676.0; // the coarsest segment of TV1
                assert!((b - kg).abs() <= per_count / 2.0 + 1e-9, "s{s} {kg}: {b}");
            }
        }
    }

    #[test]
    fn temperature_factor_is_a_switch() {
        let cal = Calibration::tv1();
        let raw = cal.to_raw([20.0; 4]);
        let off = cal.convert(raw, Some(0x1A + 10), Conversion::default());
        assert_eq!(off, cal.to_kg(raw));
        let on = cal.convert(
            raw,
            Some(0x1A + 10),
            Conversion {
                temperature_compensation: true,
            },
        );
        let f = 0.999 * (1.0 - 0.007);
        for s in 0..4 {
            assert!((on[s] - off[s] * f).abs() < 1e-12);
        }
        // Without a temperature byte (0x32 reports) nothing is applied.
        let none = cal.convert(
            raw,
            None,
            Conversion {
                temperature_compensation: true,
            },
        );
        assert_eq!(none, off);
        assert!((temperature_factor(0x1A, 0x1A) - 0.999).abs() < 1e-15);
    }
}

//! Centre of pressure from the Wii Balance Board's four loads (`docs/spec/recording-format.md`,
//! "Frames"): board frame, +x toward the right-hand sensors (TR, BR), +y toward the top sensors
//! (TL, TR); loads in the board's order TR, BR, TL, BL.

use serde::{Deserialize, Serialize};

/// A centre of pressure in the board frame, millimetres from the centre of the top surface.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CentreOfPressure {
    pub x_mm: f64,
    pub y_mm: f64,
}

/// Index of each sensor in a `kg` array (the board's own order).
pub const TR: usize = 0;
/// Bottom-right (the power-button edge is "bottom").
pub const BR: usize = 1;
/// Top-left.
pub const TL: usize = 2;
/// Bottom-left.
pub const BL: usize = 3;

/// The total load F = TR + BR + TL + BL, in kg.
pub fn total_load_kg(kg: [f64; 4]) -> f64 {
    kg[TR] + kg[BR] + kg[TL] + kg[BL]
}

/// The centre of pressure of the loads `kg` (order TR, BR, TL, BL) for a board whose sensor
/// centres are `sensor_spacing_mm = [Sx (left-right), Sy (front-back)]` apart:
///
/// `x = Sx/2 · ((TR + BR) − (TL + BL)) / F`, `y = Sy/2 · ((TL + TR) − (BL + BR)) / F`.
///
/// `None` when the total load F is below `min_load_kg` (nobody, or not enough weight, on the
/// board: the ratio is then dominated by the sensors' offsets) or when F or the result is not
/// finite. Individual loads may be negative (drift after taring); only F is checked.
pub fn centre_of_pressure(
    kg: [f64; 4],
    sensor_spacing_mm: [f64; 2],
    min_load_kg: f64,
) -> Option<CentreOfPressure> {
    let f = total_load_kg(kg);
    // Written so that a NaN load or threshold gives None.
    if !(f.is_finite() && f >= min_load_kg && f > 0.0) {
        return None;
    }
    let x_mm = sensor_spacing_mm[0] / 2.0 * ((kg[TR] + kg[BR]) - (kg[TL] + kg[BL])) / f;
    let y_mm = sensor_spacing_mm[1] / 2.0 * ((kg[TL] + kg[TR]) - (kg[BL] + kg[BR])) / f;
    (x_mm.is_finite() && y_mm.is_finite()).then_some(CentreOfPressure { x_mm, y_mm })
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: [f64; 2] = [433.0, 238.0];

    #[test]
    fn symmetric_loads_give_the_centre() {
        let c = centre_of_pressure([20.0, 20.0, 20.0, 20.0], S, 5.0).unwrap();
        assert_eq!(
            c,
            CentreOfPressure {
                x_mm: 0.0,
                y_mm: 0.0
            }
        );
        // Left-right symmetric but front-heavy: x = 0, y > 0.
        let c = centre_of_pressure([30.0, 10.0, 30.0, 10.0], S, 5.0).unwrap();
        assert_eq!(c.x_mm, 0.0);
        assert!((c.y_mm - 119.0 * 0.5).abs() < 1e-12);
    }

    #[test]
    fn single_sensor_loads_give_its_corner() {
        let c = centre_of_pressure([40.0, 0.0, 0.0, 0.0], S, 5.0).unwrap();
        assert_eq!(
            c,
            CentreOfPressure {
                x_mm: 216.5,
                y_mm: 119.0
            }
        );
        let c = centre_of_pressure([0.0, 40.0, 0.0, 0.0], S, 5.0).unwrap();
        assert_eq!(
            c,
            CentreOfPressure {
                x_mm: 216.5,
                y_mm: -119.0
            }
        );
        let c = centre_of_pressure([0.0, 0.0, 40.0, 0.0], S, 5.0).unwrap();
        assert_eq!(
            c,
            CentreOfPressure {
                x_mm: -216.5,
                y_mm: 119.0
            }
        );
        let c = centre_of_pressure([0.0, 0.0, 0.0, 40.0], S, 5.0).unwrap();
        assert_eq!(
            c,
            CentreOfPressure {
                x_mm: -216.5,
                y_mm: -119.0
            }
        );
    }

    #[test]
    fn formula_on_an_asymmetric_load() {
        let kg = [21.03, 18.77, 19.40, 17.02];
        let f = 21.03 + 18.77 + 19.40 + 17.02;
        assert_eq!(total_load_kg(kg), f);
        let c = centre_of_pressure(kg, S, 5.0).unwrap();
        assert!((c.x_mm - 216.5 * ((21.03 + 18.77) - (19.40 + 17.02)) / f).abs() < 1e-12);
        assert!((c.y_mm - 119.0 * ((19.40 + 21.03) - (17.02 + 18.77)) / f).abs() < 1e-12);
    }

    #[test]
    fn light_or_broken_loads_give_none() {
        assert_eq!(centre_of_pressure([1.0, 1.0, 1.0, 1.0], S, 5.0), None);
        assert!(centre_of_pressure([1.25, 1.25, 1.25, 1.25], S, 5.0).is_some());
        assert_eq!(centre_of_pressure([0.0; 4], S, 0.0), None);
        assert_eq!(
            centre_of_pressure([f64::NAN, 20.0, 20.0, 20.0], S, 5.0),
            None
        );
        assert_eq!(
            centre_of_pressure([f64::INFINITY, 20.0, 20.0, 20.0], S, 5.0),
            None
        );
        assert_eq!(centre_of_pressure([20.0; 4], S, f64::NAN), None);
    }
}

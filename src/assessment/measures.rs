//! The assessments' computations over one trial's samples. Pure: samples in, named measures out
//! (docs/assessments.md gives each definition and its source).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::kinds::Direction;
use crate::posturography::com::{base_of_support, distance_along};
use crate::posturography::{compute_descriptors, preprocess, PreprocessSettings};
use crate::signal::cop::{centre_of_pressure, total_load_kg, BL, BR, TL, TR};

/// One 15 Hz tick as an assessment keeps it: board frame, x toward the subject's right, y
/// anterior.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickSample {
    pub t_s: f64,
    /// The CoM's ground projection, mm (None: no CoM on this tick).
    pub com_mm: Option<[f64; 2]>,
    /// The foot joints' ground projections (left, right), m.
    pub feet_m: [Option<[f64; 2]>; 2],
}

/// One raw Balance Board sample: loads in the board's order TR, BR, TL, BL.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadSample {
    pub t_s: f64,
    pub kg: [f64; 4],
}

/// A measure's value with its unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasureValue {
    pub value: f64,
    pub unit: String,
}

/// Named measures and, for those that could not be computed, why.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Measures {
    pub values: BTreeMap<String, MeasureValue>,
    pub errors: BTreeMap<String, String>,
}

impl Measures {
    pub fn put(&mut self, name: impl Into<String>, unit: &str, value: f64) {
        let name = name.into();
        if value.is_finite() {
            self.values.insert(
                name,
                MeasureValue {
                    value,
                    unit: unit.to_string(),
                },
            );
        } else {
            self.errors
                .insert(name.clone(), format!("{name} is not finite ({value})"));
        }
    }

    pub fn fail(&mut self, name: impl Into<String>, why: impl Into<String>) {
        self.errors.insert(name.into(), why.into());
    }

    pub fn get(&self, name: &str) -> Option<f64> {
        self.values.get(name).map(|m| m.value)
    }

    pub fn extend(&mut self, other: Measures) {
        self.values.extend(other.values);
        self.errors.extend(other.errors);
    }
}

/// The Quijoux et al. 2021 descriptors of a trace (`(t_s, [ml_mm, ap_mm])`), as `PREFIX.NAME`.
fn sway_descriptors(prefix: &str, t_s: &[f64], xy_mm: &[[f64; 2]], out: &mut Measures) {
    let cm: Vec<[f64; 2]> = xy_mm.iter().map(|p| [p[0] / 10.0, p[1] / 10.0]).collect();
    match preprocess(t_s, &cm, &PreprocessSettings::default()) {
        Err(e) => out.fail(prefix.to_string(), format!("{prefix}: {e}")),
        Ok(s) => {
            for d in compute_descriptors(&s) {
                let name = format!("{prefix}.{}", d.name);
                match d.value {
                    Ok(v) => out.put(name, d.unit, v),
                    Err(e) => out.fail(name, e),
                }
            }
        }
    }
}

/// Quiet standing over one trial: the descriptors of the CoP (from the raw loads, samples with
/// at least `min_load_kg`) as `KEY.cop.NAME` and of the CoM's ground projection as
/// `KEY.com.NAME`.
pub fn quiet_standing(
    key: &str,
    loads: &[LoadSample],
    ticks: &[TickSample],
    sensor_spacing_mm: [f64; 2],
    min_load_kg: f64,
) -> Measures {
    let mut out = Measures::default();
    let (t, cop): (Vec<f64>, Vec<[f64; 2]>) = loads
        .iter()
        .filter_map(|s| {
            centre_of_pressure(s.kg, sensor_spacing_mm, min_load_kg)
                .map(|c| (s.t_s, [c.x_mm, c.y_mm]))
        })
        .unzip();
    sway_descriptors(&format!("{key}.cop"), &t, &cop, &mut out);
    let (t, com): (Vec<f64>, Vec<[f64; 2]>) = ticks
        .iter()
        .filter_map(|s| s.com_mm.map(|c| (s.t_s, c)))
        .unzip();
    sway_descriptors(&format!("{key}.com"), &t, &com, &mut out);
    out
}

/// The measures the Romberg quotients are given for (each `eyes closed / eyes open` of the same
/// surface and signal): the sway's speed, area and spread.
pub const ROMBERG_MEASURES: [&str; 4] = [
    "mean_velocity_ML_AND_AP",
    "confidence_ellipse_area_ML_AND_AP",
    "rms_ML",
    "rms_AP",
];

/// `romberg.SURFACE.SIGNAL.NAME = ec_SURFACE.SIGNAL.NAME / eo_SURFACE.SIGNAL.NAME` for the
/// [`ROMBERG_MEASURES`] of both signals.
pub fn romberg_quotients(surface: &str, trials: &Measures) -> Measures {
    let mut out = Measures::default();
    for signal in ["cop", "com"] {
        for m in ROMBERG_MEASURES {
            let name = format!("romberg.{surface}.{signal}.{m}");
            let eo = trials.get(&format!("eo_{surface}.{signal}.{m}"));
            let ec = trials.get(&format!("ec_{surface}.{signal}.{m}"));
            match (eo, ec) {
                (Some(eo), Some(ec)) if eo > 0.0 => out.put(name, "ratio", ec / eo),
                (Some(_), Some(_)) => out.fail(name, "the eyes-open value is 0"),
                _ => out.fail(
                    name,
                    format!("needs eo_{surface}.{signal}.{m} and ec_{surface}.{signal}.{m}"),
                ),
            }
        }
    }
    out
}

/// The support polygon (m) from the mean foot positions of `ticks`, as
/// `posturography::com::base_of_support` builds it for a subject `height_m` tall.
pub fn support_polygon(
    ticks: &[TickSample],
    height_m: f64,
    half_extent_m: [f64; 2],
) -> Option<Vec<(f64, f64)>> {
    let mean = |side: usize| {
        let f: Vec<[f64; 2]> = ticks.iter().filter_map(|t| t.feet_m[side]).collect();
        (!f.is_empty()).then(|| {
            let n = f.len() as f64;
            [
                f.iter().map(|p| p[0]).sum::<f64>() / n,
                f.iter().map(|p| p[1]).sum::<f64>() / n,
            ]
        })
    };
    base_of_support(&[mean(0), mean(1)], height_m, half_extent_m)
}

/// Directional control counts the path until the CoM first reaches this fraction of its
/// furthest excursion.
pub const REACHED: f64 = 0.9;
/// ...from the last time it was within this fraction of it (the movement's onset).
pub const ONSET: f64 = 0.1;

/// One lean of the limits of stability.
#[derive(Debug, Clone, PartialEq)]
pub struct Lean {
    /// The CoM's furthest excursion along the target direction from the reference stance, mm.
    pub excursion_mm: f64,
    /// The support's extent from the reference stance along the direction, mm.
    pub support_mm: f64,
    /// Directional control, %: (movement toward the target − movement across it) / movement
    /// toward it, over the path from the movement's onset (the last time within [`ONSET`] of
    /// the furthest excursion) until the CoM first reaches [`REACHED`] of it.
    pub directional_control_pct: Option<f64>,
    /// When the furthest excursion was reached, s.
    pub t_max_s: f64,
}

fn mean_com(ticks: &[TickSample]) -> Option<[f64; 2]> {
    let c: Vec<[f64; 2]> = ticks.iter().filter_map(|t| t.com_mm).collect();
    (!c.is_empty()).then(|| {
        let n = c.len() as f64;
        [
            c.iter().map(|p| p[0]).sum::<f64>() / n,
            c.iter().map(|p| p[1]).sum::<f64>() / n,
        ]
    })
}

/// One lean toward `direction`: the reference stance is the mean CoM over `reference`, the
/// support polygon (m) is the reference stance's; `lean` is the measured trial.
pub fn lean(
    direction: Direction,
    reference: &[TickSample],
    lean: &[TickSample],
    support_m: &[(f64, f64)],
) -> Result<Lean, String> {
    let r = mean_com(reference)
        .ok_or_else(|| "no CoM during the reference stance before the lean".to_string())?;
    let u = direction.unit();
    let path: Vec<(f64, [f64; 2])> = lean
        .iter()
        .filter_map(|t| t.com_mm.map(|c| (t.t_s, [c[0] - r[0], c[1] - r[1]])))
        .collect();
    if path.len() < 2 {
        return Err(format!(
            "{} CoM samples during the lean; at least 2 needed",
            path.len()
        ));
    }
    let along = |p: [f64; 2]| p[0] * u[0] + p[1] * u[1];
    let (i_max, _) = path
        .iter()
        .enumerate()
        .max_by(|a, b| along(a.1 .1).total_cmp(&along(b.1 .1)))
        .expect("at least 2");
    let excursion_mm = along(path[i_max].1);
    // the primary movement: up to the first arrival within REACHED of the furthest point (the
    // wobble of a held lean is not movement toward the target)
    let i_reached = path[..=i_max]
        .iter()
        .position(|p| along(p.1) >= REACHED * excursion_mm)
        .unwrap_or(i_max);
    // from the movement's onset: the last sample within ONSET of the reference stance before it
    // (the reaction time's stillness is no movement either way)
    let i_onset = path[..=i_reached]
        .iter()
        .rposition(|p| along(p.1) <= ONSET * excursion_mm)
        .unwrap_or(0);
    let (mut toward, mut across) = (0.0, 0.0);
    for w in path[i_onset..=i_reached].windows(2) {
        let d = [w[1].1[0] - w[0].1[0], w[1].1[1] - w[0].1[1]];
        toward += along(d);
        across += (d[0] * u[1] - d[1] * u[0]).abs();
    }
    let support_mm =
        1000.0 * distance_along((r[0] / 1000.0, r[1] / 1000.0), (u[0], u[1]), support_m);
    Ok(Lean {
        excursion_mm,
        support_mm,
        directional_control_pct: (toward > 0.0).then(|| 100.0 * (toward - across) / toward),
        t_max_s: path[i_max].0,
    })
}

/// The area of a simple polygon (shoelace), in the square of its unit.
pub fn polygon_area(points: &[[f64; 2]]) -> f64 {
    let n = points.len();
    let twice: f64 = (0..n)
        .map(|i| {
            let (a, b) = (points[i], points[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    twice.abs() / 2.0
}

/// The limits-of-stability polygon: each direction's excursion point (mm, from its reference
/// stance), in the directions' order; a failed lean counts as 0.
pub fn los_polygon(leans: &[(Direction, Option<f64>)]) -> Vec<[f64; 2]> {
    leans
        .iter()
        .map(|(d, e)| {
            let u = d.unit();
            let e = e.unwrap_or(0.0).max(0.0);
            [u[0] * e, u[1] * e]
        })
        .collect()
}

/// Weight-bearing symmetry over `loads`: each sample's share of the load on the right sensors
/// (TR + BR) and on the left (TL + BL), %; the mean share and its standard deviation.
pub fn weight_bearing(loads: &[LoadSample], min_load_kg: f64) -> Measures {
    let mut out = Measures::default();
    let right: Vec<f64> = loads
        .iter()
        .filter_map(|s| {
            let f = total_load_kg(s.kg);
            (f.is_finite() && f >= min_load_kg && f > 0.0)
                .then(|| 100.0 * (s.kg[TR] + s.kg[BR]) / f)
        })
        .collect();
    if right.len() < 2 {
        out.fail(
            "right_share_pct",
            format!(
                "{} board samples with at least {min_load_kg} kg; at least 2 needed",
                right.len()
            ),
        );
        return out;
    }
    let n = right.len() as f64;
    let mean = right.iter().sum::<f64>() / n;
    // the sample standard deviation (n − 1)
    let sd = (right.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let left_mean = {
        let l: f64 = loads
            .iter()
            .filter_map(|s| {
                let f = total_load_kg(s.kg);
                (f.is_finite() && f >= min_load_kg && f > 0.0)
                    .then(|| 100.0 * (s.kg[TL] + s.kg[BL]) / f)
            })
            .sum();
        l / n
    };
    out.put("right_share_pct", "%", mean);
    out.put("left_share_pct", "%", left_mean);
    out.put("share_sd_pct", "%", sd);
    // 0 = equal; positive: more on the right
    out.put("asymmetry_pct", "%", mean - left_mean);
    out.put("samples", "count", n);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ticks(f: impl Fn(f64) -> [f64; 2], from: f64, to: f64) -> Vec<TickSample> {
        let mut out = Vec::new();
        let mut k = (from * 15.0).round() as i64;
        while (k as f64) / 15.0 < to {
            let t = k as f64 / 15.0;
            out.push(TickSample {
                t_s: t,
                com_mm: Some(f(t)),
                feet_m: [Some([-0.1, 0.0]), Some([0.1, 0.0])],
            });
            k += 1;
        }
        out
    }

    #[test]
    fn a_straight_lean_has_its_excursion_and_full_directional_control() {
        let poly =
            support_polygon(&ticks(|_| [0.0, 0.0], 0.0, 1.0), 1.75, [0.2165, 0.119]).unwrap();
        // the CoM goes 60 mm forward along a straight line, from a reference at (5, -3)
        let r = ticks(|_| [5.0, -3.0], 0.0, 2.0);
        let l = ticks(
            |t| {
                let s = (t - 2.0).clamp(0.0, 2.0) / 2.0 * 60.0;
                [5.0, -3.0 + s]
            },
            2.0,
            8.0,
        );
        let lean = lean(Direction::Forward, &r, &l, &poly).unwrap();
        assert!((lean.excursion_mm - 60.0).abs() < 1e-9, "{lean:?}");
        assert!(
            (lean.directional_control_pct.unwrap() - 100.0).abs() < 1e-9,
            "{lean:?}"
        );
        // the support ahead of (5, -3) mm: the toe line 0.8 · 0.152 · 1.75 m ahead of the
        // foot joints (y = 0), clipped to the board's 119 mm
        let toe = (0.8f64 * 0.152 * 1.75 * 1000.0).min(119.0);
        assert!((lean.support_mm - (toe + 3.0)).abs() < 1e-6, "{lean:?}");
    }

    #[test]
    fn a_zigzag_lean_loses_directional_control_by_its_sideways_path() {
        let poly =
            support_polygon(&ticks(|_| [0.0, 0.0], 0.0, 1.0), 1.75, [0.2165, 0.119]).unwrap();
        let r = ticks(|_| [0.0, 0.0], 0.0, 1.0);
        // to the right 40 mm, while going 10 mm up and back down in AP twice: the path across
        // is 40 mm, toward 40 mm: (40 − 40) / 40 = 0 %
        let l: Vec<TickSample> = (0..=8)
            .map(|i| TickSample {
                t_s: 1.0 + i as f64 * 0.1,
                com_mm: Some([5.0 * i as f64, if i % 4 == 2 { 10.0 } else { 0.0 }]),
                feet_m: [None, None],
            })
            .collect();
        let lean = lean(Direction::Right, &r, &l, &poly).unwrap();
        assert!((lean.excursion_mm - 40.0).abs() < 1e-9);
        assert!(
            lean.directional_control_pct.unwrap().abs() < 1e-9,
            "{lean:?}"
        );
        // a lean that never moves toward the target has no directional control
        let still = ticks(|_| [0.0, 0.0], 1.0, 3.0);
        let l = super::lean(Direction::Left, &r, &still, &poly).unwrap();
        assert_eq!(l.directional_control_pct, None);
        assert_eq!(l.excursion_mm, 0.0);
        assert!(super::lean(Direction::Left, &[], &still, &poly).is_err());
    }

    #[test]
    fn the_los_polygon_of_equal_leans_is_the_regular_octagon() {
        let leans: Vec<(Direction, Option<f64>)> =
            Direction::ALL.iter().map(|d| (*d, Some(100.0))).collect();
        let area = polygon_area(&los_polygon(&leans));
        // 2·√2·r² for a regular octagon of circumradius r
        assert!((area - 2.0 * 2f64.sqrt() * 1e4).abs() < 1e-6, "{area}");
        assert_eq!(
            polygon_area(&[[0.0, 0.0], [2.0, 0.0], [2.0, 3.0], [0.0, 3.0]]),
            6.0
        );
    }

    #[test]
    fn weight_bearing_shares_from_the_four_sensors() {
        // 60 % right, then 70 % right: mean 65, sample sd √50 ≈ 7.07
        let loads = [
            LoadSample {
                t_s: 0.0,
                kg: [30.0, 12.0, 20.0, 8.0],
            },
            LoadSample {
                t_s: 0.01,
                kg: [35.0, 14.0, 15.0, 6.0],
            },
            LoadSample {
                t_s: 0.02,
                kg: [1.0, 1.0, 1.0, 1.0],
            }, // below the load threshold
        ];
        let m = weight_bearing(&loads, 20.0);
        assert!((m.get("right_share_pct").unwrap() - 65.0).abs() < 1e-9);
        assert!((m.get("left_share_pct").unwrap() - 35.0).abs() < 1e-9);
        assert!((m.get("share_sd_pct").unwrap() - 50f64.sqrt()).abs() < 1e-9);
        assert!((m.get("asymmetry_pct").unwrap() - 30.0).abs() < 1e-9);
        let m = weight_bearing(&loads[2..], 20.0);
        assert!(
            m.errors["right_share_pct"].contains("0 board samples"),
            "{m:?}"
        );
    }

    #[test]
    fn romberg_quotients_are_eyes_closed_over_eyes_open() {
        let mut t = Measures::default();
        for signal in ["cop", "com"] {
            for (i, m) in ROMBERG_MEASURES.iter().enumerate() {
                t.put(format!("eo_firm.{signal}.{m}"), "cm", 1.0 + i as f64);
                t.put(
                    format!("ec_firm.{signal}.{m}"),
                    "cm",
                    3.0 * (1.0 + i as f64),
                );
            }
        }
        let q = romberg_quotients("firm", &t);
        assert_eq!(q.values.len(), 8);
        assert!(q
            .values
            .values()
            .all(|v| (v.value - 3.0).abs() < 1e-12 && v.unit == "ratio"));
        let q = romberg_quotients("foam", &t);
        assert!(q.values.is_empty() && q.errors.len() == 8);
    }

    #[test]
    fn quiet_standing_sway_of_a_known_sinusoid() {
        // CoP: a 0.5 Hz ML sinusoid of 10 mm amplitude at 100 Hz on a 433 × 238 mm board; its
        // RMS is 10/√2 mm = 0.7071 cm (preprocessing: 10 Hz low-pass, no effect at 0.5 Hz)
        let s = [433.0, 238.0];
        let loads: Vec<LoadSample> = (0..2000)
            .map(|i| {
                let t = i as f64 * 0.01;
                let x = 10.0 * (std::f64::consts::PI * t).sin();
                let right = 0.5 + x / s[0];
                LoadSample {
                    t_s: t,
                    kg: [
                        35.0 * right,
                        35.0 * right,
                        35.0 * (1.0 - right),
                        35.0 * (1.0 - right),
                    ],
                }
            })
            .collect();
        let com = ticks(|t| [5.0 * (std::f64::consts::PI * t).sin(), 0.0], 0.0, 20.0);
        let m = quiet_standing("eo_firm", &loads, &com, s, 20.0);
        let rms = m.get("eo_firm.cop.rms_ML").unwrap();
        assert!((rms - 1.0 / 2f64.sqrt()).abs() < 0.01, "{rms}");
        assert!(m.get("eo_firm.cop.rms_AP").unwrap() < 1e-6);
        let rms = m.get("eo_firm.com.rms_ML").unwrap();
        assert!((rms - 0.5 / 2f64.sqrt()).abs() < 0.01, "{rms}");
    }
}

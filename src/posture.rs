//! Static postures: windows of the 15 Hz series in which the subject holds still, merged into
//! postures, exactly as `shared/docs/sesc-model.md` defines them.
//!
//! A window of `window_s` (1 s = 15 ticks) is static when every tick is valid (CoP, load and the
//! pose), the population standard deviation of the CoP is strictly below `cop_std_max_mm` on each
//! axis, and for every segment the population standard deviation of the angle between its
//! direction and the window's mean direction is strictly below `angle_std_max_deg`. The torso
//! counts as two directions (its frame's x and z axes), the 8 limbs as one each. Overlapping static
//! windows that follow one another form one posture; a posture whose mean load is below
//! `min_load_kg` is discarded.

use nalgebra::Vector3;

use crate::body::{BodyPose, Limb};
use crate::pipeline::Tick;

/// Thresholds of the static-posture detector; all are settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PostureSettings {
    /// Window length, seconds (1 s in the paper).
    pub window_s: f64,
    /// CoP standard deviation limit per axis, mm (strict).
    pub cop_std_max_mm: f64,
    /// Segment angle standard deviation limit, degrees (strict).
    pub angle_std_max_deg: f64,
    /// Postures with a lower mean total load are discarded (nobody, or half, on the board).
    pub min_load_kg: f64,
}

impl Default for PostureSettings {
    fn default() -> Self {
        PostureSettings {
            window_s: 1.0,
            cop_std_max_mm: 3.0,
            angle_std_max_deg: 5.0,
            min_load_kg: 10.0,
        }
    }
}

/// One static posture: its time span and its means.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticPosture {
    /// 0-based, in time order, among the kept postures.
    pub index: usize,
    /// Time of the first and last tick, seconds.
    pub t_start: f64,
    pub t_end: f64,
    /// Number of 15 Hz ticks.
    pub ticks: usize,
    pub mean_cop_mm: [f64; 2],
    pub mean_load_kg: f64,
    /// Elementwise mean of the ticks' poses (the SESC is linear in it).
    pub mean_pose: BodyPose,
}

/// The postures of a series, and how many were discarded as unloaded.
#[derive(Debug, Clone, Default)]
pub struct PostureDetection {
    pub postures: Vec<StaticPosture>,
    pub discarded_unloaded: usize,
}

fn population_std(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let n = values.clone().count() as f64;
    let mean = values.clone().sum::<f64>() / n;
    (values.map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt()
}

fn directions(pose: &BodyPose) -> [Vector3<f64>; 10] {
    let mut d = [Vector3::zeros(); 10];
    d[0] = pose.torso_frame.column(0).into_owned();
    d[1] = pose.torso_frame.column(2).into_owned();
    for l in Limb::ALL {
        d[2 + l.index()] = pose.direction(l);
    }
    d
}

/// Number of ticks in a window at this rate.
pub fn window_ticks(settings: &PostureSettings, rate_hz: f64) -> usize {
    ((settings.window_s * rate_hz).round() as usize).max(2)
}

fn window_is_static(window: &[Tick], settings: &PostureSettings) -> bool {
    let mut cops = Vec::with_capacity(window.len());
    let mut dirs = Vec::with_capacity(window.len());
    for tick in window {
        match (tick.cop_mm, tick.load_kg, &tick.pose) {
            (Some(c), Some(_), Some(p)) => {
                cops.push(c);
                dirs.push(directions(p));
            }
            _ => return false,
        }
    }
    for axis in 0..2 {
        if population_std(cops.iter().map(|c| c[axis])) >= settings.cop_std_max_mm {
            return false;
        }
    }
    for seg in 0..10 {
        let sum: Vector3<f64> = dirs.iter().map(|d| d[seg]).sum();
        let Some(mean) = sum.try_normalize(1e-12) else {
            return false;
        };
        let angles = dirs
            .iter()
            .map(|d| d[seg].dot(&mean).clamp(-1.0, 1.0).acos().to_degrees());
        if population_std(angles) >= settings.angle_std_max_deg {
            return false;
        }
    }
    true
}

/// Finds the static postures of a dense, consecutive series of ticks.
pub fn find_static_postures(
    ticks: &[Tick],
    rate_hz: f64,
    settings: &PostureSettings,
) -> PostureDetection {
    let w = window_ticks(settings, rate_hz);
    let mut out = PostureDetection::default();
    if ticks.len() < w {
        return out;
    }
    let starts: Vec<bool> = (0..=ticks.len() - w)
        .map(|i| window_is_static(&ticks[i..i + w], settings))
        .collect();
    // Union of overlapping static windows: a window that starts before the current span ends
    // extends it.
    let mut spans: Vec<(usize, usize)> = Vec::new();
    for (i, _) in starts.iter().enumerate().filter(|(_, s)| **s) {
        match spans.last_mut() {
            Some((_, end)) if i < *end => *end = i + w,
            _ => spans.push((i, i + w)),
        }
    }
    for (first, end) in spans {
        let span = &ticks[first..end];
        let n = span.len() as f64;
        let mut cop = [0.0; 2];
        let mut load = 0.0;
        for tick in span {
            let c = tick.cop_mm.unwrap_or_default();
            cop[0] += c[0] / n;
            cop[1] += c[1] / n;
            load += tick.load_kg.unwrap_or_default() / n;
        }
        if load < settings.min_load_kg {
            out.discarded_unloaded += 1;
            continue;
        }
        let Some(mean_pose) = BodyPose::mean(span.iter().filter_map(|t| t.pose.as_ref())) else {
            continue;
        };
        out.postures.push(StaticPosture {
            index: out.postures.len(),
            t_start: span[0].t,
            t_end: span[span.len() - 1].t,
            ticks: span.len(),
            mean_cop_mm: cop,
            mean_load_kg: load,
            mean_pose,
        });
    }
    out
}

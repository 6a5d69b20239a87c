//! A recording's 15 Hz ticks written out: CSV (one row a tick) and C3D (the joints, the CoM
//! and the CoP as points, the board's loads as analog channels). One writer of each, used by
//! `sesc export` and by the dashboard's downloads (`/api/v1/sessions/{id}/export.csv`, …), so
//! the two give the same bytes for the same recording, model and time range.

use std::io::Write;
use std::path::Path;

use crate::analysis::ProcessError;
use crate::profile::Estimator;
use crate::recording::{CameraPose, Joint, Record, RecordingError, RecordingReader};
use crate::signal::SignalSettings;

/// Analog samples per 15 Hz frame in the C3D (90 Hz, near the board's ~100 Hz).
pub const C3D_ANALOG_PER_FRAME: u16 = 6;
/// The longest interval between board records bridged by the C3D's linear interpolation.
pub const C3D_MAX_ANALOG_GAP_S: f64 = 0.1;

/// What to export: the recording, how its ticks are made, the CoM's model (none: the CoM
/// columns stay empty) and the ticks' time range (an assessment's; none: every tick).
#[derive(Clone, Copy)]
pub struct ExportSource<'a> {
    pub recording: &'a Path,
    pub signal: &'a SignalSettings,
    pub camera: Option<CameraPose>,
    pub estimator: Option<&'a Estimator>,
    /// Ticks with `from_s ≤ t ≤ to_s`, seconds on the recording's clock.
    pub range_s: Option<(f64, f64)>,
}

impl ExportSource<'_> {
    fn keeps(&self, t: f64) -> bool {
        self.range_s.is_none_or(|(from, to)| t >= from && t <= to)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Process(#[from] ProcessError),
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("writing the export: {0}")]
    Write(#[from] std::io::Error),
    #[error("{recording}: {why}")]
    C3d { recording: String, why: String },
}

fn cell(out: &mut String, v: Option<f64>) {
    out.push(',');
    if let Some(v) = v.filter(|v| v.is_finite()) {
        out.push_str(&v.to_string());
    }
}

/// The tick CSV's header line.
pub fn tick_csv_header() -> String {
    let mut h = String::from(
        "t_s,com_x_m,com_y_m,com_z_m,com_ground_x_m,com_ground_y_m,cop_x_mm,cop_y_mm,load_kg",
    );
    for j in Joint::CANONICAL {
        for axis in ["x", "y", "z"] {
            h.push_str(&format!(",{}_{axis}_m", j.name()));
        }
    }
    // after the joints, so that the columns before keep their places (files of before 0.1 read
    // by position); the CoM's sd and whether a forearm was inferred (docs/outputs.md)
    h.push_str(",com_sd_x_mm,com_sd_y_mm,com_inferred");
    h
}

/// Writes the header line and one row per tick to `out`; the rows written.
pub fn write_tick_csv(source: &ExportSource, out: &mut impl Write) -> Result<u64, ExportError> {
    writeln!(out, "{}", tick_csv_header())?;
    let mut rows = 0u64;
    let mut written: std::io::Result<()> = Ok(());
    crate::analysis::stream_recording(source.recording, source.signal, source.camera, |tick| {
        if written.is_err() || !source.keeps(tick.t) {
            return;
        }
        let com = match (source.estimator, &tick.pose) {
            (Some(e), Some(pose)) => Some(e.centre_of_mass(pose)),
            _ => None,
        };
        let mut line = tick.t.to_string();
        for v in [
            com.map(|c| c.x),
            com.map(|c| c.y),
            com.map(|c| c.z),
            com.map(|c| c.x),
            com.map(|c| c.y),
            tick.cop_mm.map(|c| c[0]),
            tick.cop_mm.map(|c| c[1]),
            tick.load_kg,
        ] {
            cell(&mut line, v);
        }
        for j in Joint::CANONICAL {
            let p = tick.joints[j as usize];
            for i in 0..3 {
                cell(&mut line, p.map(|p| p[i]));
            }
        }
        let sd_mm = match (source.estimator, &tick.pose) {
            (Some(e), Some(pose)) => e.com_sd_mm(pose),
            _ => None,
        };
        cell(&mut line, sd_mm.map(|s| s[0]));
        cell(&mut line, sd_mm.map(|s| s[1]));
        // 1: the CoM used an inferred forearm (its hand absent); empty where there is no CoM
        cell(
            &mut line,
            com.and(tick.pose.as_ref())
                .map(|p| f64::from(u8::from(p.is_inferred()))),
        );
        line.push('\n');
        written = out.write_all(line.as_bytes());
        rows += 1;
    })?;
    written?;
    out.flush()?;
    Ok(rows)
}

/// The board's four loads at `t`, linearly interpolated between the records around it; NaN
/// outside the records or across a gap longer than [`C3D_MAX_ANALOG_GAP_S`].
fn loads_at(board: &[(f64, [f64; 4])], t: f64) -> [f32; 4] {
    let i = board.partition_point(|(bt, _)| *bt <= t);
    if i == 0 || i == board.len() {
        return if i > 0 && (board[i - 1].0 - t).abs() < 1e-9 {
            board[i - 1].1.map(|v| v as f32)
        } else {
            [f32::NAN; 4]
        };
    }
    let ((t0, a), (t1, b)) = (board[i - 1], board[i]);
    if t1 - t0 > C3D_MAX_ANALOG_GAP_S {
        return [f32::NAN; 4];
    }
    let f = (t - t0) / (t1 - t0);
    std::array::from_fn(|k| (a[k] + f * (b[k] - a[k])) as f32)
}

/// The C3D file's data: points HEAD..RIGHT_FOOT, COM, COP (mm, 15 Hz, frame = tick + 1),
/// analog TR, BR, TL, BL (kg, 90 Hz).
pub fn tick_c3d(source: &ExportSource) -> Result<crate::c3d::C3dData, ExportError> {
    let name = source.recording.display().to_string();
    let rate = source.signal.rate_hz;
    let mut frames: Vec<(i64, Vec<Option<[f32; 3]>>)> = Vec::new();
    crate::analysis::stream_recording(source.recording, source.signal, source.camera, |tick| {
        if !source.keeps(tick.t) {
            return;
        }
        let mm = |p: [f64; 3]| Some(p.map(|v| (v * 1000.0) as f32));
        let mut points: Vec<Option<[f32; 3]>> = Joint::CANONICAL
            .iter()
            .map(|j| tick.joints[*j as usize].and_then(|p| mm([p.x, p.y, p.z])))
            .collect();
        let com = match (source.estimator, &tick.pose) {
            (Some(e), Some(pose)) => {
                let c = e.centre_of_mass(pose);
                mm([c.x, c.y, c.z])
            }
            _ => None,
        };
        points.push(com);
        points.push(tick.cop_mm.map(|c| [c[0] as f32, c[1] as f32, 0.0]));
        frames.push((tick.k, points));
    })?;
    let (Some(first), Some(last)) = (frames.first(), frames.last()) else {
        return Err(ExportError::C3d {
            recording: name,
            why: "no tick to export".into(),
        });
    };
    let (k0, k1) = (first.0, last.0);
    let n_points = Joint::CANONICAL.len() + 2;
    let mut points = vec![vec![None; n_points]; (k1 - k0 + 1) as usize];
    for (k, p) in frames {
        points[(k - k0) as usize] = p;
    }
    let mut reader = RecordingReader::open(source.recording)?;
    let mut board = Vec::new();
    while let Some(r) = reader.next_record()? {
        if let Record::Board(b) = r {
            board.push((b.t, b.kg));
        }
    }
    let spf = C3D_ANALOG_PER_FRAME as usize;
    let analog: Vec<Vec<f32>> = (0..points.len() * spf)
        .map(|i| {
            let t = (k0 as f64 + (i / spf) as f64) / rate + (i % spf) as f64 / (rate * spf as f64);
            loads_at(&board, t).to_vec()
        })
        .collect();
    let mut labels: Vec<String> = Joint::CANONICAL
        .iter()
        .map(|j| j.name().to_uppercase())
        .collect();
    labels.extend(["COM".to_string(), "COP".to_string()]);
    let mut descriptions: Vec<String> = Joint::CANONICAL
        .iter()
        .map(|j| format!("{} joint", j.name()))
        .collect();
    descriptions.extend([
        "whole-body centre of mass".to_string(),
        "centre of pressure (z = 0, the board top)".to_string(),
    ]);
    let first_frame = u16::try_from(k0 + 1).map_err(|_| ExportError::C3d {
        recording: name.clone(),
        why: format!("the first tick {k0} does not fit C3D's frame numbers"),
    })?;
    Ok(crate::c3d::C3dData {
        point_rate_hz: rate,
        first_frame,
        point_units: "mm".into(),
        point_labels: labels,
        point_descriptions: descriptions,
        points,
        analog_labels: ["TR", "BR", "TL", "BL"].map(String::from).to_vec(),
        analog_units: vec!["kg".into(); 4],
        analog_per_frame: C3D_ANALOG_PER_FRAME,
        analog,
    })
}

/// The C3D file's bytes ([`tick_c3d`] through `c3d::write`).
pub fn tick_c3d_bytes(source: &ExportSource) -> Result<Vec<u8>, ExportError> {
    let data = tick_c3d(source)?;
    crate::c3d::write(&data).map_err(|e| ExportError::C3d {
        recording: source.recording.display().to_string(),
        why: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loads_are_interpolated_inside_the_records_and_nan_across_a_gap() {
        let board = [(0.0, [1.0; 4]), (0.01, [3.0; 4]), (0.5, [5.0; 4])];
        assert_eq!(loads_at(&board, 0.005), [2.0; 4]);
        assert_eq!(loads_at(&board, 0.0), [1.0; 4]);
        assert!(loads_at(&board, 0.2)[0].is_nan(), "across a 0.49 s gap");
        assert!(loads_at(&board, -0.1)[0].is_nan());
        assert!(loads_at(&board, 0.6)[0].is_nan());
    }
}

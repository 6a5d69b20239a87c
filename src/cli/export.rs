//! `sesc export`: a recording's 15 Hz ticks as CSV (and its raw board stream beside it).

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use sesc::recording::{Joint, Record, RecordingReader};
use sesc::signal::centre_of_pressure;

use super::model_args::{ModelArgs, FORCE_WITHOUT_PROFILE};
use super::{analyse, CliResult, SettingsArgs};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// One row per 15 Hz tick, a header line first.
    Csv,
    /// C3D: the 15 joints, the CoM and the CoP as 3D points (mm) at 15 Hz, the four board loads
    /// as analog channels (kg) at 90 Hz.
    C3d,
}

/// Analog samples per 15 Hz frame in the C3D (90 Hz, near the board's ~100 Hz).
pub const C3D_ANALOG_PER_FRAME: u16 = 6;
/// The longest interval between board records bridged by the C3D's linear interpolation.
pub const C3D_MAX_ANALOG_GAP_S: f64 = 0.1;

#[derive(clap::Args, Debug)]
#[command(
    after_help = "CSV columns (board frame, empty where a value is missing):\n  \
t_s, com_x_m, com_y_m, com_z_m, com_ground_x_m, com_ground_y_m, cop_x_mm, cop_y_mm, load_kg,\n  \
then x_m, y_m, z_m of the 15 joints (head_x_m, ..., right_foot_z_m).\n\
--board-csv: t_s, tr_kg, br_kg, tl_kg, bl_kg, cop_x_mm, cop_y_mm per board record.\n\
C3D: points HEAD..RIGHT_FOOT, COM, COP (mm, 15 Hz, frame = tick + 1), analog TR, BR, TL, BL (kg, 90 Hz).\n\
See docs/posturography.md."
)]
pub struct Args {
    /// The recording (.jsonl or .jsonl.zst).
    #[arg(value_name = "REC")]
    pub recording: PathBuf,
    #[arg(long, value_enum, default_value = "csv")]
    pub format: Format,
    // the CoM columns' model: without --profile or --model they stay empty
    #[command(flatten)]
    pub model: ModelArgs,
    /// Where to write the ticks.
    #[arg(short, long, value_name = "OUT.csv")]
    pub output: PathBuf,
    /// Also write the raw board stream (every record, its loads and CoP) to this file.
    #[arg(long, value_name = "BOARD.csv")]
    pub board_csv: Option<PathBuf>,
    #[command(flatten)]
    pub settings: SettingsArgs,
}

fn create(path: &Path) -> CliResult<BufWriter<std::fs::File>> {
    Ok(BufWriter::new(
        std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?,
    ))
}

fn cell(out: &mut String, v: Option<f64>) {
    out.push(',');
    if let Some(v) = v.filter(|v| v.is_finite()) {
        out.push_str(&v.to_string());
    }
}

/// The tick CSV's header line.
pub fn tick_header() -> String {
    let mut h = String::from(
        "t_s,com_x_m,com_y_m,com_z_m,com_ground_x_m,com_ground_y_m,cop_x_mm,cop_y_mm,load_kg",
    );
    for j in Joint::CANONICAL {
        for axis in ["x", "y", "z"] {
            h.push_str(&format!(",{}_{axis}_m", j.name()));
        }
    }
    h
}

pub fn run(args: Args) -> CliResult<()> {
    let settings = args.settings.load()?;
    let name = args.recording.display().to_string();
    let estimator = if args.model.is_given() {
        let a = analyse(&args.recording, &settings)?;
        Some(args.model.estimator(&a, None)?)
    } else if args.model.force {
        return Err(FORCE_WITHOUT_PROFILE.into());
    } else {
        eprintln!(
            "sesc: note: no --profile or --model: the CoM columns of {} are empty",
            args.output.display()
        );
        None
    };
    if args.format == Format::C3d {
        return write_c3d(&args, &settings, estimator.as_ref());
    }
    let mut out = create(&args.output)?;
    writeln!(out, "{}", tick_header())?;
    let mut rows = 0u64;
    let mut written: std::io::Result<()> = Ok(());
    sesc::analysis::stream_recording(
        &args.recording,
        &settings.signal,
        settings.camera.pose_in_board,
        |tick| {
            if written.is_err() {
                return;
            }
            let com = match (&estimator, &tick.pose) {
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
            line.push('\n');
            written = out.write_all(line.as_bytes());
            rows += 1;
        },
    )?;
    written.map_err(|e| format!("{}: {e}", args.output.display()))?;
    out.flush()?;
    eprintln!("{name}: {rows} ticks written to {}", args.output.display());
    if let Some(path) = &args.board_csv {
        let mut reader = RecordingReader::open(&args.recording)?;
        let spacing = reader.header().board.sensor_spacing_mm;
        let mut out = create(path)?;
        writeln!(out, "t_s,tr_kg,br_kg,tl_kg,bl_kg,cop_x_mm,cop_y_mm")?;
        let mut n = 0u64;
        while let Some(r) = reader.next_record()? {
            let Record::Board(b) = r else { continue };
            let cop = centre_of_pressure(b.kg, spacing, settings.signal.min_load_kg);
            let mut line = b.t.to_string();
            for v in b.kg {
                cell(&mut line, Some(v));
            }
            cell(&mut line, cop.map(|c| c.x_mm));
            cell(&mut line, cop.map(|c| c.y_mm));
            line.push('\n');
            out.write_all(line.as_bytes())
                .map_err(|e| format!("{}: {e}", path.display()))?;
            n += 1;
        }
        out.flush()?;
        eprintln!("{name}: {n} board records written to {}", path.display());
    }
    Ok(())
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

fn write_c3d(
    args: &Args,
    settings: &sesc::settings::AnalysisSettings,
    estimator: Option<&sesc::Estimator>,
) -> CliResult<()> {
    let rate = settings.signal.rate_hz;
    let mut frames: Vec<(i64, Vec<Option<[f32; 3]>>)> = Vec::new();
    sesc::analysis::stream_recording(
        &args.recording,
        &settings.signal,
        settings.camera.pose_in_board,
        |tick| {
            let mm = |p: [f64; 3]| Some(p.map(|v| (v * 1000.0) as f32));
            let mut points: Vec<Option<[f32; 3]>> = Joint::CANONICAL
                .iter()
                .map(|j| tick.joints[*j as usize].and_then(|p| mm([p.x, p.y, p.z])))
                .collect();
            let com = match (estimator, &tick.pose) {
                (Some(e), Some(pose)) => {
                    let c = e.centre_of_mass(pose);
                    mm([c.x, c.y, c.z])
                }
                _ => None,
            };
            points.push(com);
            points.push(tick.cop_mm.map(|c| [c[0] as f32, c[1] as f32, 0.0]));
            frames.push((tick.k, points));
        },
    )?;
    let (Some(first), Some(last)) = (frames.first(), frames.last()) else {
        return Err(format!("{}: no tick to export", args.recording.display()).into());
    };
    let (k0, k1) = (first.0, last.0);
    let n_points = Joint::CANONICAL.len() + 2;
    let mut points = vec![vec![None; n_points]; (k1 - k0 + 1) as usize];
    for (k, p) in frames {
        points[(k - k0) as usize] = p;
    }
    let mut reader = RecordingReader::open(&args.recording)?;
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
    let data = sesc::c3d::C3dData {
        point_rate_hz: rate,
        first_frame: u16::try_from(k0 + 1).map_err(|_| {
            format!(
                "{}: the first tick {k0} does not fit C3D's frame numbers",
                args.recording.display()
            )
        })?,
        point_units: "mm".into(),
        point_labels: labels,
        point_descriptions: descriptions,
        points,
        analog_labels: ["TR", "BR", "TL", "BL"].map(String::from).to_vec(),
        analog_units: vec!["kg".into(); 4],
        analog_per_frame: C3D_ANALOG_PER_FRAME,
        analog,
    };
    let bytes =
        sesc::c3d::write(&data).map_err(|e| format!("{}: {e}", args.recording.display()))?;
    std::fs::write(&args.output, bytes).map_err(|e| format!("{}: {e}", args.output.display()))?;
    eprintln!(
        "{}: {} frames of {} points and 4 analog channels written to {}",
        args.recording.display(),
        data.points.len(),
        n_points,
        args.output.display()
    );
    Ok(())
}

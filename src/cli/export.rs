//! `sesc export`: a recording's 15 Hz ticks as CSV or C3D (the library's writers,
//! `sesc::export`, which the dashboard's downloads use too) and its raw board stream beside it.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use sesc::export::{tick_c3d, write_tick_csv, ExportError, ExportSource};
use sesc::recording::{Record, RecordingReader};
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

#[derive(clap::Args, Debug)]
#[command(
    after_help = "CSV columns (board frame, empty where a value is missing):\n  \
t_s, com_x_m, com_y_m, com_z_m, com_ground_x_m, com_ground_y_m, cop_x_mm, cop_y_mm, load_kg,\n  \
then x_m, y_m, z_m of the 15 joints (head_x_m, ..., right_foot_z_m),\n  \
then com_sd_x_mm, com_sd_y_mm (a profile's per-sample sd) and com_inferred (1: an absent hand's forearm inferred).\n\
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
    let source = ExportSource {
        recording: &args.recording,
        signal: &settings.signal,
        camera: settings.camera.pose_in_board,
        estimator: estimator.as_ref(),
        range_s: None,
    };
    let output = args.output.display().to_string();
    // a write error names the output file; the recording's errors name the recording
    let named = |e: ExportError| -> Box<dyn std::error::Error> {
        match e {
            ExportError::Write(e) => format!("{output}: {e}").into(),
            e => e.into(),
        }
    };
    if args.format == Format::C3d {
        let data = tick_c3d(&source).map_err(named)?;
        let bytes = sesc::c3d::write(&data).map_err(|e| format!("{name}: {e}"))?;
        std::fs::write(&args.output, bytes).map_err(|e| format!("{output}: {e}"))?;
        eprintln!(
            "{name}: {} frames of {} points and 4 analog channels written to {output}",
            data.points.len(),
            data.point_labels.len()
        );
        return Ok(());
    }
    let mut out = create(&args.output)?;
    let rows = write_tick_csv(&source, &mut out).map_err(named)?;
    eprintln!("{name}: {rows} ticks written to {output}");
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

//! `sesc metrics`: the posturography descriptors of a recording's window, for the CoP (board
//! records) or the CoM ground projection (15 Hz ticks with a profile or a literature model).

use std::path::{Path, PathBuf};

use sesc::posturography::{
    com, compute_descriptors, preprocess, Descriptor, Domain, PreprocessSettings,
};
use sesc::recording::{Joint, Record, RecordingReader};
use sesc::signal::centre_of_pressure;

use super::model_args::ModelArgs;
use super::{analyse, table, CliResult, SettingsArgs};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SignalChoice {
    /// The centre of pressure from the board records (ML = board x, AP = board y).
    Cop,
    /// The centre of mass' ground projection on the 15 Hz ticks, and the CoM measures.
    Com,
}

#[derive(clap::Args, Debug)]
#[command(after_help = "With --json, one object:\n  \
{\"signal\":\"cop\",\"t_from\":T0,\"t_to\":T1,\"descriptors\":{NAME:value},\"units\":{NAME:unit},\
\"errors\":{NAME:why}}\nNames are those of Quijoux et al. 2021's reference code \
(mean_distance_ML, confidence_ellipse_area_ML_AND_AP, ...). See docs/posturography.md.")]
pub struct Args {
    /// The recording (.jsonl or .jsonl.zst).
    #[arg(value_name = "REC")]
    pub recording: PathBuf,
    /// Start of the window, seconds of the recording (default: its first sample).
    #[arg(long = "from", value_name = "T0")]
    pub from_s: Option<f64>,
    /// End of the window (excluded), seconds (default: after its last sample).
    #[arg(long = "to", value_name = "T1")]
    pub to_s: Option<f64>,
    /// Which trace: the CoP, or the CoM's ground projection (needs --profile or --model).
    #[arg(long, value_enum, default_value = "cop")]
    pub signal: SignalChoice,
    // for --signal com
    #[command(flatten)]
    pub model: ModelArgs,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// A profile already read (e.g. from the store by `sesc report SESSION_ID`), with the name
    /// its messages give it; used instead of --profile.
    #[arg(skip)]
    pub loaded_profile: Option<Box<(sesc::Profile, PathBuf)>>,
}

/// The window's result.
pub struct Metrics {
    pub signal: &'static str,
    pub t_from: f64,
    pub t_to: f64,
    pub descriptors: Vec<Descriptor>,
}

fn in_window(t: f64, from: Option<f64>, to: Option<f64>) -> bool {
    from.is_none_or(|f| t >= f) && to.is_none_or(|e| t < e)
}

fn check_window(from: Option<f64>, to: Option<f64>) -> CliResult<()> {
    for (flag, v) in [("--from", from), ("--to", to)] {
        if v.is_some_and(|v| !v.is_finite()) {
            return Err(format!("{flag} must be a finite number of seconds").into());
        }
    }
    if let (Some(a), Some(b)) = (from, to) {
        if b <= a {
            return Err(format!("--to {b} must be after --from {a}").into());
        }
    }
    Ok(())
}

/// The loaded board samples' CoP in [from, to): (t s, [ML cm, AP cm]).
pub fn cop_samples(
    path: &Path,
    from: Option<f64>,
    to: Option<f64>,
    min_load_kg: f64,
) -> CliResult<(Vec<f64>, Vec<[f64; 2]>)> {
    let mut reader = RecordingReader::open(path)?;
    let spacing = reader.header().board.sensor_spacing_mm;
    let (mut t, mut x) = (Vec::new(), Vec::new());
    while let Some(r) = reader.next_record()? {
        if let Record::Board(b) = r {
            if !in_window(b.t, from, to) {
                continue;
            }
            if let Some(c) = centre_of_pressure(b.kg, spacing, min_load_kg) {
                t.push(b.t);
                x.push([c.x_mm / 10.0, c.y_mm / 10.0]);
            }
        }
    }
    Ok((t, x))
}

fn window_bounds(t: &[f64], from: Option<f64>, to: Option<f64>) -> (f64, f64) {
    (
        from.unwrap_or(t[0]),
        to.unwrap_or(t[t.len() - 1] + 1e-9).max(t[t.len() - 1]),
    )
}

pub fn compute(args: &Args) -> CliResult<Metrics> {
    check_window(args.from_s, args.to_s)?;
    let settings = args.settings.load()?;
    let name = args.recording.display().to_string();
    let pre = PreprocessSettings::default();
    match args.signal {
        SignalChoice::Cop => {
            if args.model.is_given() || args.model.force {
                return Err("--profile, --model and --force are for --signal com".into());
            }
            let (t, x) = cop_samples(
                &args.recording,
                args.from_s,
                args.to_s,
                settings.signal.min_load_kg,
            )?;
            if t.is_empty() {
                return Err(format!("{name}: no loaded board sample in the window").into());
            }
            let s = preprocess(&t, &x, &pre).map_err(|e| format!("{name}: the CoP: {e}"))?;
            let (t_from, t_to) = window_bounds(&t, args.from_s, args.to_s);
            Ok(Metrics {
                signal: "cop",
                t_from,
                t_to,
                descriptors: compute_descriptors(&s),
            })
        }
        SignalChoice::Com => {
            let a = analyse(&args.recording, &settings)?;
            let estimator = args.model.estimator(&a, args.loaded_profile.as_deref())?;
            let height_m = a.processed.header.subject.height_m.unwrap_or(1.70);
            let spacing = a.processed.header.board.sensor_spacing_mm;
            let mut samples = Vec::new();
            sesc::analysis::stream_recording(
                &args.recording,
                &settings.signal,
                settings.camera.pose_in_board,
                |tick| {
                    if !in_window(tick.t, args.from_s, args.to_s) {
                        return;
                    }
                    let Some(pose) = &tick.pose else { return };
                    let c = estimator.centre_of_mass(pose);
                    let foot = |j: Joint| tick.joints[j as usize].map(|p| [p.x, p.y]);
                    samples.push(com::ComSample {
                        t_s: tick.t,
                        com_m: [c.x, c.y, c.z],
                        cop_m: tick.cop_mm.map(|c| [c[0] / 1000.0, c[1] / 1000.0]),
                        feet_m: [foot(Joint::LeftFoot), foot(Joint::RightFoot)],
                    });
                },
            )?;
            if samples.is_empty() {
                return Err(format!("{name}: no tick with a CoM in the window").into());
            }
            let t: Vec<f64> = samples.iter().map(|s| s.t_s).collect();
            let x: Vec<[f64; 2]> = samples
                .iter()
                .map(|s| [s.com_m[0] * 100.0, s.com_m[1] * 100.0])
                .collect();
            let s = preprocess(&t, &x, &pre).map_err(|e| format!("{name}: the CoM: {e}"))?;
            let mut descriptors = compute_descriptors(&s);
            descriptors.extend(com::descriptors(
                &samples,
                settings.signal.rate_hz,
                height_m,
                [spacing[0] / 2000.0, spacing[1] / 2000.0],
            ));
            let (t_from, t_to) = window_bounds(&t, args.from_s, args.to_s);
            Ok(Metrics {
                signal: "com",
                t_from,
                t_to,
                descriptors,
            })
        }
    }
}

pub fn to_json(m: &Metrics) -> serde_json::Value {
    let mut values = serde_json::Map::new();
    let mut units = serde_json::Map::new();
    let mut errors = serde_json::Map::new();
    for d in &m.descriptors {
        units.insert(d.name.clone(), d.unit.into());
        match &d.value {
            Ok(v) => {
                values.insert(d.name.clone(), (*v).into());
            }
            Err(e) => {
                errors.insert(d.name.clone(), e.clone().into());
            }
        }
    }
    serde_json::json!({
        "signal": m.signal,
        "t_from": m.t_from,
        "t_to": m.t_to,
        "descriptors": values,
        "units": units,
        "errors": errors,
    })
}

fn format_value(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e5) {
        format!("{v:.4e}")
    } else {
        format!("{v:.4}")
    }
}

pub fn run(args: Args) -> CliResult<()> {
    let m = compute(&args)?;
    if args.json {
        println!("{}", to_json(&m));
        return Ok(());
    }
    println!(
        "{}: {} from {:.2} s to {:.2} s ({} descriptors, {} not computed)",
        args.recording.display(),
        m.signal,
        m.t_from,
        m.t_to,
        m.descriptors.len(),
        m.descriptors.iter().filter(|d| d.value.is_err()).count()
    );
    for domain in Domain::ALL {
        let of_domain: Vec<&Descriptor> = m
            .descriptors
            .iter()
            .filter(|d| d.domain == domain)
            .collect();
        if of_domain.is_empty() {
            continue;
        }
        println!("\n{}", domain.title());
        print!("{}", render_domain(&of_domain));
    }
    Ok(())
}

/// One domain's table: name, value, unit; a descriptor not computed shows "-" and a note
/// under the table says why (a reason is a sentence: in the unit column it made the table as
/// wide as the longest one).
fn render_domain(descriptors: &[&Descriptor]) -> String {
    let rows: Vec<Vec<String>> = descriptors
        .iter()
        .map(|d| {
            let value = d.value.as_ref().map_or("-".into(), |v| format_value(*v));
            vec![d.name.clone(), value, d.unit.to_string()]
        })
        .collect();
    let mut out = table::render(&["descriptor", "value", "unit"], &rows);
    for d in descriptors {
        if let Err(why) = &d.value {
            // most reasons already begin with the descriptor's name
            let named = if why.starts_with(d.name.as_str()) {
                why.clone()
            } else {
                format!("{}: {why}", d.name)
            };
            out.push_str(&format!("  not computed: {named}\n"));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reason_is_a_note_under_the_table_not_in_the_unit_column() {
        let reason = "the window holds a tracker stall of 0.40 s (more than 0.25 s)";
        let computed = Descriptor::new("rms_ML", Domain::Positional, "cm", 0.4321);
        let refused = Descriptor {
            name: "total_power_ML".into(),
            domain: Domain::Positional,
            unit: "cm^2",
            value: Err(reason.into()),
        };
        let named = Descriptor {
            name: "frequency_mode_ML".into(),
            domain: Domain::Positional,
            unit: "Hz",
            value: Err("frequency_mode_ML: the window has 4.88 s".into()),
        };
        let out = render_domain(&[&computed, &refused, &named]);
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines.len(), 7, "{out}");
        // a reason that names its descriptor is not named twice
        assert_eq!(
            lines[6], "  not computed: frequency_mode_ML: the window has 4.88 s",
            "{out}"
        );
        // the table's lines are as wide as the header's words need, not the reason
        let widest = lines[..5].iter().map(|l| l.chars().count()).max().unwrap();
        assert!(widest < 40, "{out}");
        assert!(lines[..5].iter().all(|l| !l.contains("stall")), "{out}");
        let row: Vec<&str> = lines[3].split_whitespace().collect();
        assert_eq!(row, ["total_power_ML", "-", "cm^2"], "{out}");
        assert_eq!(
            lines[5],
            format!("  not computed: total_power_ML: {reason}"),
            "{out}"
        );
    }
}

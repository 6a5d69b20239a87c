//! `sesc simulate`: a synthetic session of a simulated subject, with the truth beside it.

use std::path::PathBuf;

use sesc::recording::RecordingWriter;
use sesc::simulate::{simulate, NoiseConfig, SimulationConfig};

use super::CliResult;

#[derive(clap::Args, Debug)]
#[command(
    after_help = "The same --subject-seed gives the same person (body, mass distribution, \
tracker biases); --seed drives the postures, timing and noise. A calibration and a separate \
validation session of one subject:\n  \
sesc simulate --seed 1 -o calib.jsonl --truth truth.json\n  \
sesc simulate --seed 2 --subject-seed 1 -o test.jsonl\nThe error model is in docs/simulator.md."
)]
pub struct Args {
    /// Seed of the session (postures, timing, noise).
    #[arg(long)]
    pub seed: u64,
    /// Seed of the subject (defaults to --seed).
    #[arg(long)]
    pub subject_seed: Option<u64>,
    /// Number of static postures to hold.
    #[arg(long, default_value_t = 40)]
    pub postures: usize,
    /// Sensor and tracker errors: realistic, or none (an exact skeleton and board).
    #[arg(long, value_enum, default_value = "realistic")]
    pub noise: NoiseChoice,
    /// The recording to write (.jsonl, or .jsonl.zst for zstd).
    #[arg(short, long, value_name = "REC")]
    pub output: PathBuf,
    /// Also write the truth (true parameters, true CoM of every held posture) as JSON.
    #[arg(long, value_name = "TRUTH.json")]
    pub truth: Option<PathBuf>,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum NoiseChoice {
    Realistic,
    None,
}

pub fn run(args: Args) -> CliResult<()> {
    let mut config = SimulationConfig::new(args.seed);
    if let Some(s) = args.subject_seed {
        config.subject_seed = s;
    }
    config.postures = args.postures;
    config.noise = match args.noise {
        NoiseChoice::Realistic => NoiseConfig::realistic(),
        NoiseChoice::None => NoiseConfig::none(),
    };
    let session = simulate(&config)?;
    let mut writer = RecordingWriter::create(&args.output, &session.header)?;
    for r in &session.records {
        writer.write(r)?;
    }
    writer.finish()?;
    if let Some(path) = &args.truth {
        std::fs::write(path, session.truth.to_json_string() + "\n")
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    let duration = session.records.last().map_or(0.0, |r| r.t());
    eprintln!(
        "simulated subject {} ({} postures, {:.0} s, {} records) written to {}",
        session.header.subject.id.as_deref().unwrap_or("?"),
        session.truth.postures.len(),
        duration,
        session.records.len(),
        args.output.display()
    );
    Ok(())
}

//! `sesc replay`: the offline pipeline, one JSON line of CoM per valid 15 Hz tick.

use std::io::{BufWriter, Write};
use std::path::PathBuf;

use sesc::analysis::stream_recording;
use sesc::posture::StaticPosture;

use super::model_args::ModelArgs;
use super::{analyse, CliResult, SettingsArgs};

#[derive(clap::Args, Debug)]
#[command(
    after_help = "Output, one line per tick where the skeleton is complete (board frame):\n  \
{\"t\":12.4,\"com_m\":[x,y,z],\"com_board_mm\":[x,y],\"cop_board_mm\":[x,y] or null,\
\"load_kg\":68.2 or null,\"static\":true,\"model\":\"sesc\",\"com_sd_mm\":[x,y]}\n\
com_sd_mm (the CoM projection's standard deviation) only with a profile that stores the \
parameters' covariance; \"inferred\":true after it where a hand was absent and its forearm \
inferred (the skeleton otherwise complete).\nSee docs/outputs.md."
)]
pub struct Args {
    /// The recording (.jsonl or .jsonl.zst).
    #[arg(value_name = "REC")]
    pub recording: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
    /// Where to write the JSON lines ("-" for standard output).
    #[arg(short, long, value_name = "OUT.jsonl")]
    pub output: PathBuf,
    #[command(flatten)]
    pub settings: SettingsArgs,
}

/// One output line, fields in the documented order.
#[derive(serde::Serialize)]
struct CentreOfMassLine {
    t: f64,
    com_m: [f64; 3],
    com_board_mm: [f64; 2],
    cop_board_mm: Option<[f64; 2]>,
    load_kg: Option<f64>,
    #[serde(rename = "static")]
    is_static: bool,
    model: &'static str,
    /// Last, and absent without a covariance (older profiles, literature tables), so that
    /// readers of the earlier lines keep working.
    #[serde(skip_serializing_if = "Option::is_none")]
    com_sd_mm: Option<[f64; 2]>,
    /// After it, and only when true: a hand was absent and its forearm inferred.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    inferred: bool,
}

fn round(v: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (v * f).round() / f
}

/// The postures' tick spans, in order: tells, tick by tick, whether a tick is inside one.
struct StaticSpans {
    spans: Vec<(i64, i64)>,
    next: usize,
}

impl StaticSpans {
    fn new(postures: &[StaticPosture], rate_hz: f64) -> Self {
        let tick = |t: f64| (t * rate_hz).round() as i64;
        StaticSpans {
            spans: postures
                .iter()
                .map(|p| (tick(p.t_start), tick(p.t_end)))
                .collect(),
            next: 0,
        }
    }

    /// Whether tick `k` lies in a posture; `k` must not decrease from call to call.
    fn contains(&mut self, k: i64) -> bool {
        while self.spans.get(self.next).is_some_and(|&(_, end)| end < k) {
            self.next += 1;
        }
        self.spans
            .get(self.next)
            .is_some_and(|&(start, _)| start <= k)
    }
}

pub fn run(args: Args) -> CliResult<()> {
    let settings = args.settings.load()?;
    let rate = settings.signal.rate_hz;
    let camera = settings.camera.pose_in_board;

    // Two passes over the file, neither holding the ticks (constant memory whatever the
    // length): the first finds the static postures and measures the skeletons, the second
    // writes a line per tick.
    let a = analyse(&args.recording, &settings)?;
    let estimator = args.model.estimator(&a, None)?;
    let postures = a.detection.postures;
    let sink: Box<dyn Write> = if args.output.as_os_str() == "-" {
        Box::new(std::io::stdout().lock())
    } else {
        Box::new(
            std::fs::File::create(&args.output)
                .map_err(|e| format!("{}: {e}", args.output.display()))?,
        )
    };
    let mut out = BufWriter::new(sink);
    let mut spans = StaticSpans::new(&postures, rate);
    let mut lines = 0u64;
    let mut written: std::io::Result<()> = Ok(());
    stream_recording(&args.recording, &settings.signal, camera, |tick| {
        let is_static = spans.contains(tick.k);
        let Some(pose) = &tick.pose else { return };
        if written.is_err() {
            return;
        }
        let com = estimator.centre_of_mass(pose);
        let line = CentreOfMassLine {
            t: round(tick.t, 6),
            com_m: [round(com.x, 6), round(com.y, 6), round(com.z, 6)],
            com_board_mm: [round(com.x * 1000.0, 3), round(com.y * 1000.0, 3)],
            cop_board_mm: tick.cop_mm.map(|c| [round(c[0], 3), round(c[1], 3)]),
            load_kg: tick.load_kg.map(|l| round(l, 3)),
            is_static,
            model: estimator.name,
            com_sd_mm: estimator
                .com_sd_mm(pose)
                .map(|sd| [round(sd[0], 3), round(sd[1], 3)]),
            inferred: pose.is_inferred(),
        };
        written = serde_json::to_writer(&mut out, &line)
            .map_err(std::io::Error::from)
            .and_then(|()| out.write_all(b"\n"));
        lines += 1;
    })?;
    written?;
    out.flush()?;
    tracing::info!(
        "{}: {} ticks written with {}",
        a.name,
        lines,
        estimator.label
    );
    if args.output.as_os_str() != "-" {
        eprintln!(
            "{}: {lines} ticks of CoM ({}) written to {} ({} static postures)",
            a.name,
            estimator.label,
            args.output.display(),
            postures.len()
        );
    }
    Ok(())
}

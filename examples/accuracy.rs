//! Issue 13's one table (docs/accuracy.md, "Results"): every method and each improvement on and
//! off (rows) at 12, 20 and 40 calibration postures for exact joints, Kinect-like joints and
//! the whole depth chain (columns), mean ± sd over held-out subjects, the paper's numbers
//! beside, the commit and the date in the caption.
//!
//! ```text
//! cargo run --release --example accuracy -- [--subjects A..B] [--chain-subjects A..B|none]
//!     [--postures N] [--chain-postures N] [--chain-validation-postures N]
//!     [--forest DIR] [--forest-cache DIR] [--tracked-cache DIR] [--per-subject]
//!     [--csv FILE] [--com-offset-max-mm MM] [--sway-cop-std-max-mm MM]
//!     [--cop-drift-max-mm MM]
//! ```
//!
//! - `--sway-cop-std-max-mm` / `--cop-drift-max-mm`: the detector's sway settings instead of
//!   their defaults (`static_posture.sway_cop_std_max_mm`, 0 for the paper's CoP test alone);
//!
//! - exact and Kinect-like joints (`--subjects`, default 3540..3549): per subject a calibration
//!   session (seed = subject) and a validation session (seed = subject + 100 000) of
//!   `--postures` (40) postures each; exact joints carry the board's, accelerometer's and
//!   sway's errors of the depth chain's sessions (`accuracy::chain::depth_chain_noise`),
//!   Kinect-like joints `NoiseConfig::kinect()`;
//! - the whole depth chain (`--chain-subjects`, default 3540..3543; `none` to skip): the chain's
//!   calibration session (seed 11, `--chain-postures` = 40) and validation session (seed 12,
//!   `--chain-validation-postures` = 15) of each subject rendered to depth and tracked by the
//!   built-in tracker (3–10 min per subject on one core), or read back from `--tracked-cache
//!   DIR` (the files `examples/tracker_chain.rs --tracked-cache` writes; a file from
//!   another build of the tracker or renderer is tracked again);
//! - a method at n postures identifies on the first n postures found in the calibration
//!   session (fewer if fewer were found: the appendix gives the counts).
//!
//! The forest: `--forest DIR`, else the shared one (`depth_tracker::forest::locate_shared_forest`).

use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

use depth_tracker::Forest;
use sesc::accuracy::{
    chain, subject_range, AccuracyTable, Joints, Sessions, SubjectScores, COUNTS, METHODS,
};
use sesc::settings::AnalysisSettings;
use sesc::simulate::NoiseConfig;

struct Options {
    subjects: Vec<u64>,
    chain_subjects: Vec<u64>,
    postures: usize,
    chain_postures: usize,
    chain_validation_postures: usize,
    forest: Option<PathBuf>,
    forest_cache: Option<PathBuf>,
    tracked_cache: Option<PathBuf>,
    per_subject: bool,
    csv: Option<PathBuf>,
    com_offset_max_mm: f64,
    /// Overrides of the detector's sway settings (tuning; the defaults otherwise).
    sway_cop_std_max_mm: Option<f64>,
    cop_drift_max_mm: Option<f64>,
}

fn parse(args: &[String]) -> Result<Options, String> {
    let mut o = Options {
        subjects: (3540..=3549).collect(),
        chain_subjects: (3540..=3543).collect(),
        postures: 40,
        chain_postures: 40,
        chain_validation_postures: 15,
        forest: None,
        forest_cache: None,
        tracked_cache: None,
        per_subject: false,
        csv: None,
        com_offset_max_mm: 10.0,
        sway_cop_std_max_mm: None,
        cop_drift_max_mm: None,
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{a}: a value expected"));
        let count = |v: &String| -> Result<usize, String> {
            v.parse::<usize>()
                .ok()
                .filter(|n| (1..=500).contains(n))
                .ok_or_else(|| format!("{a} {v}: expected a posture count 1–500"))
        };
        match a.as_str() {
            "--subjects" => o.subjects = subject_range(a, value()?)?,
            "--chain-subjects" => o.chain_subjects = subject_range(a, value()?)?,
            "--postures" => o.postures = count(value()?)?,
            "--chain-postures" => o.chain_postures = count(value()?)?,
            "--chain-validation-postures" => o.chain_validation_postures = count(value()?)?,
            "--forest" => o.forest = Some(value()?.into()),
            "--forest-cache" => o.forest_cache = Some(value()?.into()),
            "--tracked-cache" => o.tracked_cache = Some(value()?.into()),
            "--csv" => o.csv = Some(value()?.into()),
            "--per-subject" => o.per_subject = true,
            "--com-offset-max-mm" => {
                let v = value()?;
                o.com_offset_max_mm = v
                    .parse::<f64>()
                    .ok()
                    .filter(|x| *x > 0.0 && x.is_finite())
                    .ok_or_else(|| format!("{a} {v}: expected a number > 0"))?;
            }
            "--sway-cop-std-max-mm" | "--cop-drift-max-mm" => {
                let v = value()?;
                let x = v
                    .parse::<f64>()
                    .ok()
                    .filter(|x| *x >= 0.0 && x.is_finite())
                    .ok_or_else(|| format!("{a} {v}: expected a number ≥ 0"))?;
                if a == "--sway-cop-std-max-mm" {
                    o.sway_cop_std_max_mm = Some(x);
                } else {
                    o.cop_drift_max_mm = Some(x);
                }
            }
            other => return Err(format!("unknown argument {other}")),
        }
    }
    Ok(o)
}

/// `git describe`-like: the commit, `+dirty` if the worktree has changes.
fn commit() -> String {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(c) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            format!("{c}{}", if dirty { "+dirty" } else { "" })
        }
        None => "unknown commit".into(),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let o = match parse(&args) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("accuracy: {e}");
            std::process::exit(2);
        }
    };
    let started = std::time::Instant::now();
    let mut settings = AnalysisSettings::default();
    if let Some(x) = o.sway_cop_std_max_mm {
        settings.static_posture.sway_cop_std_max_mm = x;
    }
    if let Some(x) = o.cop_drift_max_mm {
        settings.static_posture.cop_drift_max_mm = x;
    }
    let mut table = AccuracyTable::default();
    for (joints, noise) in [
        (Joints::Exact, chain::depth_chain_noise()),
        (Joints::Kinect, NoiseConfig::kinect()),
    ] {
        for &subject in &o.subjects {
            match Sessions::simulated(subject, &noise, o.postures, &settings, o.com_offset_max_mm) {
                Ok(s) => table
                    .column_mut(joints)
                    .push(SubjectScores::of(subject, &s)),
                Err(e) => table.failures.push((joints, subject, e)),
            }
        }
        eprintln!(
            "{}: {} subjects, {:.0} s",
            joints.label(),
            o.subjects.len(),
            started.elapsed().as_secs_f64()
        );
    }

    let forest_cell: OnceLock<Result<Arc<Forest>, String>> = OnceLock::new();
    let forest = || -> Result<Arc<Forest>, String> {
        forest_cell
            .get_or_init(|| {
                let dir = o
                    .forest
                    .clone()
                    .or_else(depth_tracker::forest::locate_shared_forest)
                    .ok_or("no forest: give --forest DIR")?;
                match &o.forest_cache {
                    Some(c) => {
                        Forest::load_dir_cached(&dir, &depth_tracker::forest::TreeCache::new(c))
                    }
                    None => Forest::load_dir(&dir),
                }
                .map(Arc::new)
                .map_err(|e| format!("forest {}: {e}", dir.display()))
            })
            .clone()
    };
    for &subject in &o.chain_subjects {
        let t0 = std::time::Instant::now();
        let run = || -> Result<SubjectScores, String> {
            let [cal, val] = chain::sessions(
                subject,
                o.chain_postures,
                o.chain_validation_postures,
                &forest,
                o.tracked_cache.as_deref(),
            )?;
            let s = Sessions::of(
                (&cal.config, &cal.tracked),
                (&val.config, &val.tracked),
                &settings,
                o.com_offset_max_mm,
            )?;
            Ok(SubjectScores::of(subject, &s))
        };
        match run() {
            Ok(s) => {
                print_prediction(&s);
                table.depth_chain.push(s);
            }
            Err(e) => table.failures.push((Joints::DepthChain, subject, e)),
        }
        eprintln!(
            "depth chain, subject {subject}: {:.0} s",
            t0.elapsed().as_secs_f64()
        );
    }

    let date = humantime::format_rfc3339_seconds(std::time::SystemTime::now());
    let command = std::iter::once("cargo run --release --example accuracy --".to_string())
        .chain(args.iter().cloned())
        .collect::<Vec<_>>()
        .join(" ");
    let caption = format!(
        "`{command}`, commit {}, {date}, {:.0} s. Validation: the other session of each \
         subject ({} postures simulated; the chain's {}), never seen by the fit.",
        commit(),
        started.elapsed().as_secs_f64(),
        o.postures,
        o.chain_validation_postures
    );
    print!("{}", table.markdown(&caption, o.per_subject));
    if let Some(p) = &o.csv {
        if let Err(e) = std::fs::write(p, table.csv()) {
            eprintln!("accuracy: {}: {e}", p.display());
            std::process::exit(1);
        }
    }
}

/// The default's quality report against the chain's validation, per count (stderr): the
/// prediction is made for a validation of 40 postures (`identify::VALIDATION_POSTURES`), so
/// its range is checked with `--chain-validation-postures 40`.
fn print_prediction(s: &SubjectScores) {
    let Some(mi) = METHODS.iter().position(|m| m.is_default()) else {
        return;
    };
    for (ci, count) in COUNTS.iter().enumerate() {
        if let Some(Some(score)) = s.scores[ci].get(mi) {
            if let Some(ratio) = score.ratio {
                // leave-one-out, catalogue, posture misfit σ (mm), postures used
                let [loo, catalogue, sigma, used] = score.parts.unwrap_or([f64::NAN; 4]);
                eprintln!(
                    "depth chain, subject {}, {count} postures: measured {:.1} mm, predicted {:.1} \
                     mm (measured/predicted {ratio:.2}), inside the 90 % range: {}; \
                     leave-one-out {loo:.1} mm, catalogue {catalogue:.1} mm, σ {sigma:.1} mm, \
                     {used} postures",
                    s.subject,
                    score.total_mm,
                    score.total_mm / ratio,
                    score.in_range.map_or("–", |b| if b { "yes" } else { "no" })
                );
            }
        }
    }
}

//! The fit alone, re-run on tracked conditions (for tuning the fitter's rules without
//! rendering and labelling again): each seed's condition is rendered and tracked once, what
//! the fitter was given (the joint stage's estimates, the labelled points, the truth) is kept
//! in CACHE_DIR, and the fitter is then re-run on it with each variant named.
//!
//! ```text
//! cargo run --release -p sesc-depth-tracker --example fit_replay -- FOREST_DIR CACHE_DIR \
//!     --seeds A..B [--postures N] [--variants default,ik-bend,no-mid]
//! ```
//! Variants: `default` (the fitter's defaults), `ik-bend` (a missing elbow bent as last seen,
//! the fifth pass's rule), `no-mid` (no missing elbow or knee placed), `no-shoulder` (the
//! shoulders as measured), `no-swap` (no left/right swap test), `fifth` (the fifth pass's fit:
//! the sixth pass's two changes off), `arm-raw` (upper arm and forearm from the raw elbows,
//! not as shares of the straight arm: the fit before 2026-12-18);
//! `shoulder=M`, `radius=M`, `min-points=N`, `speed=MPS`, `hand-jumps=N` (0: the hands'
//! jump rule off), `hand-window=FRAMES`, `hand-speed=MPS`, `arm-share=S`: one setting changed.
//! `--hands`: instead of the tables, one line per measured frame and hand (the raw hand's
//! confidence, pixels, footprint, errors, distance from the elbow, step), for tuning the rule.
//! The cache is a plain little-endian file per seed and posture count, written by this
//! example alone (hand-written: nothing else reads it, and no format crate is needed).

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use depth_tracker::fit::FitConfig;
use depth_tracker::heldout::{
    capture_condition, draw_condition, replay_fit, summarise, Capture, CapturedFrame, EvalSettings,
    Family,
};
use depth_tracker::joints::{JointEstimate, LabelledPoint};
use depth_tracker::parts::BodyPart;
use depth_tracker::{Forest, Joint};

struct W(Vec<u8>);
impl W {
    fn f64(&mut self, x: f64) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn u32(&mut self, x: u32) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn u8(&mut self, x: u8) {
        self.0.push(x);
    }
}
struct R<'a>(&'a [u8], usize);
impl R<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let b: [u8; N] = self.0[self.1..self.1 + N]
            .try_into()
            .expect("cache truncated");
        self.1 += N;
        b
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
}

fn save(c: &Capture, path: &Path) {
    let mut w = W(Vec::new());
    for k in 0..3 {
        w.f64(c.up[k]);
    }
    w.u32(c.frames.len() as u32);
    for f in &c.frames {
        match &f.input {
            None => w.u8(0),
            Some(None) => w.u8(1),
            Some(Some((raw, pts))) => {
                w.u8(2);
                for j in raw {
                    match j {
                        None => w.u8(0),
                        Some(e) => {
                            w.u8(1);
                            for k in 0..3 {
                                w.f64(e.position_m[k]);
                            }
                            w.f64(e.confidence);
                        }
                    }
                }
                w.u32(pts.len() as u32);
                for p in pts {
                    for k in 0..3 {
                        w.0.extend_from_slice(&p.point_m[k].to_le_bytes());
                    }
                    w.u8(p.part as u8);
                }
            }
        }
        for j in &f.truth {
            for x in j {
                w.f64(*x);
            }
        }
        match f.measured {
            None => w.u8(255),
            Some((fam, h)) => {
                w.u8(Family::ALL.iter().position(|x| *x == fam).expect("family") as u8);
                w.u32(h as u32);
            }
        }
    }
    std::fs::File::create(path)
        .and_then(|mut f| f.write_all(&w.0))
        .expect("writing the cache");
}

fn load(path: &Path, seed: u64, postures: usize) -> Option<Capture> {
    let mut buf = Vec::new();
    std::fs::File::open(path).ok()?.read_to_end(&mut buf).ok()?;
    let mut r = R(&buf, 0);
    let up = [r.f64(), r.f64(), r.f64()];
    let n = r.u32() as usize;
    let mut frames = Vec::with_capacity(n);
    for _ in 0..n {
        let input = match r.u8() {
            0 => None,
            1 => Some(None),
            _ => {
                let raw: [Option<JointEstimate>; 15] = std::array::from_fn(|_| {
                    (r.u8() == 1).then(|| JointEstimate {
                        position_m: [r.f64(), r.f64(), r.f64()],
                        confidence: r.f64(),
                    })
                });
                let np = r.u32() as usize;
                let pts = (0..np)
                    .map(|_| LabelledPoint {
                        point_m: [r.f32(), r.f32(), r.f32()],
                        part: BodyPart::ALL[r.u8() as usize],
                    })
                    .collect();
                Some(Some((raw, pts)))
            }
        };
        let truth = std::array::from_fn(|_| [r.f64(), r.f64(), r.f64()]);
        let measured = match r.u8() {
            255 => None,
            f => Some((Family::ALL[f as usize], r.u32() as usize)),
        };
        frames.push(CapturedFrame {
            input,
            truth,
            measured,
        });
    }
    Some(Capture {
        condition: draw_condition(seed, postures),
        up,
        frames,
    })
}

fn variant(name: &str) -> FitConfig {
    let d = FitConfig::default();
    // `shoulder=M`, `radius=M`, `min-points=N`: one setting changed
    if let Some((k, v)) = name.split_once('=') {
        let x: f64 = v.parse().expect("a number after =");
        return match k {
            "shoulder" => FitConfig {
                shoulder_max_shift_m: Some(x),
                ..d
            },
            "radius" => FitConfig {
                arm_radius_m: x,
                ..d
            },
            "min-points" => FitConfig {
                elbow_min_points: x as usize,
                ..d
            },
            "speed" => FitConfig {
                max_speed_mps: x,
                ..d
            },
            "hand-jumps" => FitConfig {
                hand_jumps_max: x as u32,
                ..d
            },
            "hand-window" => FitConfig {
                hand_jump_window: x as u32,
                ..d
            },
            "hand-speed" => FitConfig {
                hand_jump_speed_mps: x,
                ..d
            },
            "arm-share" => FitConfig {
                upper_arm_share_of_arm: Some(x),
                ..d
            },
            other => panic!("unknown setting {other:?}"),
        };
    }
    match name {
        "default" => d,
        "ik-bend" => FitConfig {
            elbow_from_points: false,
            ..d
        },
        "no-mid" => FitConfig {
            predict_missing_mid: false,
            ..d
        },
        "no-shoulder" => FitConfig {
            shoulder_max_shift_m: None,
            ..d
        },
        "no-swap" => FitConfig {
            swap_test: false,
            ..d
        },
        "fifth" => FitConfig {
            shoulder_max_shift_m: None,
            elbow_from_points: false,
            ..d
        },
        "arm-raw" => FitConfig {
            upper_arm_share_of_arm: None,
            arm_conflict_drops_hand: false,
            ..d
        },
        "shares-only" => FitConfig {
            arm_conflict_drops_hand: false,
            ..d
        },
        "raw-drop-hand" => FitConfig {
            upper_arm_share_of_arm: None,
            ..d
        },
        other => panic!(
            "unknown variant {other:?} (default, ik-bend, no-mid, no-shoulder, no-swap, fifth, \
             arm-raw, shares-only, raw-drop-hand)"
        ),
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut pos: Vec<PathBuf> = Vec::new();
    let mut seeds: Vec<u64> = Vec::new();
    let mut postures = 4;
    let mut variants = vec!["default".to_string(), "ik-bend".to_string()];
    let mut hands = false;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seeds" => {
                let s = args.next().expect("--seeds A..B");
                let (a, b) = s.split_once("..").expect("--seeds A..B");
                seeds = (a.parse().expect("seed")..b.parse().expect("seed")).collect();
            }
            "--postures" => postures = args.next().expect("N").parse().expect("N"),
            "--hands" => hands = true,
            "--variants" => {
                variants = args
                    .next()
                    .expect("--variants a,b")
                    .split(',')
                    .map(String::from)
                    .collect()
            }
            _ => pos.push(PathBuf::from(a)),
        }
    }
    let [forest_dir, cache_dir] = &pos[..] else {
        panic!(
            "usage: fit_replay FOREST_DIR CACHE_DIR --seeds A..B [--postures N] [--variants ..]"
        );
    };
    std::fs::create_dir_all(cache_dir).expect("cache dir");
    let settings = EvalSettings::default();
    let mut forest: Option<Arc<Forest>> = None;
    let mut captures = Vec::new();
    for &seed in &seeds {
        let path = cache_dir.join(format!("seed{seed}-p{postures}.bin"));
        let cap = match load(&path, seed, postures) {
            Some(c) => c,
            None => {
                let f = forest.get_or_insert_with(|| {
                    Arc::new(
                        Forest::load_dir_cached(
                            forest_dir,
                            &depth_tracker::forest::TreeCache::new(cache_dir),
                        )
                        .expect("forest"),
                    )
                });
                let c = capture_condition(f, &draw_condition(seed, postures), &settings);
                save(&c, &path);
                eprintln!("captured seed {seed}");
                c
            }
        };
        captures.push(cap);
    }
    let names: Vec<&str> = Joint::CANONICAL.iter().map(|j| j.name()).collect();
    if hands {
        for v in &variants {
            for c in &captures {
                hand_lines(c, &variant(v), v);
            }
        }
        return;
    }
    for v in &variants {
        let cfg = variant(v);
        let t0 = std::time::Instant::now();
        let mut rows = Vec::new();
        let mut max_jump: f64 = 0.0;
        for c in &captures {
            let (r, j) = replay_fit(c, &cfg);
            rows.extend(r);
            max_jump = max_jump.max(j);
        }
        let fit_s = t0.elapsed().as_secs_f64();
        let all = summarise(rows.iter().map(|r| &r.1), std::iter::empty());
        println!(
            "\n== {v}: {} frames, full {:.1} % (or hands absent {:.1} %), mean rms {:.1} mm, worst p95 {:.0} mm ({}), max hold jump {:.0} mm; fit {:.2} ms/frame",
            all.frames,
            all.full_share * 100.0,
            all.full_or_hands_share * 100.0,
            all.mean_rms_m * 1e3,
            all.worst_p95_m * 1e3,
            names[all.worst_p95_joint],
            max_jump * 1e3,
            fit_s * 1e3 / captures.iter().map(|c| c.frames.len()).sum::<usize>() as f64
        );
        for fam in Family::ALL {
            let s = summarise(
                rows.iter().filter(|r| r.0 == fam).map(|r| &r.1),
                std::iter::empty(),
            );
            if s.frames > 0 {
                println!(
                    "  {:<12} full {:5.1} %  mean {:4.0}  worst p95 {:4.0} ({})",
                    fam.name(),
                    s.full_share * 100.0,
                    s.mean_rms_m * 1e3,
                    s.worst_p95_m * 1e3,
                    names[s.worst_p95_joint]
                );
            }
        }
        let mut missing = [0usize; 15];
        for r in rows.iter().filter(|r| r.1.iter().any(Option::is_none)) {
            for (m, e) in missing.iter_mut().zip(&r.1) {
                *m += usize::from(e.is_none());
            }
        }
        println!("  frames without a full skeleton, joints missing: {missing:?}");
        // per joint: fitted rms / p95 / given %, raw rms; and on the frames with a raw
        // estimate, fitted against raw (does the fit move a given joint away?)
        for (j, name) in names.iter().enumerate() {
            let mut fit: Vec<f64> = rows.iter().filter_map(|r| r.1[j]).collect();
            let raw: Vec<f64> = rows.iter().filter_map(|r| r.2[j]).collect();
            let both: Vec<(f64, f64)> = rows
                .iter()
                .filter_map(|r| Some((r.1[j]?, r.2[j]?)))
                .collect();
            let rms = |v: &mut dyn Iterator<Item = f64>| {
                let (s, n) = v.fold((0.0, 0usize), |(s, n), e| (s + e * e, n + 1));
                (s / n.max(1) as f64).sqrt() * 1e3
            };
            fit.sort_by(f64::total_cmp);
            let p95 = fit
                .get(((fit.len() as f64 * 0.95).ceil() as usize).clamp(1, fit.len().max(1)) - 1)
                .copied()
                .unwrap_or(f64::NAN);
            println!(
                "  {name:<15} fit {:5.0} / p95 {:4.0} ({:5.1} % given)  raw {:5.0} ({:5.1} %)  same frames fit {:5.0} raw {:5.0}  fit-only frames {:5.0}",
                rms(&mut fit.iter().copied()),
                p95 * 1e3,
                100.0 * fit.len() as f64 / rows.len() as f64,
                rms(&mut raw.iter().copied()),
                100.0 * raw.len() as f64 / rows.len() as f64,
                rms(&mut both.iter().map(|b| b.0)),
                rms(&mut both.iter().map(|b| b.1)),
                rms(&mut rows.iter().filter(|r| r.2[j].is_none()).filter_map(|r| r.1[j])),
            );
        }
    }
}

/// `--hands`: one line per measured frame and hand (tuning the hands' evidence rule): the
/// raw hand's confidence, its hand-labelled pixels and their footprint (cm², z²/(fx·fy) with
/// the Burrus focal lengths), its error and the fitted one (mm), its distance from the fitted
/// elbow in forearm lengths, and its step from the last output hand (mm).
fn hand_lines(c: &Capture, cfg: &FitConfig, name: &str) {
    let i = depth_tracker::Intrinsics::BURRUS_DEPTH;
    let mut fitter = depth_tracker::fit::SkeletonFitter::new(FitConfig {
        up: c.up,
        ..cfg.clone()
    });
    let mut last: [Option<[f64; 3]>; 15] = [None; 15];
    let d = |a: [f64; 3], b: [f64; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    for (n, f) in c.frames.iter().enumerate() {
        let t = n as f64 / 30.0;
        let (sk, raw, pts) = match &f.input {
            None => continue,
            Some(None) => (fitter.update_joints(&[None; 15], t), [None; 15], &[][..]),
            Some(Some((raw, points))) => {
                let rj = depth_tracker::joints::RawJoints {
                    joints: *raw,
                    parts: [None; depth_tracker::parts::PART_COUNT],
                };
                (fitter.update_with_points(&rj, points, t), *raw, &points[..])
            }
        };
        if let Some((fam, _)) = f.measured {
            let forearm = fitter.bone_lengths()[4].unwrap_or(f64::NAN);
            for (h, e, part, side) in [
                (Joint::LeftHand, Joint::LeftElbow, BodyPart::LeftHand, "L"),
                (
                    Joint::RightHand,
                    Joint::RightElbow,
                    BodyPart::RightHand,
                    "R",
                ),
            ] {
                let (h, e) = (h as usize, e as usize);
                let sel: Vec<&LabelledPoint> = pts.iter().filter(|p| p.part == part).collect();
                let area: f64 = sel
                    .iter()
                    .map(|p| (p.point_m[2] as f64).powi(2) / (i.fx * i.fy))
                    .sum();
                let r = raw[h];
                println!(
                    "hand {name} seed {} frame {n} {} {side} conf {:.2} px {} area {:.1} raw {:.0} fit {:.0} elbow {:.2} step {:.0}",
                    c.condition.seed,
                    fam.name(),
                    r.map_or(-1.0, |r| r.confidence),
                    sel.len(),
                    area * 1e4,
                    r.map_or(f64::NAN, |r| d(r.position_m, f.truth[h]) * 1e3),
                    sk.joints[h].map_or(f64::NAN, |p| d(p, f.truth[h]) * 1e3),
                    match (r, sk.joints[e]) {
                        (Some(r), Some(el)) => d(r.position_m, el) / forearm,
                        _ => f64::NAN,
                    },
                    match (r, last[h]) {
                        (Some(r), Some(l)) => d(r.position_m, l) * 1e3,
                        _ => f64::NAN,
                    },
                );
            }
        }
        last = sk.joints;
    }
}

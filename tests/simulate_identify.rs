//! The simulator as a test bench: a plain least-squares SESC identification on its sessions
//! recovers its truth exactly without noise, and with realistic noise the subject-specific SESC
//! beats the literature (anthropometric-table) model, as in the paper's Table 2.

// Index loops read best in this numeric test code.
#![allow(clippy::needless_range_loop)]

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use sesc::recording::{CameraPose, Joint, Record};
use sesc::simulate::*;

type V = Vector3<f64>;

/// One posture as measured: the mean CoP and the mean joints (board frame) over its hold.
struct Measured {
    cop: [f64; 2],
    joints: [V; 15],
}

fn to_board(pose: &CameraPose, p: [f64; 3]) -> V {
    V::from(pose.camera_to_board(p))
}

/// Means over the middle of every hold (0.5 s margins), from the records alone.
fn measure(s: &SimulatedSession) -> Vec<Measured> {
    let pose = s.header.camera.pose_in_board.unwrap();
    let [sx, sy] = s.header.board.sensor_spacing_mm;
    let (sx, sy) = (sx / 1000.0, sy / 1000.0);
    let mut out = Vec::new();
    for p in &s.truth.postures {
        let (a, b) = (p.t_start + 0.5, p.t_end - 0.5);
        let mut cop = [0.0; 2];
        let mut n_cop = 0.0;
        let mut sum = [V::zeros(); 15];
        let mut n = [0.0; 15];
        for r in &s.records {
            if r.t() < a || r.t() > b {
                continue;
            }
            match r {
                Record::Board(bs) => {
                    let [tr, br, tl, bl] = bs.kg;
                    let f = tr + br + tl + bl;
                    cop[0] += sx / 2.0 * ((tr + br) - (tl + bl)) / f;
                    cop[1] += sy / 2.0 * ((tl + tr) - (bl + br)) / f;
                    n_cop += 1.0;
                }
                Record::Skeleton(k) => {
                    for (i, j) in Joint::CANONICAL.iter().enumerate() {
                        if let Some(q) = k.joint(*j) {
                            sum[i] += to_board(&pose, q);
                            n[i] += 1.0;
                        }
                    }
                }
                _ => {}
            }
        }
        let joints: [V; 15] = std::array::from_fn(|i| sum[i] / n[i]);
        out.push(Measured {
            cop: [cop[0] / n_cop, cop[1] / n_cop],
            joints,
        });
    }
    out
}

const LS: usize = 3;
const LE: usize = 4;
const LH: usize = 5;
const RS: usize = 6;
const RE: usize = 7;
const RH: usize = 8;
const LHIP: usize = 9;
const LK: usize = 10;
const LF: usize = 11;
const RHIP: usize = 12;
const RK: usize = 13;
const RF: usize = 14;

fn frame(j: &[V; 15]) -> (V, Matrix3<f64>) {
    let d1 = (j[LHIP] + j[RHIP]) / 2.0;
    let x = ((j[RS] - j[LS]) + (j[RHIP] - j[LHIP])).normalize();
    let up = (j[LS] + j[RS]) / 2.0 - d1;
    let z = (up - x * x.dot(&up)).normalize();
    (d1, Matrix3::from_columns(&[x, z.cross(&x), z]))
}

/// The 3 × 7 regressor: C = d1 + W·R.
fn regressor(j: &[V; 15]) -> (V, [V; 7]) {
    let (d1, a1) = frame(j);
    let u = |a: usize, b: usize| (j[b] - j[a]).normalize();
    (
        d1,
        [
            a1.column(0).into_owned(),
            a1.column(1).into_owned(),
            a1.column(2).into_owned(),
            u(LS, LE) + u(RS, RE),
            u(LE, LH) + u(RE, RH),
            u(LHIP, LK) + u(RHIP, RK),
            u(LK, LF) + u(RK, RF),
        ],
    )
}

fn com(r: &[f64; 7], j: &[V; 15]) -> V {
    let (d1, w) = regressor(j);
    (0..7).fold(d1, |c, k| c + w[k] * r[k])
}

fn identify(ms: &[Measured]) -> [f64; 7] {
    let mut d = DMatrix::zeros(2 * ms.len(), 7);
    let mut y = DVector::zeros(2 * ms.len());
    for (i, m) in ms.iter().enumerate() {
        let (d1, w) = regressor(&m.joints);
        for k in 0..7 {
            d[(2 * i, k)] = w[k].x;
            d[(2 * i + 1, k)] = w[k].y;
        }
        y[2 * i] = m.cop[0] - d1.x;
        y[2 * i + 1] = m.cop[1] - d1.y;
    }
    let r = d.svd(true, true).solve(&y, 1e-12).unwrap();
    std::array::from_fn(|k| r[k])
}

/// The literature model: Winter's fractions with segment lengths measured on the skeleton of the
/// standing posture, the trunk's CoM on the hip → shoulder line.
fn literature(m: &Measured) -> [f64; 7] {
    let j = &m.joints;
    let (d1, a1) = frame(j);
    let len = |a: usize, b: usize, c: usize, e: usize| {
        ((j[b] - j[a]).norm() + (j[e] - j[c]).norm()) / 2.0
    };
    let ua = len(LS, LE, RS, RE);
    let fa = len(LE, LH, RE, RH);
    let th = len(LHIP, LK, RHIP, RK);
    let sh = len(LK, LF, RK, RF);
    let local = |p: V| a1.transpose() * (p - d1);
    let s = local(j[LS]) + local(j[RS]);
    let h = local(j[LHIP]) + local(j[RHIP]);
    let trunk_com = s / 2.0 * 0.66;
    let r1 = trunk_com * 0.578 + s * (0.028 + 0.022) + h * (0.100 + 0.061);
    [
        r1.x,
        r1.y,
        r1.z,
        0.028 * 0.436 * ua + 0.022 * ua,
        0.022 * 0.682 * fa,
        0.100 * 0.433 * th + 0.061 * th,
        0.061 * 0.606 * sh,
    ]
}

/// RMS ground distance between the model's CoM and the measured CoP, millimetres.
fn rmse_mm(r: &[f64; 7], ms: &[Measured]) -> f64 {
    let s: f64 = ms
        .iter()
        .map(|m| {
            let c = com(r, &m.joints);
            (c.x - m.cop[0]).powi(2) + (c.y - m.cop[1]).powi(2)
        })
        .sum();
    1000.0 * (s / ms.len() as f64).sqrt()
}

#[test]
fn noise_free_identification_recovers_the_true_parameters() {
    let mut c = SimulationConfig::new(11);
    c.noise = NoiseConfig::none();
    let s = simulate(&c).unwrap();
    let r = identify(&measure(&s));
    let truth = s.truth.reduced_parameters_m;
    for k in 0..7 {
        assert!(
            (r[k] - truth[k]).abs() < 1e-6,
            "parameter {k}: {} vs {}",
            r[k],
            truth[k]
        );
    }
}

#[test]
fn realistic_noise_sesc_beats_the_literature_model() {
    let cal = simulate(&SimulationConfig::new(1)).unwrap();
    let mut vc = SimulationConfig::new(2);
    vc.subject_seed = 1;
    let val = simulate(&vc).unwrap();
    let mc = measure(&cal);
    let mv = measure(&val);
    let r = identify(&mc);
    let lit = literature(&mc[0]);
    let truth = cal.truth.reduced_parameters_m;
    let e_sesc = rmse_mm(&r, &mv);
    let e_lit = rmse_mm(&lit, &mv);
    let e_true = rmse_mm(&truth, &mv);
    println!("truth {truth:?}\nsesc  {r:?}\nlit   {lit:?}");
    println!("validation rmse: sesc {e_sesc:.1} mm, literature {e_lit:.1} mm, true parameters on tracked joints {e_true:.1} mm");
    // The tracker's errors are real: even the true parameters do badly on the tracked joints,
    // the identified SESC absorbs much of it, and the literature model cannot.
    assert!(
        e_true > 20.0,
        "true parameters on tracked joints: {e_true:.1} mm"
    );
    assert!(e_sesc < 30.0, "sesc: {e_sesc:.1} mm");
    assert!(
        e_lit > 2.0 * e_sesc,
        "literature {e_lit:.1} mm vs sesc {e_sesc:.1} mm"
    );
}

/// The error budget of each source alone, for tuning the realistic sizes (run with
/// `--features diagnostics -- --nocapture`, in release).
#[cfg(feature = "diagnostics")]
#[test]
fn error_budget() {
    let full = NoiseConfig::realistic();
    let mut cases: Vec<(&str, NoiseConfig)> =
        vec![("none", NoiseConfig::none()), ("realistic", full.clone())];
    let only = |f: &dyn Fn(&mut NoiseConfig, &NoiseConfig)| {
        let mut n = NoiseConfig::none();
        f(&mut n, &full);
        n
    };
    cases.push((
        "segment",
        only(&|n, f| n.segment_bias = f.segment_bias.clone()),
    ));
    cases.push((
        "surface",
        only(&|n, f| n.surface_bias = f.surface_bias.clone()),
    ));
    cases.push((
        "posture",
        only(&|n, f| n.posture_error = f.posture_error.clone()),
    ));
    cases.push(("frame", only(&|n, f| n.frame_noise = f.frame_noise.clone())));
    cases.push((
        "sway+board",
        only(&|n, f| {
            n.sway = f.sway.clone();
            n.board_noise = f.board_noise.clone();
            n.board_offset = f.board_offset.clone();
        }),
    ));
    for subj in [1u64, 3, 5] {
        for (name, noise) in &cases {
            let mut cc = SimulationConfig::new(subj * 10 + 1);
            cc.subject_seed = subj;
            cc.noise = noise.clone();
            let mut vc = cc.clone();
            vc.seed = subj * 10 + 2;
            let mc = measure(&simulate(&cc).unwrap());
            let mv = measure(&simulate(&vc).unwrap());
            let r = identify(&mc);
            let lit = literature(&mc[0]);
            println!(
                "subject {subj} {name:>11}: sesc {:6.1} mm  literature {:6.1} mm",
                rmse_mm(&r, &mv),
                rmse_mm(&lit, &mv)
            );
        }
    }
}

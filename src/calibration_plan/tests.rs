use super::*;
use crate::body::{Limb, ModelKind};
use crate::identify::EstimationMethod;
use nalgebra::Vector3;

/// Reduced parameters and the board offset of a made-up subject.
const TRUTH: [f64; 9] = [
    0.004, 0.012, 0.23, 0.011, 0.0038, 0.045, 0.015, 0.003, -0.002,
];

fn model() -> SescModel {
    SescModel::new(ModelKind::Reduced, true)
}

/// A prior as map-robust builds it, centred on a literature SESC 20 % off the truth.
fn options() -> EstimationOptions {
    let t = TRUTH.map(|v| 1.2 * v);
    let per_side = [
        t[0], t[1], t[2], t[3], t[3], t[4], t[4], t[5], t[5], t[6], t[6],
    ];
    EstimationMethod::MapRobust.options(&model(), Some(&per_side))
}

/// Postures a person holds (the simulator's, subject 3, no tracker error), their CoP the true
/// SESC CoM plus a few mm of misfit; with `arms_still` the arms hang straight in every one.
fn postures(rounds: usize, arms_still: bool) -> Vec<StaticPosture> {
    let m = model();
    crate::simulate::posture_catalogue(3, 11, rounds)
        .unwrap()
        .into_iter()
        .enumerate()
        .map(|(i, (_, mut pose))| {
            if arms_still {
                for l in [
                    Limb::UpperArmLeft,
                    Limb::UpperArmRight,
                    Limb::ForearmLeft,
                    Limb::ForearmRight,
                ] {
                    pose.limb_directions[l.index()] = Vector3::new(0.0, 0.0, -1.0);
                }
            }
            let com = m.centre_of_mass(&pose, &TRUTH);
            let a = i as f64;
            StaticPosture {
                index: i,
                t_start: 6.0 * a,
                t_end: 6.0 * a + 3.0,
                ticks: 45,
                mean_cop_mm: [
                    com.x * 1000.0 + 4.0 * (1.7 * a).sin(),
                    com.y * 1000.0 + 4.0 * (0.9 * a).cos(),
                ],
                mean_load_kg: 70.0,
                mean_pose: pose,
            }
        })
        .collect()
}

fn online() -> OnlineCalibration {
    OnlineCalibration::new(model(), options(), IdentificationSettings::default(), None).unwrap()
}

#[test]
fn the_online_estimate_equals_the_batch_fit_after_every_posture() {
    let mut p = postures(2, false);
    p[9].mean_cop_mm[0] += 60.0; // a posture not held: the Huber weights play it down
    let mut on = online();
    let settings = IdentificationSettings {
        min_postures: 1,
        ..IdentificationSettings::default()
    };
    let mut compared = 0;
    for (n, q) in p.iter().enumerate() {
        on.push(q.clone());
        let Ok(batch) = identify_with(&p[..=n], model(), &settings, None, &options()) else {
            assert!(n + 1 < 5, "the batch fit refused {} postures", n + 1);
            continue;
        };
        let x = on.estimate_m().unwrap();
        for (j, (a, b)) in x.iter().zip(&batch.parameters_m).enumerate() {
            assert!(
                (a - b).abs() < 1e-9,
                "{} postures, parameter {j}: {a} vs {b}",
                n + 1
            );
        }
        let ratios = on.sd_ratio_to_prior().unwrap();
        for (r, pr) in ratios.iter().zip(&batch.report.parameters) {
            let want = pr.sd_ratio_to_prior.unwrap();
            assert!((r - want).abs() < 1e-9, "{}: {r} vs {want}", pr.name);
        }
        compared += 1;
    }
    assert_eq!(compared, p.len() - 4);
    assert!(
        on.identification()
            .unwrap()
            .report
            .estimation
            .posture_weights[9]
            < 0.5
    );
}

#[test]
fn before_any_posture_the_estimate_is_the_prior() {
    let on = online();
    let x = on.estimate_m().unwrap();
    for (a, b) in x.iter().zip(&options().prior.unwrap().mean_m) {
        assert!((a - b).abs() < 1e-12);
    }
    assert!(on
        .sd_ratio_to_prior()
        .unwrap()
        .iter()
        .all(|r| (r - 1.0).abs() < 1e-12));
    assert!(on.complete(&StopRule::default()).is_err());
}

#[test]
fn with_the_arms_never_raised_an_arm_posture_is_suggested() {
    let mut on = online();
    on.extend(postures(1, true));
    let s = on.suggest(&StopRule::default()).unwrap();
    // the prompt's postures move the upper arms away from hanging straight down
    let raised = prompt_poses()[s.prompt]
        .iter()
        .map(|q| {
            let u = q.direction(Limb::UpperArmLeft) + q.direction(Limb::UpperArmRight);
            1.0 + 0.5 * u.z
        })
        .sum::<f64>()
        / DRAWS_PER_PROMPT as f64;
    assert!(
        raised > 0.2,
        "suggested {} ({}): arms raised {raised:.2}",
        PROMPTS[s.prompt].key,
        s.words()
    );
    assert!(s.words().contains("arm"), "{}", s.words());
    // it brings the arms' sd ratios lower than a prompt that leaves the arms down
    let s2 = on.sigma_m().powi(2);
    let worst_arm_ratio = |key: &str| {
        let i = PROMPTS.iter().position(|p| p.key == key).unwrap();
        let after = on.information() + expected_information(&model(), i).unwrap() / s2;
        let cov = after.cholesky().unwrap().inverse();
        [3, 4]
            .map(|j| cov[(j, j)].sqrt() / on.prior().sd_m[j])
            .into_iter()
            .fold(0.0, f64::max)
    };
    let chosen = worst_arm_ratio(PROMPTS[s.prompt].key);
    assert!(chosen < worst_arm_ratio("lean-back"), "{chosen}");
    assert!(chosen < 0.98, "{chosen}");
    // the same prompt is not asked twice in a row
    let next = on.suggest(&StopRule::default()).unwrap();
    assert_ne!(next.prompt, s.prompt);
    assert!(next.log_det_gain > 0.0);
}

#[test]
fn the_stop_rule_fires_on_a_good_calibration_and_not_on_a_weak_one() {
    let rule = StopRule::default();
    let mut good = online();
    good.extend(postures(2, false));
    assert_eq!(good.complete(&rule), Ok(()));
    let mut weak = online();
    weak.extend(postures(2, true));
    let why = weak.complete(&rule).unwrap_err();
    assert!(why.contains("upper arms"), "{why}");
    assert!(why.contains("forearms"), "{why}");
    // too few postures: not complete, whatever they are
    let mut few = online();
    few.extend(postures(2, false).into_iter().take(8));
    assert!(few
        .complete(&rule)
        .unwrap_err()
        .contains("8 of at least 11"));
}

#[test]
fn without_a_prior_there_is_no_online_calibration() {
    let e = OnlineCalibration::new(
        model(),
        EstimationOptions::default(),
        IdentificationSettings::default(),
        None,
    )
    .unwrap_err();
    assert_eq!(e, OnlineError::NoPrior);
    let mut opts = options();
    opts.prior.as_mut().unwrap().mean_m.pop();
    assert!(matches!(
        OnlineCalibration::new(model(), opts, IdentificationSettings::default(), None),
        Err(OnlineError::PriorSize { needed: 9, .. })
    ));
}

#[test]
fn every_prompt_has_postures_and_sided_prompts_go_the_side_they_say() {
    let poses = prompt_poses();
    assert_eq!(poses.len(), PROMPTS.len());
    for (p, v) in PROMPTS.iter().zip(poses) {
        assert_eq!(v.len(), DRAWS_PER_PROMPT, "{}", p.key);
    }
    // the torso's up axis tilts to the subject's left (board −x) when leaning left
    let tilt = |key: &str| {
        let i = PROMPTS.iter().position(|p| p.key == key).unwrap();
        poses[i].iter().map(|q| q.torso_frame[(0, 2)]).sum::<f64>() / DRAWS_PER_PROMPT as f64
    };
    assert!(tilt("lean-left") < -0.1, "{}", tilt("lean-left"));
    assert!(tilt("lean-right") > 0.1, "{}", tilt("lean-right"));
}

#[test]
fn the_catalogue_asks_for_every_prompt_but_standing_once_a_round() {
    let mut seen = Vec::new();
    let mut last = None;
    for _ in 0..CATALOGUE_ORDER.len() {
        let next = next_in_catalogue(last);
        seen.push(next);
        last = Some(next);
    }
    seen.sort_unstable();
    assert_eq!(seen, (1..PROMPTS.len()).collect::<Vec<_>>());
    // then the round starts again; a prompt outside the order (standing) starts it too
    assert_eq!(next_in_catalogue(last), CATALOGUE_ORDER[0]);
    assert_eq!(next_in_catalogue(Some(0)), CATALOGUE_ORDER[0]);
}

#[test]
fn the_catalogue_policy_keeps_its_order_unless_a_segment_never_moved_after_a_round() {
    let rule = StopRule::default();
    let mut good = online();
    good.extend(postures(2, false));
    assert!(good.postures().len() > CATALOGUE_ORDER.len());
    let s = good
        .next_prompt(PromptPolicy::Catalogue, &rule, Some(CATALOGUE_ORDER[3]))
        .unwrap();
    assert_eq!(s.prompt, CATALOGUE_ORDER[4]);
    assert!(s.log_det_gain > 0.0);
    // the arms never raised in two rounds: the prompt that moves them, not the order's next
    let mut weak = online();
    weak.extend(postures(2, true));
    let s = weak
        .next_prompt(PromptPolicy::Catalogue, &rule, Some(CATALOGUE_ORDER[6]))
        .unwrap();
    assert_ne!(s.prompt, CATALOGUE_ORDER[7]);
    assert_eq!(
        Some(s.clone()),
        weak.best_prompt(&rule, Some(CATALOGUE_ORDER[6]))
    );
    assert!(s.words().contains("arm"), "{}", s.words());
    // the informative policy is best_prompt itself
    assert_eq!(
        good.next_prompt(PromptPolicy::Informative, &rule, None),
        good.best_prompt(&rule, None)
    );
}

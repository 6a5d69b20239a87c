use super::*;

const SPACING: [f64; 2] = [433.0, 238.0];

fn setup(kind: Kind, trial_s: f64) -> Setup {
    Setup {
        kind,
        options: Options {
            trial_s: Some(trial_s),
            settle_s: Some(2.0),
        },
        subject: "s1".into(),
        height_m: Some(1.75),
        sensor_spacing_mm: SPACING,
        min_load_kg: 20.0,
    }
}

/// Drives `a` from `t0` for `seconds`: board samples at 100 Hz, ticks at 15 Hz, the CoP and CoM
/// from `signal(t, cue)` (mm), the cue being the last prompt's.
fn drive(
    a: &mut Assessment,
    t0: f64,
    seconds: f64,
    cue: &mut Cue,
    signal: &dyn Fn(f64, Cue) -> [f64; 2],
    events: &mut Vec<Event>,
) -> f64 {
    let mut t = t0;
    let end = t0 + seconds;
    let mut next_tick = (t0 * 15.0).ceil() / 15.0;
    while t < end {
        let p = signal(t, *cue);
        let right = 0.5 + p[0] / SPACING[0];
        let front = 0.5 + p[1] / SPACING[1];
        let m = 70.0;
        a.on_load(LoadSample {
            t_s: t,
            kg: [
                m * right * front,
                m * right * (1.0 - front),
                m * (1.0 - right) * front,
                m * (1.0 - right) * (1.0 - front),
            ],
        });
        if t >= next_tick {
            let n = events.len();
            a.on_tick(
                TickSample {
                    t_s: next_tick,
                    com_mm: Some(signal(next_tick, *cue)),
                    feet_m: [Some([-0.1, -0.03]), Some([0.1, -0.03])],
                },
                events,
            );
            for e in &events[n..] {
                if let Event::Prompt {
                    cue: c,
                    audience: Audience::Subject,
                    ..
                } = e
                {
                    *cue = *c;
                }
            }
            next_tick += 1.0 / 15.0;
        }
        t += 0.01;
    }
    end
}

fn sway(t: f64, cue: Cue) -> [f64; 2] {
    let scale = match cue {
        Cue::Stand {
            eyes: Eyes::Closed,
            surface,
        } => {
            if surface == Surface::Foam {
                4.0
            } else {
                2.0
            }
        }
        Cue::Stand {
            surface: Surface::Foam,
            ..
        } => 2.0,
        _ => 1.0,
    };
    let w = 2.0 * std::f64::consts::PI * 0.4;
    [
        3.0 * scale * (w * t).sin(),
        5.0 * scale * (w * t * 0.7).cos(),
    ]
}

fn result(events: &[Event]) -> &AssessmentResult {
    events
        .iter()
        .find_map(|e| match e {
            Event::Finished(r) => Some(r.as_ref()),
            _ => None,
        })
        .expect("finished")
}

#[test]
fn quiet_standing_runs_eyes_open_then_closed_and_gives_the_romberg_quotients() {
    let mut events = Vec::new();
    let mut a = Assessment::start(setup(Kind::QuietStanding, 12.0), 10.0, &mut events).unwrap();
    assert_eq!(a.phase(), Phase::Settling);
    let mut cue = Cue::Rest;
    drive(&mut a, 10.0, 40.0, &mut cue, &sway, &mut events);
    assert_eq!(a.phase(), Phase::Finished);
    let r = result(&events);
    assert_eq!(r.trials.len(), 2);
    assert_eq!(r.trials[0].key, "eo_firm");
    assert!(
        (r.trials[0].t_from_s - 12.0).abs() < 0.07,
        "{:?}",
        r.trials[0]
    );
    assert!((r.trials[0].t_to_s - r.trials[0].t_from_s - 12.0).abs() < 0.07);
    // eyes closed doubles the sway: every spread and speed quotient is 2, the area's 4
    for signal in ["cop", "com"] {
        for m in ["rms_ML", "rms_AP", "mean_velocity_ML_AND_AP"] {
            let q = r
                .measures
                .get(&format!("romberg.firm.{signal}.{m}"))
                .unwrap();
            assert!((q - 2.0).abs() < 0.1, "{signal} {m}: {q}");
        }
        let q = r
            .measures
            .get(&format!(
                "romberg.firm.{signal}.confidence_ellipse_area_ML_AND_AP"
            ))
            .unwrap();
        assert!((q - 4.0).abs() < 0.4, "{signal} area: {q}");
    }
    // the subject was told to close their eyes, in words
    assert!(events
        .iter()
        .any(|e| matches!(e, Event::Prompt { text, .. } if text.contains("close your eyes"))));
}

#[test]
fn mctsib_waits_for_each_confirmation() {
    let mut events = Vec::new();
    let mut a = Assessment::start(setup(Kind::Mctsib, 5.0), 0.0, &mut events).unwrap();
    assert_eq!(a.phase(), Phase::AwaitingConfirm);
    assert!(events.iter().any(|e| matches!(
        e,
        Event::Prompt {
            audience: Audience::Therapist,
            ..
        }
    )));
    let mut cue = Cue::Rest;
    // nothing happens without a confirmation
    let mut t = drive(&mut a, 0.0, 5.0, &mut cue, &sway, &mut events);
    assert_eq!(a.phase(), Phase::AwaitingConfirm);
    for i in 0..4 {
        a.confirm(t, &mut events).unwrap();
        let e = a.confirm(t, &mut events).unwrap_err();
        assert!(e.contains("nothing to confirm"), "{e}");
        t = drive(&mut a, t, 8.0, &mut cue, &sway, &mut events);
        if i < 3 {
            assert_eq!(a.phase(), Phase::AwaitingConfirm, "after trial {i}");
            assert_eq!(a.progress().trial, i + 1);
        }
    }
    assert_eq!(a.phase(), Phase::Finished);
    let r = result(&events);
    assert_eq!(
        r.trials.iter().map(|t| t.key.as_str()).collect::<Vec<_>>(),
        ["eo_firm", "ec_firm", "eo_foam", "ec_foam"]
    );
    let firm = r.measures.get("romberg.firm.cop.rms_ML").unwrap();
    let foam = r.measures.get("romberg.foam.cop.rms_ML").unwrap();
    assert!(
        (firm - 2.0).abs() < 0.15 && (foam - 2.0).abs() < 0.15,
        "{firm} {foam}"
    );
}

#[test]
fn limits_of_stability_measure_each_lean_from_the_reference_stance() {
    let mut events = Vec::new();
    let mut a = Assessment::start(setup(Kind::LimitsOfStability, 4.0), 0.0, &mut events).unwrap();
    // leans of 80 mm forward and sideways, 40 mm backward, reached 1 s after the signal; the
    // stance before each is at (2, -5) mm
    let started = std::cell::Cell::new(f64::NAN);
    let lean = |t: f64, cue: Cue| -> [f64; 2] {
        let base = [2.0, -5.0];
        match cue {
            Cue::Lean { direction } => {
                if started.get().is_nan() {
                    started.set(t);
                }
                let u = direction.unit();
                let size = if u[1] < -0.1 { 40.0 } else { 80.0 };
                let s = size * ((t - started.get()) / 1.0).clamp(0.0, 1.0);
                [base[0] + s * u[0], base[1] + s * u[1]]
            }
            _ => {
                started.set(f64::NAN);
                base
            }
        }
    };
    let mut cue = Cue::Rest;
    drive(&mut a, 0.0, 60.0, &mut cue, &lean, &mut events);
    assert_eq!(a.phase(), Phase::Finished);
    let r = result(&events);
    assert_eq!(r.trials.len(), 8);
    let m = &r.measures;
    for d in Direction::ALL {
        let e = m.get(&format!("lean_{}.excursion_mm", d.name())).unwrap();
        let want = if d.unit()[1] < -0.1 { 40.0 } else { 80.0 };
        // the first tick of the cue is one tick late at most: the excursion is exact
        assert!((e - want).abs() < 1e-6, "{}: {e}", d.name());
        let dc = m
            .get(&format!("lean_{}.directional_control_pct", d.name()))
            .unwrap();
        assert!((dc - 100.0).abs() < 1e-6, "{}: {dc}", d.name());
        let pct = m
            .get(&format!("lean_{}.excursion_pct_support", d.name()))
            .unwrap();
        assert!(pct > 0.0 && pct.is_finite());
    }
    // forward: the support ends 0.8 · 0.152 · 1.75 m ahead of the feet (y = -30 mm), i.e.
    // 212.8 − 30 = 182.8 mm, clipped by the board's 119 mm: 119 + 5 = 124 mm ahead of the stance
    let s = m.get("lean_forward.support_mm").unwrap();
    assert!((s - 124.0).abs() < 1e-6, "{s}");
    // the octagon of 80, 80, 80, 40, 40, 40, 80, 80 mm
    let want: f64 = {
        let r = [80.0, 80.0, 80.0, 40.0, 40.0, 40.0, 80.0, 80.0];
        (0..8)
            .map(|i| 0.5 * r[i] * r[(i + 1) % 8] * (45f64).to_radians().sin())
            .sum()
    };
    assert!((m.get("los.area_mm2").unwrap() - want).abs() < 1e-6);
    assert_eq!(r.los_polygon_mm.len(), 8);
}

#[test]
fn limits_of_stability_need_a_height_and_cancel_keeps_nothing() {
    let mut events = Vec::new();
    let mut s = setup(Kind::LimitsOfStability, 4.0);
    s.height_m = None;
    let e = Assessment::start(s, 0.0, &mut events).err().unwrap();
    assert!(e.contains("height"), "{e}");
    let mut a = Assessment::start(setup(Kind::WeightBearing, 4.0), 0.0, &mut events).unwrap();
    a.cancel(1.0, "the subject left the board", &mut events);
    assert_eq!(a.phase(), Phase::Cancelled);
    assert!(events
        .iter()
        .any(|e| matches!(e, Event::Cancelled { reason, .. } if reason.contains("left"))));
    assert!(!events.iter().any(|e| matches!(e, Event::Finished(_))));
}

#[test]
fn weight_bearing_gives_the_right_share() {
    let mut events = Vec::new();
    let mut a = Assessment::start(setup(Kind::WeightBearing, 5.0), 0.0, &mut events).unwrap();
    let mut cue = Cue::Rest;
    // the CoP 43.3 mm right of centre: 0.5 + 43.3/433 = 60 % on the right
    drive(&mut a, 0.0, 8.0, &mut cue, &|_, _| [43.3, 0.0], &mut events);
    let r = result(&events);
    let right = r.measures.get("right_share_pct").unwrap();
    assert!((right - 60.0).abs() < 1e-9, "{right}");
    assert!(r.measures.get("share_sd_pct").unwrap() < 1e-9);
}

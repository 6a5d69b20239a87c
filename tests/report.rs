//! `sesc report`: one self-contained HTML file (no external resource), its plots and measures
//! tables as headless Chromium renders them (the DOM the browser built, not our text).

use std::process::Command;

fn sesc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sesc"))
}

fn ok(cmd: &mut Command) {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_report_is_self_contained_and_renders_in_chromium() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("s.jsonl");
    ok(sesc()
        .args(["simulate", "--seed", "7", "--postures", "3", "-o"])
        .arg(&rec));
    let html = dir.path().join("report.html");
    ok(sesc()
        .arg("report")
        .arg(&rec)
        .args(["--model", "winter", "-o"])
        .arg(&html));
    let text = std::fs::read_to_string(&html).unwrap();
    for external in ["src=", "href=", "<link", "<script", "url("] {
        assert!(
            !text.contains(external),
            "the report loads something: {external}"
        );
    }
    let out = Command::new("chromium")
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--dump-dom"])
        .arg(format!("file://{}", html.display()))
        .output()
        .expect("chromium (scripts/setup-debian.sh installs it)");
    assert!(out.status.success());
    let dom = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        dom.matches("<svg").count(),
        3,
        "stabilogram, statokinesigram, CoM vs CoP"
    );
    assert!(dom.contains("class=\"ellipse\""));
    // The measures: 70 rows for the CoP, 70 + 6 for the CoM, each with its unit cell.
    let cop = dom.split("data-signal=\"cop\"").nth(1).unwrap();
    let cop = &cop[..cop.find("</table>").unwrap()];
    assert_eq!(cop.matches("<tr>").count(), 1 + 70);
    let com = dom.split("data-signal=\"com\"").nth(1).unwrap();
    let com = &com[..com.find("</table>").unwrap()];
    assert_eq!(com.matches("<tr>").count(), 1 + 76);
    assert!(cop.contains("<td>confidence_ellipse_area_ML_AND_AP</td>"));
    assert!(com.contains("margin_of_stability_min"));
    assert!(cop.contains("<td>cm²</td>"));
}

#[path = "store_support/mod.rs"]
mod store_support;

use sesc::store::Store;

fn fails(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(!out.status.success(), "should have failed");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The DOM headless Chromium builds from an HTML file.
fn dom(html: &std::path::Path) -> String {
    let out = Command::new("chromium")
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--dump-dom"])
        .arg(format!("file://{}", html.display()))
        .output()
        .expect("chromium (scripts/setup-debian.sh installs it)");
    assert!(out.status.success());
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `sesc metrics REC --json`'s value of one descriptor.
fn metric(rec: &std::path::Path, name: &str) -> f64 {
    let out = sesc()
        .arg("metrics")
        .arg(rec)
        .arg("--json")
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v["descriptors"][name].as_f64().unwrap()
}

/// The `data-value` of the trend point of `session` in the plot of `measure`.
fn trend_point(dom: &str, measure: &str, session: &str) -> Option<f64> {
    let plot = dom.split(&format!("id=\"trend-{measure}\"")).nth(1)?;
    let plot = &plot[..plot.find("</svg>")?];
    let at = plot.find(&format!("data-session=\"{session}\""))?;
    let rest = &plot[at..];
    let v = rest.split("data-value=\"").nth(1)?;
    v[..v.find('"')?].parse().ok()
}

const START: &str = "2026-01-01T09:00:00Z";
const END: &str = "2026-01-01T09:01:00Z";

#[test]
fn a_session_id_reports_its_recording_with_the_store_profile_and_the_trend() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("state");
    let recordings = state.join("recordings");
    std::fs::create_dir_all(&recordings).unwrap();
    // Three sessions of one simulated subject (sim-7), and one of another subject.
    let rec = |seed: u64| {
        let r = recordings.join(format!("session-{seed}.jsonl"));
        ok(sesc()
            .args([
                "simulate",
                "--seed",
                &seed.to_string(),
                "--subject-seed",
                "7",
            ])
            .args(["--postures", "3", "-o"])
            .arg(&r));
        r
    };
    let (r1, r2, r3) = (rec(7), rec(8), rec(9));
    let mut store = Store::open(&state.join("sescd.sqlite")).unwrap();
    let mut profile = store_support::profile(7, sesc::body::ModelKind::Reduced, false);
    profile.subject.id = Some("sim-7".into());
    profile.report.estimation.predicted_validation_rmse_mm = Some(6.43);
    profile.report.estimation.predicted_validation_rmse_range_mm = Some([4.12, 11.87]);
    assert_eq!(
        store.add_identification("sim-7", &profile, None).unwrap(),
        1
    );
    for (subject, r) in [
        ("sim-7", &r1),
        ("sim-7", &r2),
        ("other", &r1),
        ("sim-7", &r3),
    ] {
        let id = store
            .start_session(Some(subject), START, Some(r.to_str().unwrap()))
            .unwrap();
        store.end_session(id, END, &serde_json::json!({})).unwrap();
    }
    // The retention deleted session 2's recording.
    std::fs::remove_file(&r2).unwrap();
    store
        .mark_recording_pruned(r2.to_str().unwrap(), END)
        .unwrap();
    drop(store);

    let html = dir.path().join("s4.html");
    ok(sesc()
        .args(["report", "4", "--state-dir"])
        .arg(&state)
        .arg("-o")
        .arg(&html));
    let dom = dom(&html);
    assert!(dom.contains("Session 4 of the store"));
    // The subject's profile from the store gives the CoM.
    assert!(dom.contains("identification 1"), "the store's profile");
    // and its quality report's prediction, with its range
    let expected = dom
        .split("id=\"expected-accuracy\">")
        .nth(1)
        .map(|p| &p[..p.find("</p>").unwrap()])
        .unwrap_or_default();
    assert!(
        expected.contains("6.4 mm rms") && expected.contains("4.1–11.9 mm"),
        "{expected}"
    );
    assert!(dom.contains("data-signal=\"com\""));
    // Stabilogram, statokinesigram, CoM vs CoP, and one trend plot per key measure.
    assert_eq!(dom.matches("<svg").count(), 3 + 4);
    for measure in [
        "mean_velocity_ML_AND_AP",
        "confidence_ellipse_area_ML_AND_AP",
        "rms_ML",
        "rms_AP",
    ] {
        // Session 1 (the subject's only earlier session with a recording), then this one.
        let past = trend_point(&dom, measure, "1").expect(measure);
        let now = trend_point(&dom, measure, "4").expect(measure);
        let (m1, m3) = (metric(&r1, measure), metric(&r3, measure));
        assert!(
            (past - m1).abs() <= 1e-9 * m1.abs(),
            "{measure}: {past} vs {m1}"
        );
        assert!(
            (now - m3).abs() <= 1e-9 * m3.abs(),
            "{measure}: {now} vs {m3}"
        );
        assert!(trend_point(&dom, measure, "2").is_none());
        assert!(
            trend_point(&dom, measure, "3").is_none(),
            "another subject's"
        );
    }
    assert!(dom.contains("session 2: recording deleted by the retention"));

    // REC with --state-dir: the store's session naming REC (4) gives the subject, the profile
    // and the same trend.
    let by_rec = dir.path().join("r3.html");
    ok(sesc()
        .arg("report")
        .arg(&r3)
        .arg("--state-dir")
        .arg(&state)
        .arg("-o")
        .arg(&by_rec));
    let text = std::fs::read_to_string(&by_rec).unwrap();
    assert!(text.contains("identification 1"));
    assert_eq!(text.matches("class=\"trend\" id=\"trend-").count(), 4);
    assert_eq!(
        trend_point(&text, "rms_ML", "1"),
        trend_point(&dom, "rms_ML", "1")
    );
    assert!(
        trend_point(&text, "rms_ML", "3").is_none(),
        "another subject's"
    );

    // The subject's first session: no history, said plainly.
    let first = dir.path().join("s1.html");
    ok(sesc()
        .args(["report", "1", "--model", "winter", "--state-dir"])
        .arg(&state)
        .arg("-o")
        .arg(&first));
    let text = std::fs::read_to_string(&first).unwrap();
    assert!(text.contains("id=\"no-history\""));
    assert!(!text.contains("class=\"trend\""));
    assert!(
        !text.contains("identification 1"),
        "--model replaces the profile"
    );
}

#[test]
fn an_unknown_or_pruned_session_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let mut store = Store::open(&dir.path().join("sescd.sqlite")).unwrap();
    let gone = dir.path().join("recordings/gone.jsonl");
    let pruned = store
        .start_session(Some("a"), START, Some(gone.to_str().unwrap()))
        .unwrap();
    store
        .mark_recording_pruned(gone.to_str().unwrap(), END)
        .unwrap();
    let unrecorded = store.start_session(Some("a"), START, None).unwrap();
    let missing = dir.path().join("recordings/missing.jsonl");
    let lost = store
        .start_session(Some("a"), START, Some(missing.to_str().unwrap()))
        .unwrap();
    drop(store);
    let report = |id: &str| {
        fails(
            sesc()
                .args(["report", id, "--state-dir"])
                .arg(dir.path())
                .args(["-o"])
                .arg(dir.path().join("r.html")),
        )
    };
    let e = report("42");
    assert!(e.contains("has no session 42"), "{e}");
    assert!(e.contains("sesc store sessions"), "{e}");
    let e = report(&pruned.to_string());
    assert!(
        e.contains(&format!("session {pruned}'s recording"))
            && e.contains("deleted by the recording retention at"),
        "{e}"
    );
    let e = report(&unrecorded.to_string());
    assert!(e.contains("has no recording"), "{e}");
    let e = report(&lost.to_string());
    assert!(e.contains("is missing"), "{e}");
    // No store at all: the error names it.
    let e = fails(
        sesc()
            .args(["report", "1", "--state-dir"])
            .arg(dir.path().join("nowhere"))
            .args(["-o", "/dev/null"]),
    );
    assert!(e.contains("session 1 cannot be looked up"), "{e}");
    assert!(!dir.path().join("r.html").exists());
}

/// Whether headless Chromium is here; outside CI a test needing it skips, under CI=true it fails.
fn chromium_present() -> bool {
    let here = Command::new("chromium").arg("--version").output().is_ok();
    if !here {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "chromium is absent under CI=true (scripts/setup-debian.sh installs it)"
        );
        eprintln!("SKIPPED: chromium is not installed (scripts/setup-debian.sh installs it)");
    }
    here
}

#[test]
fn pdf_is_printed_by_headless_chromium() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("s.jsonl");
    ok(sesc()
        .args(["simulate", "--seed", "7", "--postures", "3", "-o"])
        .arg(&rec));
    let (html, pdf) = (dir.path().join("r.html"), dir.path().join("r.pdf"));
    // Without Chromium: a clear error, after the HTML is written.
    let e = fails(
        sesc()
            .arg("report")
            .arg(&rec)
            .arg("-o")
            .arg(&html)
            .arg("--pdf")
            .arg(&pdf)
            .env("SESC_CHROMIUM", dir.path().join("no-chromium")),
    );
    assert!(e.contains("needs Chromium"), "{e}");
    assert!(html.exists() && !pdf.exists());
    if !chromium_present() {
        return;
    }
    ok(sesc()
        .arg("report")
        .arg(&rec)
        .arg("-o")
        .arg(&html)
        .arg("--pdf")
        .arg(&pdf));
    let bytes = std::fs::read(&pdf).unwrap();
    assert!(bytes.starts_with(b"%PDF-"), "not a PDF");
    let text = String::from_utf8_lossy(&bytes);
    let pages = text.matches("/Type /Page").count() - text.matches("/Type /Pages").count();
    assert!(pages >= 1, "no page in the PDF");
    let count: usize = text
        .split("/Count ")
        .nth(1)
        .and_then(|c| c.split(|ch: char| !ch.is_ascii_digit()).next())
        .and_then(|c| c.parse().ok())
        .expect("/Count in the page tree");
    assert_eq!(count, pages, "the page tree's /Count");
}

/// The HTML of one `<table class="measures" data-signal="SIGNAL">`.
fn measures_table(html: &str, signal: &str) -> String {
    let from = html
        .find(&format!(
            "<table class=\"measures\" data-signal=\"{signal}\">"
        ))
        .unwrap_or_else(|| panic!("no {signal} measures"));
    let rest = &html[from..];
    rest[..rest.find("</table>").unwrap()].to_string()
}

#[test]
fn an_assessment_id_reports_its_own_recording_and_window() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("state");
    let recordings = state.join("recordings");
    std::fs::create_dir_all(&recordings).unwrap();
    let rec = recordings.join("sim-7.jsonl");
    ok(sesc()
        .args(["simulate", "--seed", "3", "--subject-seed", "7"])
        .args(["--postures", "3", "-o"])
        .arg(&rec));
    let mut store = Store::open(&state.join("sescd.sqlite")).unwrap();
    let session = store
        .start_session(Some("sim-7"), START, Some(rec.to_str().unwrap()))
        .unwrap();
    store
        .end_session(session, END, &serde_json::json!({}))
        .unwrap();
    let assessment = |recording: Option<&str>| sesc::store::NewAssessment {
        subject_id: "sim-7".into(),
        started_at: START.into(),
        ended_at: END.into(),
        kind: "quiet_standing".into(),
        conditions: serde_json::json!({"trials": [
            {"key": "eo_firm", "t_from_s": 6.0, "t_to_s": 10.0},
            {"key": "ec_firm", "t_from_s": 11.0, "t_to_s": 15.0}]}),
        measures: serde_json::json!({"values": {"romberg.firm.cop.rms_AP":
            {"value": 1.25, "unit": "ratio"}}, "errors": {}}),
        recording: recording.map(str::to_string),
        t_from_s: 5.0,
        t_to_s: 15.0,
    };
    let id = store
        .add_assessment(&assessment(Some(rec.to_str().unwrap())))
        .unwrap();
    let unrecorded = store.add_assessment(&assessment(None)).unwrap();
    let missing = recordings.join("missing.jsonl");
    let lost = store
        .add_assessment(&assessment(Some(missing.to_str().unwrap())))
        .unwrap();
    let gone = recordings.join("gone.jsonl");
    store
        .start_session(Some("sim-7"), START, Some(gone.to_str().unwrap()))
        .unwrap();
    store
        .mark_recording_pruned(gone.to_str().unwrap(), END)
        .unwrap();
    let pruned = store
        .add_assessment(&assessment(Some(gone.to_str().unwrap())))
        .unwrap();
    drop(store);

    // the assessment's recording over its own window, without --from/--to
    let html = dir.path().join("assessment.html");
    ok(sesc()
        .args(["report", "--assessment", &id.to_string(), "--state-dir"])
        .arg(&state)
        .arg("-o")
        .arg(&html));
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(
        page.contains(&format!("data-assessment=\"{id}\"")),
        "{page}"
    );
    assert!(page.contains("its own: 5.00 s to 15.00 s"), "{page}");
    assert!(
        page.contains("romberg.firm.cop.rms_AP"),
        "the stored measures"
    );
    assert!(page.contains("<td>ec_firm</td>"), "the trials");
    assert!(page.contains(&format!("<p id=\"session\">Session {session} of")));
    // the same CoP measures as the recording's report over --from 5 --to 15
    let windowed = dir.path().join("windowed.html");
    ok(sesc()
        .arg("report")
        .arg(&rec)
        .args(["--from", "5", "--to", "15", "-o"])
        .arg(&windowed));
    let windowed = std::fs::read_to_string(&windowed).unwrap();
    assert_eq!(
        measures_table(&page, "cop"),
        measures_table(&windowed, "cop")
    );
    let whole = dir.path().join("whole.html");
    ok(sesc().arg("report").arg(&rec).arg("-o").arg(&whole));
    assert_ne!(
        measures_table(&page, "cop"),
        measures_table(&std::fs::read_to_string(&whole).unwrap(), "cop"),
        "the window changes the measures"
    );

    // refusals name the id and why
    let report = |id: i64| {
        fails(
            sesc()
                .args(["report", "--assessment", &id.to_string(), "--state-dir"])
                .arg(&state)
                .args(["-o"])
                .arg(dir.path().join("r.html")),
        )
    };
    let e = report(99);
    assert!(
        e.contains("--assessment 99") && e.contains("has no assessment 99"),
        "{e}"
    );
    let e = report(unrecorded);
    assert!(
        e.contains(&format!("assessment {unrecorded} has no recording")),
        "{e}"
    );
    let e = report(lost);
    assert!(
        e.contains(&format!("--assessment {lost}")) && e.contains("is gone"),
        "{e}"
    );
    let e = report(pruned);
    assert!(
        e.contains(&format!("--assessment {pruned}"))
            && e.contains("deleted by the recording retention at"),
        "{e}"
    );
    assert!(!dir.path().join("r.html").exists());
    // its window is its own: --from/--to and a recording beside it are refused
    let e = fails(
        sesc()
            .args(["report", "--assessment", "1", "--from", "3", "-o", "x.html"])
            .arg("--state-dir")
            .arg(&state),
    );
    assert!(e.contains("--from") && e.contains("--assessment"), "{e}");
}

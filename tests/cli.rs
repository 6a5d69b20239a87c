//! The `sesc` binary run as a user runs it: simulate → identify → validate → replay, and the
//! refusals a user sees (with file, line and reason).

mod server_support;

use std::path::PathBuf;

use server_support::daemon::{fails, ok, p, run, sesc};

struct Sessions {
    _dir: tempfile::TempDir,
    dir: PathBuf,
}

fn sessions() -> Sessions {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_path_buf();
    ok(&[
        "simulate",
        "--seed",
        "1",
        "-o",
        &p(&d, "calib.jsonl.zst"),
        "--truth",
        &p(&d, "truth.json"),
    ]);
    ok(&[
        "simulate",
        "--seed",
        "2",
        "--subject-seed",
        "1",
        "-o",
        &p(&d, "test.jsonl"),
    ]);
    Sessions { _dir: dir, dir: d }
}

#[test]
fn a_whole_analysis_from_the_command_line() {
    let s = sessions();
    let d = &s.dir;
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("truth.json")).unwrap()).unwrap();
    assert_eq!(truth["postures"].as_array().unwrap().len(), 40);

    let table = ok(&[
        "identify",
        &p(d, "calib.jsonl.zst"),
        "-o",
        &p(d, "subject.json"),
        "--estimator",
        "paper",
    ]);
    assert!(
        table.contains("cond(D)") && table.contains("r1z") && table.contains("profile written"),
        "{table}"
    );
    let profile: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("subject.json")).unwrap()).unwrap();
    assert_eq!(profile["format"], "sesc-profile");
    assert_eq!(profile["parameters"].as_array().unwrap().len(), 7);
    assert!(profile["report"]["postures"].as_array().unwrap().len() >= 30);

    // issue 13's estimator, the default (no flag): offset, trunk terms, prior and Huber
    // weights; in the profile's report, with the prior fit's flags
    let table = ok(&[
        "identify",
        &p(d, "calib.jsonl.zst"),
        "-o",
        &p(d, "map.json"),
    ]);
    assert!(table.contains("std/prior"), "{table}");
    // the 12 trunk terms in one line, not 12 rows of the table
    assert!(
        table.contains("12 trunk-orientation terms (device corrections)"),
        "{table}"
    );
    assert!(!table.contains("wy33 "), "{table}");
    let map: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("map.json")).unwrap()).unwrap();
    assert_eq!(map["version"], 3);
    assert_eq!(map["parameters"].as_array().unwrap().len(), 21);
    assert_eq!(map["parameters"][20]["name"], "wy33");
    assert_eq!(map["model"]["board_offset"], true);
    assert_eq!(map["model"]["trunk_terms"], true);
    let est = &map["report"]["estimation"];
    assert_eq!(est["prior"]["mean_m"].as_array().unwrap().len(), 21);
    // --no-trunk-terms: the estimator before them, 9 parameters
    ok(&[
        "identify",
        &p(d, "calib.jsonl.zst"),
        "-o",
        &p(d, "map-no-trunk.json"),
        "--no-trunk-terms",
    ]);
    let plain: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("map-no-trunk.json")).unwrap())
            .unwrap();
    assert_eq!(plain["parameters"].as_array().unwrap().len(), 9);
    assert_eq!(plain["model"]["trunk_terms"], false);
    assert_eq!(est["huber_k"], 2.0);
    assert!(est["predicted_validation_rmse_mm"].as_f64().unwrap() > 0.0);
    let ratio = map["report"]["parameters"][6]["sd_ratio_to_prior"]
        .as_f64()
        .unwrap();
    assert!(ratio > 0.0 && ratio <= 1.0, "{ratio}");
    let rmse_of = |profile: &str| -> f64 {
        let r: serde_json::Value = serde_json::from_str(&ok(&[
            "validate",
            &p(d, "test.jsonl"),
            "--profile",
            &p(d, profile),
            "--json",
        ]))
        .unwrap();
        r[0]["rmse_mm"].as_f64().unwrap()
    };
    let (paper, map_robust) = (rmse_of("subject.json"), rmse_of("map.json"));
    assert!(
        map_robust <= paper,
        "map-robust {map_robust} mm, paper {paper} mm"
    );

    let report: serde_json::Value = serde_json::from_str(&ok(&[
        "validate",
        &p(d, "test.jsonl"),
        "--profile",
        &p(d, "subject.json"),
        "--model",
        "winter",
        "--model",
        "deleva",
        "--json",
    ]))
    .unwrap();
    let rmse = |i: usize| report[i]["rmse_mm"].as_f64().unwrap();
    assert_eq!(report[0]["model"], "sesc");
    assert_eq!(report[1]["model"], "winter");
    assert_eq!(report[2]["model"], "deleva");
    assert!(
        rmse(0) * 2.0 < rmse(1) && rmse(0) * 2.0 < rmse(2),
        "{report}"
    );

    let text = ok(&[
        "validate",
        &p(d, "test.jsonl"),
        "--profile",
        &p(d, "subject.json"),
        "--model",
        "winter",
    ]);
    assert!(
        text.contains("sesc (reduced)") && text.contains("winter") && text.contains("R² AP"),
        "{text}"
    );

    ok(&[
        "replay",
        &p(d, "test.jsonl"),
        "--profile",
        &p(d, "subject.json"),
        "-o",
        &p(d, "com.jsonl"),
    ]);
    let text = std::fs::read_to_string(d.join("com.jsonl")).unwrap();
    // the new field is the line's last: readers of the earlier fields see them where they were
    let first = text.lines().next().unwrap();
    assert!(
        first.contains(r#""model":"sesc","com_sd_mm":["#) && first.ends_with("]}"),
        "{first}"
    );
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // ~230 s at 15 Hz, minus the empty-board start and skeleton stalls
    assert!(lines.len() > 2500, "{} lines", lines.len());
    let mut prev = f64::NEG_INFINITY;
    let mut statics = 0;
    for l in &lines {
        let t = l["t"].as_f64().unwrap();
        assert!(t > prev);
        prev = t;
        assert_eq!(l["model"], "sesc");
        assert_eq!(l["com_m"].as_array().unwrap().len(), 3);
        let com_mm = l["com_board_mm"][0].as_f64().unwrap();
        assert!((com_mm - l["com_m"][0].as_f64().unwrap() * 1000.0).abs() < 0.01);
        // the profile stores the parameters' covariance: every line has the CoM's sd, last
        let sd = l["com_sd_mm"]
            .as_array()
            .expect("com_sd_mm with this profile");
        assert!(
            sd.iter()
                .all(|v| v.as_f64().is_some_and(|v| v > 0.5 && v < 100.0)),
            "{l}"
        );
        if l["static"].as_bool().unwrap() {
            statics += 1;
            // a still subject: the CoM projection lies near the measured CoP
            let cop = l["cop_board_mm"].as_array().unwrap();
            let dx = com_mm - cop[0].as_f64().unwrap();
            let dy = l["com_board_mm"][1].as_f64().unwrap() - cop[1].as_f64().unwrap();
            assert!(dx.hypot(dy) < 40.0, "{l}");
        }
    }
    assert!(statics > 1000, "{statics} static ticks");

    // the CSV export with the same profile: its sd and inferred columns are the replay's
    ok(&[
        "export",
        &p(d, "test.jsonl"),
        "--profile",
        &p(d, "subject.json"),
        "-o",
        &p(d, "ticks.csv"),
    ]);
    let csv = std::fs::read_to_string(d.join("ticks.csv")).unwrap();
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (sx, sy, inf) = (col("com_sd_x_mm"), col("com_sd_y_mm"), col("com_inferred"));
    let by_t: std::collections::HashMap<i64, Vec<String>> = rows
        .map(|r| {
            let cells: Vec<String> = r.split(',').map(str::to_string).collect();
            let k = (cells[0].parse::<f64>().unwrap() * 15.0).round() as i64;
            (k, cells)
        })
        .collect();
    for l in &lines {
        let k = (l["t"].as_f64().unwrap() * 15.0).round() as i64;
        let row = &by_t[&k];
        for (c, axis) in [(sx, 0), (sy, 1)] {
            let v: f64 = row[c].parse().unwrap();
            // the replay's line rounds to the µm
            assert!(
                (v - l["com_sd_mm"][axis].as_f64().unwrap()).abs() < 1e-3,
                "{l}"
            );
        }
        let inferred = l["inferred"].as_bool().unwrap_or(false);
        assert_eq!(row[inf], if inferred { "1" } else { "0" }, "{l}");
    }

    // a literature model instead of a profile
    ok(&[
        "replay",
        &p(d, "test.jsonl"),
        "--model",
        "winter",
        "-o",
        &p(d, "winter.jsonl"),
    ]);
    let first: serde_json::Value = serde_json::from_str(
        std::fs::read_to_string(d.join("winter.jsonl"))
            .unwrap()
            .lines()
            .next()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(first["model"], "winter");
    assert!(first.get("com_sd_mm").is_none(), "{first}");

    // a profile written before the covariance was stored: it loads, and gives no sd
    let mut old: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("subject.json")).unwrap()).unwrap();
    let estimation = old["report"]["estimation"].as_object_mut().unwrap();
    assert!(estimation.remove("parameter_covariance_m2").is_some());
    std::fs::write(d.join("old.json"), old.to_string()).unwrap();
    ok(&[
        "replay",
        &p(d, "test.jsonl"),
        "--profile",
        &p(d, "old.json"),
        "-o",
        &p(d, "old.jsonl"),
    ]);
    let text = std::fs::read_to_string(d.join("old.jsonl")).unwrap();
    let first: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    assert_eq!(first["model"], "sesc");
    assert!(first.get("com_sd_mm").is_none(), "{first}");
}

#[test]
fn refusals_name_the_file_the_line_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&[
        "simulate",
        "--seed",
        "4",
        "--postures",
        "12",
        "-o",
        &p(d, "rec.jsonl"),
    ]);
    let text = std::fs::read_to_string(d.join("rec.jsonl")).unwrap();

    // a broken line in the middle
    let mut lines: Vec<&str> = text.lines().collect();
    lines[100] = r#"{"type":"board","t":"soon","kg":[1,2,3,4]}"#;
    std::fs::write(d.join("bad.jsonl"), lines.join("\n") + "\n").unwrap();
    let e = fails(&["identify", &p(d, "bad.jsonl"), "-o", &p(d, "x.json")]);
    assert!(e.contains("bad.jsonl:101") && e.contains("\"t\""), "{e}");
    assert!(!d.join("x.json").exists());

    // no camera pose anywhere
    let mut header: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    header.as_object_mut().unwrap().remove("camera");
    let rest: Vec<&str> = text.lines().skip(1).collect();
    std::fs::write(
        d.join("nocam.jsonl"),
        format!("{header}\n{}\n", rest.join("\n")),
    )
    .unwrap();
    let e = fails(&["validate", &p(d, "nocam.jsonl"), "--model", "winter"]);
    assert!(
        e.contains("nocam.jsonl") && e.contains("no camera pose"),
        "{e}"
    );
    // ...which a settings file can give
    std::fs::write(
        d.join("cam.toml"),
        "[camera.pose_in_board]\nrotation = [[1,0,0],[0,0,-1],[0,1,0]]\ntranslation_m = [0,2.8,0.8]\n",
    )
    .unwrap();
    ok(&[
        "validate",
        &p(d, "nocam.jsonl"),
        "--model",
        "winter",
        "--config",
        &p(d, "cam.toml"),
    ]);

    // a settings file with a typo
    std::fs::write(d.join("typo.toml"), "[static_posture]\ncop_std_mm = 2.0\n").unwrap();
    let e = fails(&[
        "identify",
        &p(d, "rec.jsonl"),
        "-o",
        &p(d, "x.json"),
        "--config",
        &p(d, "typo.toml"),
    ]);
    assert!(e.contains("typo.toml") && e.contains("cop_std_mm"), "{e}");

    // too few postures for an identification
    ok(&[
        "simulate",
        "--seed",
        "5",
        "--postures",
        "6",
        "-o",
        &p(d, "short.jsonl"),
    ]);
    let e = fails(&["identify", &p(d, "short.jsonl"), "-o", &p(d, "x.json")]);
    assert!(e.contains("too few static postures"), "{e}");

    // de Leva without the subject's sex
    let mut header: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    header["subject"].as_object_mut().unwrap().remove("sex");
    std::fs::write(
        d.join("nosex.jsonl"),
        format!("{header}\n{}\n", rest.join("\n")),
    )
    .unwrap();
    let e = fails(&["validate", &p(d, "nosex.jsonl"), "--model", "deleva"]);
    assert!(e.contains("deleva-male"), "{e}");

    // a profile that is not one
    std::fs::write(d.join("notprofile.json"), "{\"format\":\"something\"}").unwrap();
    let e = fails(&[
        "replay",
        &p(d, "rec.jsonl"),
        "--profile",
        &p(d, "notprofile.json"),
        "-o",
        &p(d, "o.jsonl"),
    ]);
    assert!(e.contains("notprofile.json") && e.contains("format"), "{e}");
}

#[test]
fn a_killed_writer_leaves_a_readable_recording() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&[
        "simulate",
        "--seed",
        "6",
        "--postures",
        "14",
        "-o",
        &p(d, "rec.jsonl"),
    ]);
    let text = std::fs::read_to_string(d.join("rec.jsonl")).unwrap();
    // cut in the middle of a line near the end
    let cut = &text[..text.len() - 30];
    std::fs::write(d.join("cut.jsonl"), cut).unwrap();
    let out = run(&["validate", &p(d, "cut.jsonl"), "--model", "winter"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr.matches("incomplete last line").count(),
        1,
        "one warning: {stderr}"
    );
    assert!(
        !stderr.contains('\u{1b}'),
        "no terminal colours when not on a terminal: {stderr}"
    );
}

#[test]
fn record_from_the_emulated_board_through_the_driver() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let rec = p(d, "board.jsonl");
    let out = run(&[
        "record",
        "--board",
        "--emulate",
        "--seconds",
        "1.5",
        "-o",
        &rec,
        "--tare",
        &p(d, "tare.json"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reader = sesc::recording::RecordingReader::open(std::path::Path::new(&rec)).unwrap();
    let mut n = 0;
    let mut last_t = -1.0;
    for r in reader {
        let sesc::recording::Record::Board(b) = r.unwrap() else {
            panic!("only board records")
        };
        assert!(b.t > last_t);
        last_t = b.t;
        // the emulator holds 17.5 kg on each sensor; the driver converts its raw counts back
        for kg in b.kg {
            assert!((kg - 17.5).abs() < 0.02, "{kg}");
        }
        assert!(b.raw.is_some());
        n += 1;
    }
    // ~100 reports per second
    assert!((120..=180).contains(&n), "{n} samples in 1.5 s");

    // no board here: a clear error, no empty file left behind
    let none = p(d, "none.jsonl");
    let e = fails(&[
        "record",
        "--board",
        "--seconds",
        "1",
        "--connect-timeout",
        "1",
        "-o",
        &none,
    ]);
    assert!(e.contains("no Balance Board"), "{e}");
    assert!(!d.join("none.jsonl").exists());
}

/// `sesc replay … -o - | head -1`: the reader leaving early ends the command like any Unix filter
/// (SIGPIPE), never with a panic on the closed pipe.
#[test]
fn a_reader_that_leaves_early_ends_the_output_without_a_panic() {
    use std::io::{BufRead, BufReader};
    use std::os::unix::process::ExitStatusExt;
    let dir = tempfile::tempdir().unwrap();
    let rec = p(dir.path(), "s.jsonl");
    ok(&["simulate", "--seed", "3", "--postures", "6", "-o", &rec]);
    let mut child = sesc()
        .args(["replay", &rec, "--model", "winter", "-o", "-"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.starts_with('{'), "{first}");
    // the pipe's reading end is closed here, long before the replay's last line
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(
        out.status.signal(),
        Some(libc_sigpipe()),
        "{:?}",
        out.status
    );
}

fn libc_sigpipe() -> i32 {
    13 // SIGPIPE on Linux
}

//! The `sesc` binary's clinical safety checks, run as a user runs them: postures counted as the
//! subject held them, the wrong subject's profile refused, weak identifications said in words.

mod server_support;

use std::path::Path;

use server_support::daemon::{ok, p, run};

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Seed 23 was not looked at while the detector was fixed (docs/simulator.md, "Postures
/// found"): every posture the subject held is found once, and nothing else but the standing at
/// the end, which is a still posture too.
#[test]
fn identify_finds_each_held_posture_once_on_a_held_out_seed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&[
        "simulate",
        "--seed",
        "23",
        "-o",
        &p(d, "calib.jsonl"),
        "--truth",
        &p(d, "truth.json"),
    ]);
    ok(&[
        "identify",
        &p(d, "calib.jsonl"),
        "-o",
        &p(d, "profile.json"),
    ]);
    let truth = json(&d.join("truth.json"));
    let held: Vec<(f64, f64)> = truth["postures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| (h["t_start"].as_f64().unwrap(), h["t_end"].as_f64().unwrap()))
        .collect();
    let last_hold_end = held.last().unwrap().1;
    let subject_off_s = truth["subject_off_s"].as_f64().unwrap();
    let found: Vec<(f64, f64)> = json(&d.join("profile.json"))["report"]["postures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["t_start"].as_f64().unwrap(), p["t_end"].as_f64().unwrap()))
        .collect();
    // Detected postures reach up to a window's filter smear beyond the hold.
    let overlaps = |f: &(f64, f64), h: &(f64, f64)| f.1 > h.0 - 0.5 && f.0 < h.1 + 0.5;
    for h in &held {
        let n = found.iter().filter(|f| overlaps(f, h)).count();
        assert_eq!(n, 1, "hold {h:?} found {n} times in {found:?}");
    }
    let extra: Vec<&(f64, f64)> = found
        .iter()
        .filter(|f| !held.iter().any(|h| overlaps(f, h)))
        .collect();
    assert!(
        extra
            .iter()
            .all(|f| f.0 > last_hold_end && f.1 <= subject_off_s),
        "postures outside every hold: {extra:?}"
    );
    assert!(extra.len() <= 1, "{extra:?}");
}

fn sesc_err(args: &[&str]) -> (Option<i32>, String) {
    let out = run(args);
    (out.status.code(), String::from_utf8(out.stderr).unwrap())
}

/// Subject 1's calibration and profile, subject 1's second session, subject 2's session, and
/// subject 2's session with its header claiming to be subject 1.
fn two_subjects(d: &Path) {
    for (seed, subject, name) in [
        ("1", "1", "calib1"),
        ("2", "1", "test1"),
        ("3", "2", "test2"),
    ] {
        ok(&[
            "simulate",
            "--seed",
            seed,
            "--subject-seed",
            subject,
            "--postures",
            "15",
            "-o",
            &p(d, &format!("{name}.jsonl")),
        ]);
    }
    let text = std::fs::read_to_string(d.join("test2.jsonl")).unwrap();
    let (header, rest) = text.split_once('\n').unwrap();
    assert!(header.contains("\"id\":\"sim-2\""));
    let forged = header.replace("\"id\":\"sim-2\"", "\"id\":\"sim-1\"");
    std::fs::write(d.join("test2-as-1.jsonl"), format!("{forged}\n{rest}")).unwrap();
    ok(&[
        "identify",
        &p(d, "calib1.jsonl"),
        "-o",
        &p(d, "subject1.json"),
    ]);
}

#[test]
fn another_subjects_profile_is_refused_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    two_subjects(d);
    let profile = p(d, "subject1.json");
    assert!(json(&d.join("subject1.json"))["body"]["limb_lengths_m"].is_array());

    // The subject's own second session: accepted without a word.
    let out = run(&["validate", &p(d, "test1.jsonl"), "--profile", &profile]);
    assert!(out.status.success());
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    for cmd in ["validate", "replay"] {
        let out_path = p(d, "com.jsonl");
        let mut args = vec![cmd, "", "--profile", &profile];
        if cmd == "replay" {
            args.extend(["-o", &out_path]);
        }
        // Another subject by the header's id.
        let rec = p(d, "test2.jsonl");
        args[1] = &rec;
        let (code, err) = sesc_err(&args);
        assert_eq!(code, Some(2), "{err}");
        assert!(
            err.contains("subject1.json")
                && err.contains("subject \"sim-1\"'s")
                && err.contains("\"sim-2\"")
                && err.contains("--force"),
            "{err}"
        );
        // Another subject whose header claims to be this one: the lengths tell.
        let forged = p(d, "test2-as-1.jsonl");
        args[1] = &forged;
        let (code, err) = sesc_err(&args);
        assert_eq!(code, Some(2), "{err}");
        assert!(
            err.contains("subject \"sim-1\"'s")
                && err.contains("in the profile")
                && err.contains("thigh"),
            "{err}"
        );
        // --force: runs, and says so.
        args.push("--force");
        let out = run(&args);
        assert!(out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("warning") && err.contains("--force"), "{err}");
    }
}

#[test]
fn a_version_1_profile_still_loads_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&[
        "simulate",
        "--seed",
        "1",
        "--postures",
        "15",
        "-o",
        &p(d, "calib.jsonl"),
    ]);
    // a profile as versions 1 and 2 wrote them: no trunk terms (version 3 added them)
    ok(&[
        "identify",
        &p(d, "calib.jsonl"),
        "-o",
        &p(d, "v3.json"),
        "--no-trunk-terms",
    ]);
    let mut v = json(&d.join("v3.json"));
    assert_eq!(v["version"], 3);
    v["model"].as_object_mut().unwrap().remove("trunk_terms");
    v["version"] = 2.into();
    std::fs::write(d.join("v2.json"), v.to_string()).unwrap();
    let out = run(&[
        "validate",
        &p(d, "calib.jsonl"),
        "--profile",
        &p(d, "v2.json"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    v["version"] = 1.into();
    v.as_object_mut().unwrap().remove("body");
    std::fs::write(d.join("v1.json"), v.to_string()).unwrap();
    let out = run(&[
        "validate",
        &p(d, "calib.jsonl"),
        "--profile",
        &p(d, "v1.json"),
    ]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("v1.json") && err.contains("version 1"),
        "{err}"
    );
}

/// 12 postures of subject 5, the paper's estimator: identified, but three parameters are not
/// significant. Without
/// --strict the profile is written and each weak segment is named with what to do; with it,
/// status 3 and no profile.
#[test]
fn weak_identifications_are_said_in_words_and_refused_by_strict() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&[
        "simulate",
        "--seed",
        "5",
        "--postures",
        "12",
        "-o",
        &p(d, "calib.jsonl"),
    ]);
    // the paper's flags (κ, p); the prior fit's are tested in identify::tests
    let out = run(&[
        "identify",
        &p(d, "calib.jsonl"),
        "-o",
        &p(d, "weak.json"),
        "--estimator",
        "paper",
    ]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("fail the quality limits")
            && err.contains("shanks (r7): not significant")
            && err.contains("relative std")
            && err.contains("stand on one leg"),
        "{err}"
    );
    assert!(d.join("weak.json").exists());

    let out = run(&[
        "identify",
        &p(d, "calib.jsonl"),
        "-o",
        &p(d, "strict.json"),
        "--strict",
        "--estimator",
        "paper",
    ]);
    assert_eq!(out.status.code(), Some(3));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--strict") && err.contains("no profile written"),
        "{err}"
    );
    assert!(!d.join("strict.json").exists());

    // A good identification passes --strict (the default estimator, map-robust).
    ok(&["simulate", "--seed", "1", "-o", &p(d, "good.jsonl")]);
    let out = run(&[
        "identify",
        &p(d, "good.jsonl"),
        "-o",
        &p(d, "good.json"),
        "--strict",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(d.join("good.json").exists());
}

/// The arguments and subcommands of one `--help` page that have no help text. Clap prints help
/// beside the name or on the next line, indented by 10; a line of only "[default: …]" or
/// "[possible values: …]" is no help.
fn undocumented(page: &str) -> Vec<String> {
    let lines: Vec<&str> = page.lines().collect();
    let mut missing = Vec::new();
    let mut in_section = false;
    for (i, line) in lines.iter().enumerate() {
        if ["Options:", "Arguments:", "Commands:"].contains(line) {
            in_section = true;
            continue;
        }
        if line.trim().is_empty() {
            continue; // the long form separates items by blank lines
        }
        if !line.starts_with(' ') {
            in_section = false; // another heading, or the text after the options
            continue;
        }
        let item = line.trim_start();
        let indent = line.len() - item.len();
        if !in_section || indent > 6 {
            continue;
        }
        let is_help = |text: &str| {
            let text = text.trim();
            !text.is_empty() && !text.starts_with('[')
        };
        let beside = item.split_once("  ").map(|(_, h)| h).unwrap_or("");
        let below = lines
            .get(i + 1)
            .filter(|next| next.len() - next.trim_start().len() >= 10)
            .copied()
            .unwrap_or("");
        if !is_help(beside) && !is_help(below) {
            missing.push(item.to_string());
        }
    }
    missing
}

/// `sesc --help` and each `sesc SUB --help` (and `sesc config SUB --help`): every subcommand and
/// argument says what it is.
#[test]
fn every_subcommand_and_argument_has_help_text() {
    fn subcommands(page: &str) -> Vec<String> {
        page.split("Commands:")
            .nth(1)
            .map(|s| s.split("\n\n").next().unwrap_or(""))
            .unwrap_or("")
            .lines()
            .filter_map(|l| l.split_whitespace().next())
            .filter(|name| *name != "help")
            .map(str::to_string)
            .collect()
    }
    let top = ok(&["--help"]);
    let mut pages = vec![(String::from("sesc"), top.clone())];
    for sub in subcommands(&top) {
        let page = ok(&[&sub, "--help"]);
        for nested in subcommands(&page) {
            pages.push((
                format!("sesc {sub} {nested}"),
                ok(&[&sub, &nested, "--help"]),
            ));
        }
        pages.push((format!("sesc {sub}"), page));
    }
    assert!(pages.len() > 12, "{} help pages", pages.len());
    let missing: Vec<String> = pages
        .iter()
        .flat_map(|(cmd, page)| {
            undocumented(page)
                .into_iter()
                .map(move |a| format!("{cmd}: {a}"))
        })
        .collect();
    assert!(
        missing.is_empty(),
        "without help text:\n{}",
        missing.join("\n")
    );
}

/// A file that is not a recording says so; a TOML error keeps its caret under the bad value
/// and names its section; `config check` names the source kind as the file spells it.
#[test]
fn messages_say_what_the_file_is_and_where_it_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("notes.jsonl"), "shopping list\n").unwrap();
    let (code, err) = sesc_err(&["validate", &p(d, "notes.jsonl"), "--model", "winter"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("notes.jsonl:1: not a sesc recording"), "{err}");

    std::fs::write(
        d.join("bad.toml"),
        "[source]\nkind = \"replay\"\n\n[signal]\nrate_hz = \"fast\"\n",
    )
    .unwrap();
    let (code, err) = sesc_err(&["config", "check", &p(d, "bad.toml")]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("bad.toml: in [signal]: TOML parse error at line 5"),
        "{err}"
    );
    let value = err
        .lines()
        .find(|l| l.contains("rate_hz = "))
        .expect("the line");
    let caret = err.lines().find(|l| l.contains('^')).expect("the caret");
    assert_eq!(caret.find('^'), value.find('"'), "{err}");

    // a range, written as one
    std::fs::write(d.join("p.toml"), "[identification]\np_value_flag = 5.0\n").unwrap();
    let (code, err) = sesc_err(&["config", "check", &p(d, "p.toml")]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("identification.p_value_flag must be in 0..=1, got 5"),
        "{err}"
    );

    std::fs::write(d.join("good.toml"), "[source]\nkind = \"simulated\"\n").unwrap();
    let out = ok(&["config", "check", &p(d, "good.toml")]);
    assert!(out.contains("source simulated"), "{out}");
}

/// `--profile`, `--model` and `--force` are one argument group: the same help on every command
/// that takes them, and one refusal of `--force` without a profile.
#[test]
fn the_model_flags_read_the_same_on_every_command() {
    // the flag's line and its description, up to the next blank line
    fn entry(cmd: &str, page: &str, flag: &str) -> String {
        let start = page
            .find(&format!("      {flag}"))
            .unwrap_or_else(|| panic!("sesc {cmd} --help has no {flag}:\n{page}"));
        page[start..].split("\n\n").next().unwrap().to_string()
    }
    let commands = ["replay", "export", "metrics", "report"];
    let pages: Vec<String> = commands.iter().map(|c| ok(&[c, "--help"])).collect();
    for flag in ["--profile", "--model", "--force"] {
        let first = entry(commands[0], &pages[0], flag);
        for (cmd, page) in commands.iter().zip(&pages).skip(1) {
            assert_eq!(entry(cmd, page, flag), first, "sesc {cmd} {flag}");
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let rec = p(dir.path(), "any.jsonl");
    let (code, err) = sesc_err(&["export", &rec, "--force", "-o", &p(dir.path(), "x.csv")]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--force is about a profile"), "{err}");
    let (code, err) = sesc_err(&["metrics", &rec, "--force"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("are for --signal com"), "{err}");
}

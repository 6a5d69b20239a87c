//! `sesc export --format csv`: one row per 15 Hz tick with its header, the CoM columns equal to
//! `sesc replay`'s lines for the same ticks, the raw board stream row for row.

use std::collections::HashMap;
use std::process::Command;

fn sesc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sesc"))
}

fn ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn csv_rows_are_the_ticks_and_match_replay() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("s.jsonl");
    ok(sesc()
        .args(["simulate", "--seed", "7", "--postures", "2", "-o"])
        .arg(&rec));
    let csv = dir.path().join("ticks.csv");
    let board = dir.path().join("board.csv");
    ok(sesc()
        .arg("export")
        .arg(&rec)
        .args(["--format", "csv", "--model", "winter", "-o"])
        .arg(&csv)
        .arg("--board-csv")
        .arg(&board));
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 9 + 15 * 3 + 3);
    assert_eq!(&header[..4], &["t_s", "com_x_m", "com_y_m", "com_z_m"]);
    assert_eq!(header[9], "head_x_m");
    assert_eq!(header[9 + 15 * 3 - 1], "right_foot_z_m");
    assert_eq!(
        &header[9 + 15 * 3..],
        &["com_sd_x_mm", "com_sd_y_mm", "com_inferred"]
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.len() > 100);
    let mut by_t = HashMap::new();
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), header.len(), "row {i}");
        let t: f64 = r[0].parse().unwrap();
        if i > 0 {
            let prev: f64 = rows[i - 1][0].parse().unwrap();
            assert!((t - prev - 1.0 / 15.0).abs() < 1e-9, "one row per tick");
        }
        by_t.insert((t * 15.0).round() as i64, r.clone());
    }
    let replay = ok(sesc()
        .arg("replay")
        .arg(&rec)
        .args(["--model", "winter", "-o", "-"]));
    let mut matched = 0;
    for line in replay.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let k = (v["t"].as_f64().unwrap() * 15.0).round() as i64;
        let row = &by_t[&k];
        for i in 0..3 {
            let csv_v: f64 = row[1 + i].parse().unwrap();
            assert!((csv_v - v["com_m"][i].as_f64().unwrap()).abs() < 1e-6);
        }
        let ground: f64 = row[4].parse().unwrap();
        assert!((ground - v["com_m"][0].as_f64().unwrap()).abs() < 1e-6);
        // a literature table gives no sd; the inferred column follows the replay's field
        let n = row.len();
        assert!(row[n - 3].is_empty() && row[n - 2].is_empty(), "{row:?}");
        let inferred = v["inferred"].as_bool().unwrap_or(false);
        assert_eq!(row[n - 1], if inferred { "1" } else { "0" });
        if let Some(cop) = v["cop_board_mm"].as_array() {
            let x: f64 = row[6].parse().unwrap();
            assert!((x - cop[0].as_f64().unwrap()).abs() < 1e-3);
        }
        matched += 1;
    }
    assert!(matched > 100, "{matched}");
    let boards = std::fs::read_to_string(&rec)
        .unwrap()
        .lines()
        .filter(|l| l.contains("\"type\":\"board\""))
        .count();
    let board_text = std::fs::read_to_string(&board).unwrap();
    assert_eq!(
        board_text.lines().next().unwrap(),
        "t_s,tr_kg,br_kg,tl_kg,bl_kg,cop_x_mm,cop_y_mm"
    );
    assert_eq!(board_text.lines().count(), boards + 1);
}

#[test]
fn an_unwritable_output_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("s.jsonl");
    ok(sesc()
        .args(["simulate", "--seed", "7", "--postures", "1", "-o"])
        .arg(&rec));
    let out = sesc()
        .arg("export")
        .arg(&rec)
        .args(["-o", "/nonexistent-dir/x.csv"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent-dir/x.csv"));
}

/// The C3D's header and first frame against the CSV of the same recording (the full check,
/// every value read back by the independent ezc3d, is scripts/check_c3d.py).
#[test]
fn c3d_frames_are_the_csv_ticks() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("s.jsonl");
    ok(sesc()
        .args(["simulate", "--seed", "7", "--postures", "1", "-o"])
        .arg(&rec));
    let c3d = dir.path().join("s.c3d");
    let csv = dir.path().join("s.csv");
    for (format, out) in [("c3d", &c3d), ("csv", &csv)] {
        ok(sesc()
            .arg("export")
            .arg(&rec)
            .args(["--format", format, "--model", "winter", "-o"])
            .arg(out));
    }
    let bytes = std::fs::read(&c3d).unwrap();
    let word = |w: usize| u16::from_le_bytes([bytes[2 * w], bytes[2 * w + 1]]) as usize;
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(word(1), 17, "15 joints, CoM, CoP");
    assert_eq!(word(2), 4 * 6, "four loads, six samples per frame");
    assert_eq!(word(4) - word(3) + 1, rows.len(), "a frame per tick");
    let t0: f64 = rows[0][0].parse().unwrap();
    assert_eq!(
        word(3) - 1,
        (t0 * 15.0).round() as usize,
        "first frame = first tick"
    );
    assert_eq!(f32::from_le_bytes(bytes[20..24].try_into().unwrap()), 15.0);
    let data = (word(8) - 1) * 512;
    let f =
        |i: usize| f32::from_le_bytes(bytes[data + 4 * i..data + 4 * i + 4].try_into().unwrap());
    // Point 15 is the CoM (mm); the CSV has it in m, or empty where there is no pose.
    let com_x = rows[0][1];
    if com_x.is_empty() {
        assert_eq!(f(15 * 4 + 3), -1.0, "no CoM: residual −1");
    } else {
        let x: f64 = com_x.parse().unwrap();
        assert!((f(15 * 4) as f64 - x * 1000.0).abs() < 1e-3);
    }
    let params = String::from_utf8_lossy(&bytes[512..data]);
    assert!(params.contains("LEFT_SHOULDER") && params.contains("COM") && params.contains("TR"));
}

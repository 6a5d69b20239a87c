//! The accuracy table's code (`sesc::accuracy`, `examples/accuracy.rs`; docs/accuracy.md,
//! "Results") on a CI-sized run: two subjects (the CI seeds 2001, 2002) with short sessions,
//! exact and Kinect-like joints, no depth chain (that needs the forest and minutes per subject).
//! The table has its rows and columns, every cell of a column that ran is a mean ± sd, the
//! chain's are empty, the CSV has a line per figure; the SESC beats the Winter literature model
//! at every posture count; and the tracked-frames cache gives back the session it saved.

use sesc::accuracy::chain::{depth_chain_noise, load_tracked, save_tracked, TRACKER_DIGEST};
use sesc::accuracy::{AccuracyTable, Joints, Sessions, SubjectScores, COUNTS, METHODS};
use sesc::recording::Record;
use sesc::settings::AnalysisSettings;
use sesc::simulate::{simulate, NoiseConfig, SimulationConfig};

const SUBJECTS: [u64; 2] = [2001, 2002];
const POSTURES: usize = 24;

fn table() -> AccuracyTable {
    let settings = AnalysisSettings::default();
    let mut t = AccuracyTable::default();
    for (joints, noise) in [
        (Joints::Exact, depth_chain_noise()),
        (Joints::Kinect, NoiseConfig::kinect()),
    ] {
        for subject in SUBJECTS {
            let s = Sessions::simulated(subject, &noise, POSTURES, &settings, 10.0).unwrap();
            t.column_mut(joints).push(SubjectScores::of(subject, &s));
        }
    }
    t
}

fn index(name: &str) -> usize {
    METHODS.iter().position(|m| m.name == name).unwrap()
}

#[test]
fn the_table_has_its_rows_and_columns_and_the_sesc_beats_winter() {
    let t = table();
    let md = t.markdown("caption line", true);
    assert!(md.starts_with("caption line\n"), "{md}");
    let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| ")).collect();
    // header, the methods, the paper's two rows; then the appendix (header + a row per subject)
    // for each of the two columns that ran
    let main = 1 + METHODS.len() + 2;
    assert_eq!(rows.len(), main + 2 * (1 + SUBJECTS.len()), "{md}");
    let header: Vec<&str> = rows[0].split('|').map(str::trim).collect();
    // "", method, 3 joints × 3 counts, ""
    assert_eq!(
        header.len(),
        3 + Joints::ALL.len() * COUNTS.len(),
        "{}",
        rows[0]
    );
    for j in Joints::ALL {
        for n in COUNTS {
            let name = format!("{}, {n}", j.label());
            assert!(header.contains(&name.as_str()), "{name} in {}", rows[0]);
        }
    }
    for (mi, m) in METHODS.iter().enumerate() {
        let cells: Vec<&str> = rows[1 + mi].split('|').map(str::trim).collect();
        assert_eq!(cells[1], m.name);
        // exact and Kinect-like ran on both subjects: mean ± sd; the chain did not run: –
        for c in &cells[2..8] {
            let (a, b) = c
                .split_once(" ± ")
                .unwrap_or_else(|| panic!("{c} in {}", m.name));
            assert!(a.parse::<f64>().unwrap() > 0.0 && b.parse::<f64>().unwrap() >= 0.0);
        }
        assert!(cells[8..11].iter().all(|c| *c == "–"), "{:?}", cells);
    }
    assert!(rows[1 + METHODS.len()].contains("26.6") && rows[1 + METHODS.len()].contains("12.8"));

    // the SESC (default and paper) beats Winter for every subject at every count, both columns
    let winter = index("Winter (literature)");
    for j in [Joints::Exact, Joints::Kinect] {
        for (ci, n) in COUNTS.iter().enumerate() {
            let (w, wf) = t.totals(j, ci, winter);
            assert_eq!(wf, 0);
            for name in [
                "MAP + Huber + offset + trunk-orientation terms (default)",
                "LS (paper; --estimator paper)",
            ] {
                let (s, failed) = t.totals(j, ci, index(name));
                assert_eq!(failed, 0, "{name} failed, {j:?} at {n}");
                for (s, w) in s.iter().zip(&w) {
                    assert!(s < w, "{name} {s} mm vs Winter {w} mm, {j:?} at {n}");
                }
            }
        }
        // more postures are not worse for the default, on the mean (12 → 40; 40 here means
        // every posture of the short session)
        let (d12, _) = t.totals(
            j,
            0,
            index("MAP + Huber + offset + trunk-orientation terms (default)"),
        );
        let (d40, _) = t.totals(
            j,
            2,
            index("MAP + Huber + offset + trunk-orientation terms (default)"),
        );
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        assert!(mean(&d40) <= mean(&d12) * 1.1, "{d40:?} vs {d12:?}");
    }

    let csv = t.csv();
    let lines = 2 * SUBJECTS.len() * COUNTS.len() * METHODS.len();
    assert_eq!(csv.lines().count(), 1 + lines);
    for l in csv.lines().skip(1) {
        // the method's name is quoted (it may hold commas); every other field a number
        let parts: Vec<&str> = l.split('"').collect();
        assert_eq!(parts.len(), 3, "{l}");
        assert!(METHODS.iter().any(|m| m.name == parts[1]), "{l}");
        let rest = [parts[0], parts[2]].concat();
        let fields: Vec<&str> = rest.split(',').collect();
        assert_eq!(fields.len(), 10, "{l}");
        assert!(fields[0] == "exact" || fields[0] == "kinect", "{l}");
        for f in fields[1..].iter().filter(|f| !f.is_empty()) {
            assert!(f.parse::<f64>().is_ok(), "{f} in {l}");
        }
    }
}

#[test]
fn the_tracked_frames_cache_gives_back_what_it_saved() {
    let settings = AnalysisSettings::default();
    let config = |seed: u64| {
        let mut c = SimulationConfig::new(seed);
        c.subject_seed = 2001;
        c.postures = 14;
        c.noise = NoiseConfig::kinect();
        c
    };
    let (cc, vc) = (config(2001), config(102_001));
    let (cal, val) = (simulate(&cc).unwrap(), simulate(&vc).unwrap());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cal.txt");
    save_tracked(&path, &cal, &cal).unwrap();
    let back = load_tracked(&path, &cal).expect("the saved frames fit their session");
    // another session's frames do not fit
    assert!(load_tracked(&path, &val).is_none());
    // nor the same times with one true joint moved (another simulation of the session)
    let mut moved = cal.clone();
    if let Some(Record::Skeleton(f)) = moved
        .records
        .iter_mut()
        .find(|r| matches!(r, Record::Skeleton(_)))
    {
        f.joints[0].as_mut().unwrap()[0] += 1e-9;
    }
    assert!(load_tracked(&path, &moved).is_none());
    // nor a file saved by another build of the tracker, nor one without the header (older)
    let text = std::fs::read_to_string(&path).unwrap();
    let (header, frames) = text.split_once('\n').unwrap();
    assert!(header.contains(TRACKER_DIGEST), "{header}");
    let other = dir.path().join("other.txt");
    std::fs::write(&other, text.replace(TRACKER_DIGEST, "0123456789abcdef")).unwrap();
    assert!(load_tracked(&other, &cal).is_none());
    std::fs::write(&other, frames).unwrap();
    assert!(load_tracked(&other, &cal).is_none());
    let a = SubjectScores::of(
        2001,
        &Sessions::of((&cc, &cal), (&vc, &val), &settings, 10.0).unwrap(),
    );
    let b = SubjectScores::of(
        2001,
        &Sessions::of((&cc, &back), (&vc, &val), &settings, 10.0).unwrap(),
    );
    assert_eq!(a.found, b.found);
    let default = index("MAP + Huber + offset + trunk-orientation terms (default)");
    for ci in 0..COUNTS.len() {
        let (x, y) = (
            a.scores[ci][default].unwrap(),
            b.scores[ci][default].unwrap(),
        );
        assert_eq!(x.total_mm, y.total_mm);
    }
}

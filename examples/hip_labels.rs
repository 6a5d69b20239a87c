//! Why a tracked hip sits too high (issue 13, subject 3502): one session of the chain
//! (`sesc::accuracy::chain`) rendered and tracked as `tracker_chain` does, and per frame each
//! hip's height error (m, along the board's up, tracked − true) split into
//!
//! - `forest raw`: the joint stage on the forest's labels with the forest's offsets (what the
//!   fitter gets);
//! - `oracle raw`: the joint stage on the oracle's labels (`depth_tracker::truth`, the true
//!   capsules of the same pose) of the same pixels, with the oracle's offsets: the joint step's
//!   own error with perfect labels;
//! - `label shift`: the forest's hip part centre minus the oracle's (no offsets): how far the
//!   forest's hip labels alone move the centre;
//! - `fitted`: the fitter's output;
//!
//! beside it the knees' height errors (the forest's raw estimate, the fitted knee), which the
//! fit's thighs join to the hips, the fitted hips' tilt along the trunk's up (hips' midpoint
//! to neck, as the hips' hold measures it) against the true one's, and the fitted neck's
//! error along the true hips' line;
//!
//! and what the forest's hip pixels are by the oracle (the shares of its labels), over the
//! warm-up (the first 2 s of tracking) and then per posture hold.
//!
//! ```text
//! cargo run --release --example hip_labels -- FOREST_DIR [--subject N] [--session 11|12] \
//!     [--postures N] [--forest-cache DIR] [--holds K]
//! ```

use std::collections::BTreeMap;
use std::sync::Arc;

use depth_tracker::joints::{estimate_joints, JointConfig, LabelledPoint};
use depth_tracker::parts::BodyPart;
use depth_tracker::{Forest, Tracker, TrackerSettings};
use sesc::recording::Record;
use sesc::simulate::simulate;

#[derive(Default, Clone)]
struct Acc {
    n: usize,
    sums: BTreeMap<&'static str, f64>,
    labels: [BTreeMap<&'static str, f64>; 2],
}

impl Acc {
    fn add(&mut self, k: &'static str, v: f64) {
        if v.is_finite() {
            *self.sums.entry(k).or_default() += v;
        }
    }
    fn mean(&self, k: &str) -> f64 {
        self.sums.get(k).copied().unwrap_or(f64::NAN) / self.n.max(1) as f64
    }
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn main() {
    let mut forest_dir: Option<String> = None;
    let (mut subject, mut session, mut postures) = (3502u64, 11u64, 20usize);
    let mut cache: Option<String> = None;
    let mut holds = usize::MAX;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut num = |name: &str| -> u64 {
            it.next()
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("{name} N"))
        };
        match a.as_str() {
            "--subject" => subject = num("--subject"),
            "--session" => session = num("--session"),
            "--postures" => postures = num("--postures") as usize,
            "--holds" => holds = num("--holds") as usize,
            "--forest-cache" => cache = it.next(),
            _ => forest_dir = Some(a),
        }
    }
    let forest_dir = std::path::PathBuf::from(forest_dir.expect("FOREST_DIR"));
    let forest = Arc::new(
        match &cache {
            Some(c) => {
                Forest::load_dir_cached(&forest_dir, &depth_tracker::forest::TreeCache::new(c))
            }
            None => Forest::load_dir(&forest_dir),
        }
        .expect("forest"),
    );
    let config = sesc::accuracy::chain::config(session, subject, postures);
    let s = simulate(&config).expect("simulation");
    let options = sesc::accuracy::chain::render_options(&s).expect("camera pose");
    let g = options.gravity_mps2;
    let gn = dot(g, g).sqrt();
    let up = [-g[0] / gn, -g[1] / gn, -g[2] / gn];
    let oracle_config = JointConfig::default();
    let forest_config = JointConfig::for_forest();
    let mut tracker = Tracker::new(forest.clone(), TrackerSettings::default());
    tracker.push_accel(g);
    let holds_t: Vec<(usize, String, f64, f64)> = s
        .truth
        .postures
        .iter()
        .map(|p| (p.index, p.label.clone(), p.t_start, p.t_end))
        .collect();
    // bins: 0 = warm-up (first 2 s tracked), 1.. = the holds in order
    let mut bins: Vec<Acc> = vec![Acc::default(); holds_t.len() + 1];
    let mut first_t: Option<f64> = None;
    let (lh, rh) = (
        kinect_v1::render::Joint::LeftHip as usize,
        kinect_v1::render::Joint::RightHip as usize,
    );
    let hip_parts = [BodyPart::LeftHip, BodyPart::RightHip];
    let mut k = 0u64;
    let mut yaw_deg = Vec::new();
    for r in &s.records {
        let Record::Skeleton(f) = r else { continue };
        k += 1;
        let Some((pose, raw)) = sesc::accuracy::chain::depth_of(k, f, &options) else {
            continue;
        };
        let t = tracker.track(&raw, f.t);
        let Some(est) = t.skeleton.as_ref() else {
            continue;
        };
        let t0 = *first_t.get_or_insert(f.t);
        let bin = if f.t - t0 < 2.0 {
            0
        } else if let Some(h) = holds_t
            .iter()
            .position(|(_, _, a, b)| f.t >= *a + 0.5 && f.t <= *b - 0.2)
        {
            if h >= holds {
                continue;
            }
            h + 1
        } else {
            continue;
        };
        let points: &[LabelledPoint] = tracker.last_points();
        let oracle: Vec<LabelledPoint> = points
            .iter()
            .filter_map(|p| {
                let q = p.point_m.map(f64::from);
                depth_tracker::truth::oracle_part(&pose, &options.shape, q).map(|part| {
                    LabelledPoint {
                        point_m: p.point_m,
                        part,
                    }
                })
            })
            .collect();
        let forest_raw = estimate_joints(points, &forest_config);
        let oracle_raw = estimate_joints(&oracle, &oracle_config);
        let b = &mut bins[bin];
        b.n += 1;
        // the tilt as the hips' hold measures it: along the trunk's up (hips' midpoint to
        // neck), tracked on the fitted joints, against the same on the true ones; and the
        // neck's lateral error (which turns the tracked trunk's up)
        let neck = kinect_v1::render::Joint::Neck as usize;
        let trunk_tilt = |j: &[[f64; 3]; 3]| {
            let m = [0, 1, 2].map(|i| 0.5 * (j[0][i] + j[1][i]));
            let u = sub(j[2], m);
            let n = dot(u, u).sqrt();
            1000.0 * dot(sub(j[1], j[0]), u) / n
        };
        let true_tilt = trunk_tilt(&[pose.joints[lh], pose.joints[rh], pose.joints[neck]]);
        if let (Some(l), Some(r), Some(n)) = (est.joints[lh], est.joints[rh], est.joints[neck]) {
            b.add(
                "R−L fitted along the trunk",
                trunk_tilt(&[l, r, n]) - true_tilt,
            );
            let lat = sub(pose.joints[rh], pose.joints[lh]);
            let ln = dot(lat, lat).sqrt();
            b.add(
                "neck lateral",
                1000.0 * dot(sub(n, pose.joints[neck]), lat) / ln,
            );
        }
        let lat = sub(pose.joints[rh], pose.joints[lh]);
        let lat_h = sub(
            lat,
            [
                up[0] * dot(lat, up),
                up[1] * dot(lat, up),
                up[2] * dot(lat, up),
            ],
        );
        // the hips' line against the camera's x axis, in the floor's plane
        yaw_deg.push((lat_h[2]).atan2(lat_h[0]).to_degrees());
        // the knees too: the fit's thighs join them to the hips
        for (j, raw_name, fit_name) in [
            (
                kinect_v1::render::Joint::LeftKnee as usize,
                "L knee raw",
                "L knee fitted",
            ),
            (
                kinect_v1::render::Joint::RightKnee as usize,
                "R knee raw",
                "R knee fitted",
            ),
        ] {
            let truth = pose.joints[j];
            let h = |p: [f64; 3]| 1000.0 * dot(sub(p, truth), up);
            if let Some(e) = forest_raw.joints[j] {
                b.add(raw_name, h(e.position_m));
            }
            if let Some(p) = est.joints[j] {
                b.add(fit_name, h(p));
            }
        }
        for (side, (&j, part)) in [lh, rh].iter().zip(hip_parts).enumerate() {
            let truth = pose.joints[j];
            let h = |p: [f64; 3]| 1000.0 * dot(sub(p, truth), up);
            let name = |what: &'static str| -> &'static str {
                // leak-free fixed names
                match (side, what) {
                    (0, "forest") => "L forest raw",
                    (0, "oracle") => "L oracle raw",
                    (0, "shift") => "L label shift",
                    (0, "fitted") => "L fitted",
                    (0, "fc") => "L forest centre",
                    (0, "oc") => "L oracle centre",
                    (1, "forest") => "R forest raw",
                    (1, "oracle") => "R oracle raw",
                    (1, "shift") => "R label shift",
                    (1, "fitted") => "R fitted",
                    (1, "fc") => "R forest centre",
                    _ => "R oracle centre",
                }
            };
            if let Some(e) = forest_raw.joints[j] {
                b.add(name("forest"), h(e.position_m));
            }
            if let Some(e) = oracle_raw.joints[j] {
                b.add(name("oracle"), h(e.position_m));
            }
            if let (Some(fc), Some(oc)) = (
                forest_raw.parts[part as usize],
                oracle_raw.parts[part as usize],
            ) {
                b.add(name("shift"), h(fc.centre_m) - h(oc.centre_m));
                b.add(name("fc"), h(fc.centre_m));
                b.add(name("oc"), h(oc.centre_m));
            }
            if let Some(p) = est.joints[j] {
                b.add(name("fitted"), h(p));
            }
            // what the forest's pixels of this hip are by the oracle (area-weighted shares)
            let mut total = 0.0;
            let mut shares: BTreeMap<&'static str, f64> = BTreeMap::new();
            for p in points.iter().filter(|p| p.part == part) {
                let q = p.point_m.map(f64::from);
                let w = q[2] * q[2];
                total += w;
                let o = depth_tracker::truth::oracle_part(&pose, &options.shape, q)
                    .map_or("none", BodyPart::pcl_name);
                *shares.entry(o).or_default() += w;
            }
            for (o, w) in shares {
                *b.labels[side].entry(o).or_default() += w / total.max(1e-12);
            }
        }
    }
    let yaw = {
        let mut v = yaw_deg.clone();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    println!(
        "subject {subject}, session {session}: hips' height error along the board's up, tracked − \
         true, mm, mean over the frames (the hips' line {yaw:.0}° from the camera's x in the floor's plane)\n"
    );
    let cols = [
        "L forest raw",
        "R forest raw",
        "L oracle raw",
        "R oracle raw",
        "L label shift",
        "R label shift",
        "L forest centre",
        "R forest centre",
        "L oracle centre",
        "R oracle centre",
        "L fitted",
        "R fitted",
        "L knee raw",
        "R knee raw",
        "L knee fitted",
        "R knee fitted",
        "R−L fitted along the trunk",
        "neck lateral",
    ];
    println!(
        "| bin | frames | {} | R−L forest raw | R−L oracle raw | R−L fitted |",
        cols.join(" | ")
    );
    println!("|---|---|{}---|---|---|", "---|".repeat(cols.len()));
    for (i, b) in bins.iter().enumerate() {
        if b.n == 0 {
            continue;
        }
        let name = if i == 0 {
            "warm-up (2 s)".to_string()
        } else {
            let (idx, label, _, _) = &holds_t[i - 1];
            format!("{idx} {label}")
        };
        let cells: Vec<String> = cols.iter().map(|c| format!("{:.0}", b.mean(c))).collect();
        println!(
            "| {name} | {} | {} | {:.0} | {:.0} | {:.0} |",
            b.n,
            cells.join(" | "),
            b.mean("R forest raw") - b.mean("L forest raw"),
            b.mean("R oracle raw") - b.mean("L oracle raw"),
            b.mean("R fitted") - b.mean("L fitted"),
        );
    }
    println!("\nThe forest's hip pixels by the oracle's labels (mean share per frame, ≥ 3 %):\n");
    println!("| bin | left hip's pixels | right hip's pixels |");
    println!("|---|---|---|");
    for (i, b) in bins.iter().enumerate() {
        if b.n == 0 {
            continue;
        }
        let name = if i == 0 {
            "warm-up".to_string()
        } else {
            format!("{}", holds_t[i - 1].0)
        };
        let shares = |m: &BTreeMap<&'static str, f64>| {
            let mut v: Vec<(&str, f64)> = m.iter().map(|(k, w)| (*k, w / b.n as f64)).collect();
            v.sort_by(|a, b| b.1.total_cmp(&a.1));
            v.iter()
                .filter(|(_, w)| *w >= 0.03)
                .map(|(k, w)| format!("{k} {:.0} %", 100.0 * w))
                .collect::<Vec<_>>()
                .join(", ")
        };
        println!(
            "| {name} | {} | {} |",
            shares(&b.labels[0]),
            shares(&b.labels[1])
        );
    }
}

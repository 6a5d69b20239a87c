//! The report's section on the subject's guided assessments (docs/assessments.md): the latest
//! limits-of-stability polygon and the trends of the key measures, from the store.

use std::fmt::Write;
use std::path::Path;

use sesc::store::{AssessmentRecord, Store};

use super::report::{esc, trend_plot};

/// The measures whose trend the report draws: (name, title).
const TRENDS: [(&str, &str); 5] = [
    (
        "romberg.firm.cop.mean_velocity_ML_AND_AP",
        "Romberg quotient, CoP mean velocity",
    ),
    (
        "eo_firm.cop.mean_velocity_ML_AND_AP",
        "CoP mean velocity, eyes open",
    ),
    ("los.area_mm2", "Limits of stability, area"),
    (
        "los.mean_excursion_pct_support",
        "Limits of stability, mean excursion",
    ),
    ("right_share_pct", "Weight on the right"),
];

fn value(a: &AssessmentRecord, name: &str) -> Option<(f64, String)> {
    let m = a.assessment.measures["values"].get(name)?;
    Some((m["value"].as_f64()?, m["unit"].as_str()?.to_string()))
}

/// The LoS polygon (mm) as an SVG, the board frame's x to the right and y (anterior) up.
fn los_svg(a: &AssessmentRecord) -> Option<String> {
    let pts: Vec<[f64; 2]> = a.assessment.measures["los_polygon_mm"]
        .as_array()?
        .iter()
        .filter_map(|p| Some([p[0].as_f64()?, p[1].as_f64()?]))
        .collect();
    if pts.len() != 8 {
        return None;
    }
    let r = pts
        .iter()
        .map(|p| p[0].hypot(p[1]))
        .fold(50.0_f64, f64::max)
        * 1.15;
    let (size, c) = (260.0, 130.0);
    let s = c / r;
    let points: Vec<String> = pts
        .iter()
        .map(|p| format!("{:.1},{:.1}", c + p[0] * s, c - p[1] * s))
        .collect();
    let mut svg = format!(
        "<svg id=\"los-polygon\" data-assessment=\"{}\" xmlns=\"http://www.w3.org/2000/svg\" \
width=\"{size}\" height=\"{size}\" viewBox=\"0 0 {size} {size}\"><title>Limits of stability \
(CoM excursion, mm)</title><line x1=\"0\" y1=\"{c}\" x2=\"{size}\" y2=\"{c}\" stroke=\"#ccc\"/>\
<line x1=\"{c}\" y1=\"0\" x2=\"{c}\" y2=\"{size}\" stroke=\"#ccc\"/><text x=\"{}\" y=\"12\" \
font-size=\"10\">forward</text><text x=\"{}\" y=\"{}\" font-size=\"10\">right</text>",
        a.id,
        c + 4.0,
        size - 30.0,
        c - 4.0
    );
    let _ = write!(
        svg,
        "<polygon points=\"{}\" fill=\"#1f77b433\" stroke=\"#1f77b4\"/>",
        points.join(" ")
    );
    let _ = write!(
        svg,
        "<text x=\"4\" y=\"{}\" font-size=\"10\">{:.0} mm from the centre to the edge</text></svg>",
        size - 4.0,
        r
    );
    Some(svg)
}

/// The section for `subject` from the store at `store_path` (a note when it cannot be read).
pub fn section(store_path: &Path, subject: &str) -> String {
    let mut html = String::from("<h2>Guided assessments</h2>");
    let list = match Store::open_read_only(store_path).and_then(|s| s.assessments(subject, None)) {
        Ok(l) => l,
        Err(e) => {
            let _ = write!(html, "<p id=\"no-assessments\">{}</p>", esc(&e.to_string()));
            return html;
        }
    };
    if list.is_empty() {
        let _ = write!(
            html,
            "<p id=\"no-assessments\">No guided assessment of {} is stored.</p>",
            esc(subject)
        );
        return html;
    }
    html.push_str(
        "<table class=\"assessments\"><tr><th>id</th><th>started at</th><th>kind</th></tr>",
    );
    for a in &list {
        let _ = write!(
            html,
            "<tr><td>{}</td><td>{}</td><td>{}</td></tr>",
            a.id,
            esc(&a.assessment.started_at),
            esc(&a.assessment.kind)
        );
    }
    html.push_str("</table>");
    if let Some(svg) = list
        .iter()
        .rev()
        .find(|a| a.assessment.kind == "limits_of_stability")
        .and_then(los_svg)
    {
        html.push_str("<h3>Limits of stability (the latest)</h3>");
        html.push_str(&svg);
    }
    for (name, title) in TRENDS {
        let series: Vec<(String, Option<f64>, String)> = list
            .iter()
            .filter_map(|a| value(a, name).map(|(v, u)| (a.id.to_string(), Some(v), u)))
            .collect();
        if series.is_empty() {
            continue;
        }
        let unit = series[0].2.clone();
        let points: Vec<(String, Option<f64>)> =
            series.into_iter().map(|(id, v, _)| (id, v)).collect();
        html.push_str(&trend_plot(name, title, &unit, &points));
    }
    html.push_str("<p>Definitions: docs/assessments.md.</p>");
    html
}

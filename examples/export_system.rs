//! Writes D and Y of simulated calibration sessions to tests/fixtures/identification/, so that
//! `scripts/make_identification_fixture.py` can compute the statistics independently on the same
//! postures (`cargo run --release --example export_system`).

use sesc::analysis::process_records;
use sesc::body::{ModelKind, SescModel};
use sesc::identify::configuration_matrix;
use sesc::posture::find_static_postures;
use sesc::settings::AnalysisSettings;
use sesc::simulate::{simulate, SimulationConfig};

fn main() {
    let settings = AnalysisSettings::default();
    let cases = [
        ("system_reduced_seed1", 1, SescModel::REDUCED),
        (
            "system_per_side_offset_seed2",
            2,
            SescModel::new(ModelKind::PerSide, true),
        ),
    ];
    for (name, seed, model) in cases {
        let s = simulate(&SimulationConfig::new(seed)).expect("simulation");
        let p = process_records(
            name,
            s.header,
            s.records.into_iter().map(Ok),
            &settings.signal,
            settings.camera.pose_in_board,
        )
        .expect("pipeline");
        let postures =
            find_static_postures(&p.ticks, settings.signal.rate_hz, &settings.static_posture)
                .postures;
        let (d, y) = configuration_matrix(&postures, &model);
        let rows: Vec<Vec<f64>> = (0..d.nrows())
            .map(|i| d.row(i).iter().copied().collect())
            .collect();
        let json = serde_json::json!({ "model": model, "postures": postures.len(), "d": rows, "y": y.as_slice() });
        let path = format!("tests/fixtures/identification/{name}.json");
        std::fs::write(&path, serde_json::to_string(&json).unwrap() + "\n").unwrap();
        println!(
            "{path}: {} postures, D {}x{}",
            postures.len(),
            d.nrows(),
            d.ncols()
        );
    }
}

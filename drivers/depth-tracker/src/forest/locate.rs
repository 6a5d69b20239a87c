//! Finding the shared copy of the forest for tests, benches and examples (`testkit` feature):
//! never a machine-specific path.

use std::path::{Path, PathBuf};

use super::{Forest, FOREST_FILES};

/// The shared forest ([`locate_shared_forest`]) for tests, benches and examples, loaded once
/// per process. `None` (after a note on stderr) when it is absent; a panic when it is absent and
/// `CI=true`, since a test that needs the forest must then fail, not skip.
pub fn shared_forest_for_tests() -> Option<std::sync::Arc<Forest>> {
    static FOREST: std::sync::OnceLock<Option<std::sync::Arc<Forest>>> = std::sync::OnceLock::new();
    let forest = FOREST.get_or_init(|| {
        let dir = locate_shared_forest()?;
        let t0 = std::time::Instant::now();
        let f = Forest::load_dir(&dir).expect("loading the shared forest");
        eprintln!("loaded the forest in {:.1} s", t0.elapsed().as_secs_f64());
        Some(std::sync::Arc::new(f))
    });
    if forest.is_none() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "the PCL forest is required on CI (shared/models/pcl-people-forest beside the workspace, or SESC_FOREST_DIR)"
        );
        eprintln!("note: PCL forest not found, test skipped (set SESC_FOREST_DIR)");
    }
    forest.clone()
}

/// The directory of the shared PCL forest: `$SESC_FOREST_DIR`, else the first
/// `shared/models/pcl-people-forest` found walking up from `CARGO_MANIFEST_DIR` (run time,
/// else build time): the `shared/` folder beside the workspace. Only a directory holding the
/// first tree file counts.
pub fn locate_shared_forest() -> Option<PathBuf> {
    let manifest = std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    locate_forest_from(
        std::env::var_os("SESC_FOREST_DIR").map(PathBuf::from),
        &manifest,
    )
}

/// [`locate_shared_forest`] with its inputs explicit (testable without touching the process
/// environment).
pub(super) fn locate_forest_from(env_dir: Option<PathBuf>, start: &Path) -> Option<PathBuf> {
    let has_forest = |d: &Path| d.join(FOREST_FILES[0]).is_file();
    env_dir.filter(|d| has_forest(d)).or_else(|| {
        start
            .ancestors()
            .map(|d| d.join("shared/models/pcl-people-forest"))
            .find(|d| has_forest(d))
    })
}

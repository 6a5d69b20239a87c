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

/// The directory of the shared PCL forest for tests, benches and examples:
/// `$SESC_FOREST_DIR`, else `../shared/models/pcl-people-forest` beside the workspace root
/// (this crate's `CARGO_MANIFEST_DIR` + `../..`, fixed at build time); only a directory holding
/// the first tree file counts. No machine-specific path: the daemon finds the forest only
/// through its configuration (`kinect.forest_dir`).
pub fn locate_shared_forest() -> Option<PathBuf> {
    let workspace_root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    locate_forest_from(
        std::env::var_os("SESC_FOREST_DIR").map(PathBuf::from),
        &workspace_root,
    )
}

/// [`locate_shared_forest`] with its inputs explicit (testable without touching the process
/// environment).
pub(super) fn locate_forest_from(
    env_dir: Option<PathBuf>,
    workspace_root: &Path,
) -> Option<PathBuf> {
    let has_forest = |d: &Path| d.join(FOREST_FILES[0]).is_file();
    env_dir.filter(|d| has_forest(d)).or_else(|| {
        let sibling = workspace_root.join("../shared/models/pcl-people-forest");
        has_forest(&sibling).then_some(sibling)
    })
}

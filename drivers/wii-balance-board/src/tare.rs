//! Tare (zero offsets): the average of each sensor over 2 s of the empty board, kept per board by
//! its Bluetooth address.

use std::collections::BTreeMap;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Zero offsets of one board, in kg after the factory calibration, TR, BR, TL, BL.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tare {
    /// Offsets subtracted from every sample.
    pub offsets_kg: [f64; 4],
    /// Samples averaged.
    pub samples: u32,
    /// When it was taken, seconds since the UNIX epoch.
    pub taken_unix_s: u64,
}

impl Tare {
    /// No offsets.
    pub const ZERO: Tare = Tare {
        offsets_kg: [0.0; 4],
        samples: 0,
        taken_unix_s: 0,
    };

    /// `kg − offsets`.
    pub fn apply(&self, kg: [f64; 4]) -> [f64; 4] {
        std::array::from_fn(|i| kg[i] - self.offsets_kg[i])
    }
}

/// Tare errors.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TareError {
    /// The board carried too much load for an empty board.
    #[error("board not empty: {total_kg:.2} kg in total")]
    NotEmpty {
        /// Mean total load.
        total_kg: f64,
    },
    /// The load moved too much during the period.
    #[error("load not steady: total varied by {range_kg:.2} kg")]
    Unsteady {
        /// max − min of the total.
        range_kg: f64,
    },
    /// Too few samples arrived during the period.
    #[error("only {0} samples during the tare period")]
    TooFewSamples(u32),
    /// The store failed.
    #[error("tare store: {0}")]
    Store(String),
}

/// How a tare is taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TareConfig {
    /// Averaging period (Nintendo: 2 s).
    pub duration: Duration,
    /// Fewest samples for a valid tare.
    pub min_samples: u32,
    /// Largest |mean total| accepted as "empty" (factory offsets stay within a few kg).
    pub max_total_kg: f64,
    /// Largest max − min of the total during the period.
    pub max_range_kg: f64,
}

impl Default for TareConfig {
    fn default() -> Self {
        Self {
            duration: Duration::from_secs(2),
            min_samples: 20,
            max_total_kg: 10.0,
            max_range_kg: 2.0,
        }
    }
}

/// Averages samples over [`TareConfig::duration`], starting at the first sample pushed.
#[derive(Debug, Clone)]
pub struct TareAccumulator {
    config: TareConfig,
    start: Option<Instant>,
    sum: [f64; 4],
    n: u32,
    min_total: f64,
    max_total: f64,
}

impl TareAccumulator {
    /// A new, empty accumulator.
    pub fn new(config: TareConfig) -> Self {
        Self {
            config,
            start: None,
            sum: [0.0; 4],
            n: 0,
            min_total: f64::INFINITY,
            max_total: f64::NEG_INFINITY,
        }
    }

    /// Adds one sample (calibrated kg, before tare). Returns the outcome once a sample arrives
    /// at or after `duration` from the first one (that sample is not included).
    pub fn push(&mut self, at: Instant, kg: [f64; 4]) -> Option<Result<Tare, TareError>> {
        let start = *self.start.get_or_insert(at);
        if at.saturating_duration_since(start) >= self.config.duration {
            return Some(self.finish());
        }
        if kg.iter().all(|k| k.is_finite()) {
            for (s, k) in self.sum.iter_mut().zip(kg) {
                *s += k;
            }
            let total: f64 = kg.iter().sum();
            self.min_total = self.min_total.min(total);
            self.max_total = self.max_total.max(total);
            self.n += 1;
        }
        None
    }

    fn finish(&self) -> Result<Tare, TareError> {
        if self.n < self.config.min_samples.max(1) {
            return Err(TareError::TooFewSamples(self.n));
        }
        let offsets_kg = self.sum.map(|s| s / f64::from(self.n));
        let total: f64 = offsets_kg.iter().sum();
        if total.abs() > self.config.max_total_kg {
            return Err(TareError::NotEmpty { total_kg: total });
        }
        let range = self.max_total - self.min_total;
        if range > self.config.max_range_kg {
            return Err(TareError::Unsteady { range_kg: range });
        }
        Ok(Tare {
            offsets_kg,
            samples: self.n,
            taken_unix_s: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0),
        })
    }
}

/// The canonical form of a Bluetooth address used as a store key: trimmed, upper case.
pub fn normalize_address(address: &str) -> String {
    address.trim().to_ascii_uppercase()
}

/// Where tares are kept, keyed by board address.
pub trait TareStore: Send {
    /// The stored tare of `address`, if any.
    fn load(&mut self, address: &str) -> Result<Option<Tare>, TareError>;
    /// Stores (replaces) the tare of `address`.
    fn save(&mut self, address: &str, tare: &Tare) -> Result<(), TareError>;
}

/// An in-memory store; clones share the same map (handy in tests).
#[derive(Debug, Clone, Default)]
pub struct MemoryTareStore {
    map: Arc<Mutex<HashMap<String, Tare>>>,
}

impl MemoryTareStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }
}

impl TareStore for MemoryTareStore {
    fn load(&mut self, address: &str) -> Result<Option<Tare>, TareError> {
        let map = self
            .map
            .lock()
            .map_err(|e| TareError::Store(e.to_string()))?;
        Ok(map.get(&normalize_address(address)).copied())
    }
    fn save(&mut self, address: &str, tare: &Tare) -> Result<(), TareError> {
        let mut map = self
            .map
            .lock()
            .map_err(|e| TareError::Store(e.to_string()))?;
        map.insert(normalize_address(address), *tare);
        Ok(())
    }
}

#[derive(Debug, Default, Serialize, Deserialize)]
struct TareFile {
    version: u32,
    boards: BTreeMap<String, Tare>,
}

/// A JSON file: `{"version":1,"boards":{"00:1F:C5:..":{"offsets_kg":[..],"samples":..,
/// "taken_unix_s":..}}}`. Written atomically (temporary file + rename).
#[derive(Debug, Clone)]
pub struct JsonTareStore {
    path: PathBuf,
}

impl JsonTareStore {
    /// A store at `path` (created on the first save).
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self { path: path.into() }
    }

    /// The file path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn read(&self) -> Result<TareFile, TareError> {
        // opening a named pipe for reading would wait for a writer: the driver thread would hang
        if let Ok(meta) = std::fs::metadata(&self.path) {
            if !meta.is_file() {
                return Err(TareError::Store(format!(
                    "{}: not a regular file (a directory or a named pipe?)",
                    self.path.display()
                )));
            }
        }
        match std::fs::read_to_string(&self.path) {
            Ok(text) => serde_json::from_str(&text)
                .map_err(|e| TareError::Store(format!("{}: {e}", self.path.display()))),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(TareFile {
                version: 1,
                ..TareFile::default()
            }),
            Err(e) => Err(TareError::Store(format!("{}: {e}", self.path.display()))),
        }
    }
}

impl TareStore for JsonTareStore {
    fn load(&mut self, address: &str) -> Result<Option<Tare>, TareError> {
        Ok(self
            .read()?
            .boards
            .get(&normalize_address(address))
            .copied())
    }

    fn save(&mut self, address: &str, tare: &Tare) -> Result<(), TareError> {
        let mut file = self.read()?;
        file.version = 1;
        file.boards.insert(normalize_address(address), *tare);
        let text =
            serde_json::to_string_pretty(&file).map_err(|e| TareError::Store(e.to_string()))?;
        let err = |e: std::io::Error| TareError::Store(format!("{}: {e}", self.path.display()));
        if let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(err)?;
        }
        let tmp = self.path.with_extension("json.tmp");
        std::fs::write(&tmp, text + "\n").map_err(err)?;
        std::fs::rename(&tmp, &self.path).map_err(err)?;
        Ok(())
    }
}

#[cfg(test)]
// Loops over the four sensors index several arrays at once.
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    fn feed(
        acc: &mut TareAccumulator,
        t0: Instant,
        hz: f64,
        secs: f64,
        kg: impl Fn(u32) -> [f64; 4],
    ) -> Option<Result<Tare, TareError>> {
        let n = (hz * secs) as u32;
        for i in 0..=n + 1 {
            let at = t0 + Duration::from_secs_f64(f64::from(i) / hz);
            if let Some(r) = acc.push(at, kg(i)) {
                return Some(r);
            }
        }
        None
    }

    #[test]
    fn averages_two_seconds_of_the_empty_board() {
        let mut acc = TareAccumulator::new(TareConfig::default());
        let t0 = Instant::now();
        let wobble = |i: u32| if i.is_multiple_of(2) { 0.02 } else { -0.02 };
        let r = feed(&mut acc, t0, 100.0, 2.0, |i| {
            [0.5 + wobble(i), -1.25, 0.0, 2.0 - wobble(i)]
        })
        .expect("done after 2 s")
        .unwrap();
        assert_eq!(r.samples, 200);
        let want = [0.5, -1.25, 0.0, 2.0];
        for s in 0..4 {
            assert!(
                (r.offsets_kg[s] - want[s]).abs() < 1e-9,
                "{:?}",
                r.offsets_kg
            );
        }
        assert_eq!(r.apply([0.5, -1.25, 0.0, 2.0]), [0.0; 4]);
    }

    #[test]
    fn refuses_a_loaded_or_moving_board_or_too_few_samples() {
        let t0 = Instant::now();
        let mut acc = TareAccumulator::new(TareConfig::default());
        let r = feed(&mut acc, t0, 100.0, 2.0, |_| [18.0; 4]).unwrap();
        assert!(matches!(r, Err(TareError::NotEmpty { .. })));
        let mut acc = TareAccumulator::new(TareConfig::default());
        let r = feed(&mut acc, t0, 100.0, 2.0, |i| {
            [if i % 50 < 25 { 2.0 } else { -2.0 }, 0.0, 0.0, 0.0]
        })
        .unwrap();
        assert!(matches!(r, Err(TareError::Unsteady { .. })));
        let mut acc = TareAccumulator::new(TareConfig::default());
        let r = feed(&mut acc, t0, 5.0, 2.0, |_| [0.0; 4]).unwrap();
        assert_eq!(r, Err(TareError::TooFewSamples(10)));
    }

    #[test]
    fn json_store_round_trips_per_address() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/tare.json");
        let mut store = JsonTareStore::new(&path);
        assert_eq!(store.load("00:1f:c5:aa:bb:cc").unwrap(), None);
        let a = Tare {
            offsets_kg: [0.1, 0.2, -0.3, 0.4],
            samples: 200,
            taken_unix_s: 5,
        };
        let b = Tare {
            offsets_kg: [1.0; 4],
            samples: 180,
            taken_unix_s: 6,
        };
        store.save("00:1f:c5:aa:bb:cc", &a).unwrap();
        store.save("00:1F:C5:11:22:33", &b).unwrap();
        let mut again = JsonTareStore::new(&path);
        assert_eq!(again.load("00:1F:C5:AA:BB:CC").unwrap(), Some(a));
        assert_eq!(again.load(" 00:1f:c5:11:22:33 ").unwrap(), Some(b));
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("\"version\": 1"), "{text}");
        std::fs::write(&path, "{not json").unwrap();
        assert!(matches!(again.load("x"), Err(TareError::Store(_))));
    }

    /// Without the check the load would wait for a writer forever (the test would hang).
    #[test]
    fn json_store_refuses_a_named_pipe_without_waiting() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("tare.json");
        let made = std::process::Command::new("mkfifo")
            .arg(&path)
            .status()
            .unwrap();
        assert!(made.success());
        let mut store = JsonTareStore::new(&path);
        let Err(TareError::Store(why)) = store.load("aa") else {
            panic!("a named pipe loaded");
        };
        assert!(
            why.contains("tare.json") && why.contains("not a regular file"),
            "{why}"
        );
    }

    #[test]
    fn memory_store_is_shared_by_clones() {
        let mut a = MemoryTareStore::new();
        let mut b = a.clone();
        a.save("aa", &Tare::ZERO).unwrap();
        assert_eq!(b.load("AA").unwrap(), Some(Tare::ZERO));
    }
}

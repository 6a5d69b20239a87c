//! The last few session series the dashboard served: each one is the offline signal path over
//! a whole recording (a second or more for an hour's session), and the History view asks for
//! the same session again each time it is opened. A series is served again only while nothing
//! it was made from changed: the recording (path, modification time, size: a session still
//! recording grows), the identification its CoM comes from, the signal settings.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::SystemTime;

use serde_json::Value;

use crate::signal::SignalSettings;

/// Series kept at most (each ≤ [`super::routes::SERIES_MAX_POINTS`] points, ~100 kB of JSON).
pub const SERIES_CACHE_ENTRIES: usize = 8;

/// What a series was made from.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesKey {
    pub session: i64,
    pub recording: PathBuf,
    pub modified: SystemTime,
    pub size_bytes: u64,
    /// The stored identification whose SESC gives the CoM (None: no CoM).
    pub identification: Option<i64>,
    pub signal: SignalSettings,
}

impl SeriesKey {
    /// The key of `recording` as it is now (None when it cannot be looked at: no caching,
    /// the series' own read then says why).
    pub fn of(
        session: i64,
        recording: &Path,
        identification: Option<i64>,
        signal: SignalSettings,
    ) -> Option<SeriesKey> {
        let meta = std::fs::metadata(recording).ok()?;
        Some(SeriesKey {
            session,
            recording: recording.to_path_buf(),
            modified: meta.modified().ok()?,
            size_bytes: meta.len(),
            identification,
            signal,
        })
    }
}

/// The most recently used first.
#[derive(Debug, Default)]
pub struct SeriesCache {
    entries: Vec<(SeriesKey, Value)>,
}

impl SeriesCache {
    pub const fn new() -> SeriesCache {
        SeriesCache {
            entries: Vec::new(),
        }
    }

    /// The series made from `key`, moved to the front.
    pub fn get(&mut self, key: &SeriesKey) -> Option<Value> {
        let i = self.entries.iter().position(|(k, _)| k == key)?;
        let entry = self.entries.remove(i);
        let value = entry.1.clone();
        self.entries.insert(0, entry);
        Some(value)
    }

    /// Keeps `value`; an older series of the same session (a recording since grown) and the
    /// least recently used beyond [`SERIES_CACHE_ENTRIES`] are dropped.
    pub fn put(&mut self, key: SeriesKey, value: Value) {
        self.entries.retain(|(k, _)| k.session != key.session);
        self.entries.insert(0, (key, value));
        self.entries.truncate(SERIES_CACHE_ENTRIES);
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

/// The daemon's one dashboard's cache (a key names its recording and settings, so sharing it
/// between routers is still right).
pub static SERIES_CACHE: Mutex<SeriesCache> = Mutex::new(SeriesCache::new());

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn key(session: i64, size_bytes: u64) -> SeriesKey {
        SeriesKey {
            session,
            recording: PathBuf::from(format!("/r/{session}.jsonl")),
            modified: SystemTime::UNIX_EPOCH,
            size_bytes,
            identification: Some(1),
            signal: SignalSettings::default(),
        }
    }

    #[test]
    fn it_serves_only_an_unchanged_source_and_keeps_a_bounded_few() {
        let mut cache = SeriesCache::new();
        cache.put(key(1, 100), json!("one"));
        assert_eq!(cache.get(&key(1, 100)), Some(json!("one")));
        // the recording grew, the identification or the settings changed: not served
        assert_eq!(cache.get(&key(1, 101)), None);
        let mut other_fit = key(1, 100);
        other_fit.identification = Some(2);
        assert_eq!(cache.get(&other_fit), None);
        let mut other_signal = key(1, 100);
        other_signal.signal.cutoff_hz += 1.0;
        assert_eq!(cache.get(&other_signal), None);
        // a newer series of the session replaces its old one
        cache.put(key(1, 101), json!("one, grown"));
        assert_eq!(cache.len(), 1);
        assert_eq!(cache.get(&key(1, 100)), None);
        // bounded; the least recently used goes first
        for s in 2..=SERIES_CACHE_ENTRIES as i64 {
            cache.put(key(s, 100), json!(s));
        }
        assert_eq!(cache.len(), SERIES_CACHE_ENTRIES);
        assert!(cache.get(&key(1, 101)).is_some(), "session 1 used again");
        cache.put(key(100, 100), json!(100));
        assert_eq!(cache.len(), SERIES_CACHE_ENTRIES);
        assert_eq!(
            cache.get(&key(2, 100)),
            None,
            "the least recently used dropped"
        );
        assert!(cache.get(&key(1, 101)).is_some());
    }
}

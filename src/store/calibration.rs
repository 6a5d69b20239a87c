//! Calibrations in progress: each accepted posture is stored as it is accepted, so a daemon
//! stopped (or killed) mid-calibration resumes it when the same subject calibrates again.
//! Tables `calibrations` and `calibration_postures` (schema version 3, docs/store.md).

use nalgebra::{Matrix3, Vector3};
use rusqlite::{params, OptionalExtension};

use super::{Store, StoreError};
use crate::body::BodyPose;
use crate::posture::StaticPosture;

/// A calibration left open, with the postures accepted so far (in acceptance order).
#[derive(Debug, Clone, PartialEq)]
pub struct OpenCalibration {
    pub id: i64,
    pub subject_id: String,
    pub started_at: String,
    pub postures: Vec<StaticPosture>,
}

/// A posture as stored: plain arrays (nalgebra has no serde here), metres and millimetres as in
/// `StaticPosture`.
#[derive(serde::Serialize, serde::Deserialize)]
struct StoredPosture {
    t_start: f64,
    t_end: f64,
    ticks: usize,
    mean_cop_mm: [f64; 2],
    mean_load_kg: f64,
    hip_centre_m: [f64; 3],
    /// Column-major, as nalgebra stores it.
    torso_frame: [f64; 9],
    limb_directions_m: [[f64; 3]; 8],
}

fn v3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl StoredPosture {
    fn from_posture(p: &StaticPosture) -> StoredPosture {
        let pose = &p.mean_pose;
        let mut torso = [0.0; 9];
        torso.copy_from_slice(pose.torso_frame.as_slice());
        StoredPosture {
            t_start: p.t_start,
            t_end: p.t_end,
            ticks: p.ticks,
            mean_cop_mm: p.mean_cop_mm,
            mean_load_kg: p.mean_load_kg,
            hip_centre_m: v3(&pose.hip_centre_m),
            torso_frame: torso,
            limb_directions_m: pose.limb_directions.map(|d| v3(&d)),
        }
    }

    fn all_finite(&self) -> bool {
        [self.t_start, self.t_end, self.mean_load_kg]
            .iter()
            .chain(&self.mean_cop_mm)
            .chain(&self.hip_centre_m)
            .chain(&self.torso_frame)
            .chain(self.limb_directions_m.iter().flatten())
            .all(|x| x.is_finite())
    }

    fn into_posture(self, index: usize) -> StaticPosture {
        StaticPosture {
            index,
            t_start: self.t_start,
            t_end: self.t_end,
            ticks: self.ticks,
            mean_cop_mm: self.mean_cop_mm,
            mean_load_kg: self.mean_load_kg,
            mean_pose: BodyPose {
                hip_centre_m: Vector3::from(self.hip_centre_m),
                torso_frame: Matrix3::from_column_slice(&self.torso_frame),
                limb_directions: self.limb_directions_m.map(Vector3::from),
                inferred_direction_sd: [0.0; 8],
            },
        }
    }
}

impl Store {
    /// Opens a calibration for `subject_id` (created if unknown). Any other calibration of theirs
    /// still open is ended as `superseded`: one open calibration per subject.
    pub fn start_calibration(
        &mut self,
        subject_id: &str,
        started_at: &str,
    ) -> Result<i64, StoreError> {
        self.check_id(subject_id)?;
        self.check_time(started_at, "started_at")?;
        let now = super::now_rfc3339();
        self.write(|tx| {
            super::ensure_subject(tx, subject_id, &now)?;
            tx.execute(
                "UPDATE calibrations SET ended_at = ?2, outcome = 'superseded'
                 WHERE subject_id = ?1 AND ended_at IS NULL",
                params![subject_id, now],
            )?;
            tx.execute(
                "INSERT INTO calibrations (subject_id, started_at) VALUES (?1, ?2)",
                params![subject_id, started_at],
            )?;
            Ok(tx.last_insert_rowid())
        })
    }

    /// Stores the posture accepted as number `index` (0-based) of calibration `id`.
    pub fn add_calibration_posture(
        &mut self,
        id: i64,
        index: usize,
        posture: &StaticPosture,
    ) -> Result<(), StoreError> {
        let stored = StoredPosture::from_posture(posture);
        if !stored.all_finite() {
            return Err(self.invalid(format!(
                "calibration {id}: posture {index} has a non-finite value"
            )));
        }
        let json = serde_json::to_string(&stored).map_err(|source| StoreError::Json {
            path: self.name.clone(),
            what: format!("calibration {id} posture {index}"),
            source,
        })?;
        let now = super::now_rfc3339();
        self.write(|tx| {
            tx.execute(
                "INSERT INTO calibration_postures (calibration_id, idx, stored_at, posture)
                 VALUES (?1, ?2, ?3, ?4)",
                params![id, index as i64, now, json],
            )?;
            Ok(())
        })
    }

    /// Ends calibration `id` (`identified`, `gave_up`, `cancelled`, `restarted`): it will not
    /// be resumed. Ending one already ended changes nothing.
    pub fn end_calibration(
        &mut self,
        id: i64,
        ended_at: &str,
        outcome: &str,
    ) -> Result<(), StoreError> {
        self.check_time(ended_at, "ended_at")?;
        self.write(|tx| {
            tx.execute(
                "UPDATE calibrations SET ended_at = ?2, outcome = ?3
                 WHERE id = ?1 AND ended_at IS NULL",
                params![id, ended_at, outcome],
            )?;
            Ok(())
        })
    }

    /// The subject's open calibration, if one was cut short, with its postures.
    pub fn open_calibration(
        &self,
        subject_id: &str,
    ) -> Result<Option<OpenCalibration>, StoreError> {
        let row: Option<(i64, String)> = self
            .conn
            .query_row(
                "SELECT id, started_at FROM calibrations
                 WHERE subject_id = ?1 AND ended_at IS NULL ORDER BY id DESC LIMIT 1",
                [subject_id],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()
            .map_err(|e| self.err(e))?;
        let Some((id, started_at)) = row else {
            return Ok(None);
        };
        let texts: Vec<(i64, String)> = self.collect(
            "SELECT idx, posture FROM calibration_postures WHERE calibration_id = ?1 ORDER BY idx",
            [id],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )?;
        let mut postures = Vec::with_capacity(texts.len());
        for (idx, text) in texts {
            let stored: StoredPosture =
                serde_json::from_str(&text).map_err(|source| StoreError::Json {
                    path: self.name.clone(),
                    what: format!("calibration {id} posture {idx}"),
                    source,
                })?;
            postures.push(stored.into_posture(postures.len()));
        }
        Ok(Some(OpenCalibration {
            id,
            subject_id: subject_id.to_string(),
            started_at,
            postures,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn posture(seed: f64) -> StaticPosture {
        StaticPosture {
            index: 0,
            t_start: 10.0 + seed,
            t_end: 14.5 + seed,
            ticks: 68,
            mean_cop_mm: [1.0 / 3.0 + seed, -25.125],
            mean_load_kg: 71.3,
            mean_pose: BodyPose {
                hip_centre_m: Vector3::new(0.1, -0.2, 0.95 + seed),
                torso_frame: Matrix3::new(1.0, 0.1, 0.2, 0.3, 0.9, 0.4, 0.5, 0.6, 0.7),
                limb_directions: std::array::from_fn(|i| Vector3::new(i as f64 / 7.0, 0.5, -seed)),
                inferred_direction_sd: [0.0; 8],
            },
        }
    }

    #[test]
    fn postures_round_trip_exactly_and_a_new_calibration_supersedes_the_open_one() {
        let dir = tempfile::tempdir().unwrap();
        let mut store = Store::open(&dir.path().join("s.sqlite")).unwrap();
        let now = super::super::now_rfc3339();
        let first = store.start_calibration("ana", &now).unwrap();
        for i in 0..3 {
            store
                .add_calibration_posture(first, i, &posture(i as f64))
                .unwrap();
        }
        let open = store.open_calibration("ana").unwrap().unwrap();
        assert_eq!(open.id, first);
        let expected: Vec<StaticPosture> = (0..3)
            .map(|i| StaticPosture {
                index: i,
                ..posture(i as f64)
            })
            .collect();
        assert_eq!(open.postures, expected);
        // a non-finite value is refused, nothing stored
        let mut bad = posture(9.0);
        bad.mean_load_kg = f64::NAN;
        assert!(store.add_calibration_posture(first, 3, &bad).is_err());
        assert_eq!(
            store
                .open_calibration("ana")
                .unwrap()
                .unwrap()
                .postures
                .len(),
            3
        );
        // one open calibration per subject
        let second = store.start_calibration("ana", &now).unwrap();
        let open = store.open_calibration("ana").unwrap().unwrap();
        assert_eq!((open.id, open.postures.len()), (second, 0));
        store.end_calibration(second, &now, "identified").unwrap();
        assert!(store.open_calibration("ana").unwrap().is_none());
        assert!(store.open_calibration("bob").unwrap().is_none());
    }
}

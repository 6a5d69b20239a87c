//! Guided assessments and their measures (table `assessments`, schema version 4,
//! docs/store.md): one row per finished assessment, its conditions and measures as JSON.

use rusqlite::params;
use serde_json::Value;

use super::{ensure_subject, now_rfc3339, Store, StoreError};

/// A finished assessment, to store or as stored; it serialises as the CLI's `--json` and the dashboard's
/// route give it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NewAssessment {
    pub subject_id: String,
    pub started_at: String,
    pub ended_at: String,
    /// `quiet_standing`, `mctsib`, `limits_of_stability`, `weight_bearing`.
    pub kind: String,
    /// The options and each trial's condition and time range.
    pub conditions: Value,
    /// `{"values": {NAME: {"value", "unit"}}, "errors": {NAME: why}, ...}`.
    pub measures: Value,
    /// The session recording the samples are in (its file name), if one was made.
    pub recording: Option<String>,
    /// The assessment's time range in that recording, seconds.
    pub t_from_s: f64,
    pub t_to_s: f64,
}

/// A stored assessment.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AssessmentRecord {
    pub id: i64,
    #[serde(flatten)]
    pub assessment: NewAssessment,
}

impl Store {
    /// Stores a finished assessment; its subject is created (id only) if new. Returns its id.
    pub fn add_assessment(&mut self, a: &NewAssessment) -> Result<i64, StoreError> {
        if a.subject_id.is_empty() {
            return Err(self.invalid("a subject id must not be empty".to_string()));
        }
        self.check_time(&a.started_at, "the assessment's started_at")?;
        self.check_time(&a.ended_at, "the assessment's ended_at")?;
        if !(a.t_from_s.is_finite() && a.t_to_s.is_finite() && a.t_to_s >= a.t_from_s) {
            return Err(self.invalid(format!(
                "the assessment's time range {}–{} s is not a range",
                a.t_from_s, a.t_to_s
            )));
        }
        let now = now_rfc3339();
        let (conditions, measures) = (a.conditions.to_string(), a.measures.to_string());
        self.write(|tx| {
            ensure_subject(tx, &a.subject_id, &now)?;
            tx.execute(
                "INSERT INTO assessments (subject_id, started_at, ended_at, kind, conditions,
                 measures, recording, t_from_s, t_to_s)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                params![
                    a.subject_id,
                    a.started_at,
                    a.ended_at,
                    a.kind,
                    conditions,
                    measures,
                    a.recording,
                    a.t_from_s,
                    a.t_to_s
                ],
            )?;
            Ok(tx.last_insert_rowid())
        })
    }

    /// The subject's assessments, oldest first (of one kind with `Some`).
    pub fn assessments(
        &self,
        subject_id: &str,
        kind: Option<&str>,
    ) -> Result<Vec<AssessmentRecord>, StoreError> {
        self.assessments_where(
            "subject_id = ?1 AND (?2 IS NULL OR kind = ?2)",
            params![subject_id, kind],
        )
    }

    /// The assessment with this id (None: no such row).
    pub fn assessment(&self, id: i64) -> Result<Option<AssessmentRecord>, StoreError> {
        Ok(self
            .assessments_where("id = ?1", params![id])?
            .into_iter()
            .next())
    }

    fn assessments_where(
        &self,
        condition: &str,
        params: &[&dyn rusqlite::ToSql],
    ) -> Result<Vec<AssessmentRecord>, StoreError> {
        type Row = (i64, NewAssessment, String, String);
        let sql = format!(
            "SELECT id, subject_id, started_at, ended_at, kind, conditions, measures, recording,
                    t_from_s, t_to_s
             FROM assessments WHERE {condition} ORDER BY id"
        );
        let rows: Vec<Row> = self.collect(&sql, params, |r| {
            Ok((
                r.get(0)?,
                NewAssessment {
                    subject_id: r.get(1)?,
                    started_at: r.get(2)?,
                    ended_at: r.get(3)?,
                    kind: r.get(4)?,
                    conditions: Value::Null,
                    measures: Value::Null,
                    recording: r.get(7)?,
                    t_from_s: r.get(8)?,
                    t_to_s: r.get(9)?,
                },
                r.get(5)?,
                r.get(6)?,
            ))
        })?;
        rows.into_iter()
            .map(|(id, mut view, conditions, measures)| {
                let parse = |text: &str, what: &str| {
                    serde_json::from_str(text).map_err(|source| StoreError::Json {
                        path: self.name.clone(),
                        what: format!("assessment {id} {what}"),
                        source,
                    })
                };
                view.conditions = parse(&conditions, "conditions")?;
                view.measures = parse(&measures, "measures")?;
                Ok(AssessmentRecord {
                    id,
                    assessment: view,
                })
            })
            .collect()
    }

    /// One measure over time: `(assessment id, started_at, value, unit)` for every assessment
    /// of the subject that has `measure`, oldest first.
    pub fn measure_trend(
        &self,
        subject_id: &str,
        measure: &str,
    ) -> Result<Vec<(i64, String, f64, String)>, StoreError> {
        let rows: Vec<(i64, String, Option<f64>, Option<String>)> = self.collect(
            "SELECT id, started_at,
                    json_extract(measures, '$.values.' || json_quote(?2) || '.value'),
                    json_extract(measures, '$.values.' || json_quote(?2) || '.unit')
             FROM assessments WHERE subject_id = ?1 ORDER BY id",
            params![subject_id, measure],
            |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)),
        )?;
        Ok(rows
            .into_iter()
            .filter_map(|(id, at, v, u)| Some((id, at, v?, u.unwrap_or_default())))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn assessment(subject: &str, rms: f64) -> NewAssessment {
        NewAssessment {
            subject_id: subject.into(),
            started_at: "2026-12-17T10:00:00Z".into(),
            ended_at: "2026-12-17T10:01:10Z".into(),
            kind: "quiet_standing".into(),
            conditions: json!({"trials": [{"key": "eo_firm"}, {"key": "ec_firm"}]}),
            measures: json!({"values": {"eo_firm.cop.rms_ML": {"value": rms, "unit": "cm"}},
                             "errors": {}}),
            recording: Some("sim-1-20261217T100000Z.jsonl".into()),
            t_from_s: 12.0,
            t_to_s: 82.0,
        }
    }

    #[test]
    fn assessments_round_trip_and_a_measure_has_its_trend() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(&dir.path().join("s.sqlite")).unwrap();
        let a = s.add_assessment(&assessment("p1", 0.3)).unwrap();
        let b = s.add_assessment(&assessment("p1", 0.5)).unwrap();
        s.add_assessment(&assessment("p2", 9.0)).unwrap();
        let mut other = assessment("p1", 1.0);
        other.kind = "weight_bearing".into();
        other.measures = json!({"values": {}, "errors": {}});
        s.add_assessment(&other).unwrap();
        let rows = s.assessments("p1", None).unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(rows[0].id, a);
        assert_eq!(rows[0].assessment.conditions["trials"][1]["key"], "ec_firm");
        assert_eq!(
            s.assessments("p1", Some("quiet_standing")).unwrap().len(),
            2
        );
        let trend = s.measure_trend("p1", "eo_firm.cop.rms_ML").unwrap();
        assert_eq!(
            trend,
            vec![
                (a, "2026-12-17T10:00:00Z".to_string(), 0.3, "cm".to_string()),
                (b, "2026-12-17T10:00:00Z".to_string(), 0.5, "cm".to_string())
            ]
        );
        assert!(s.measure_trend("p1", "no.such").unwrap().is_empty());
        // one by its id, whoever's it is
        let one = s.assessment(b).unwrap().expect("assessment b");
        assert_eq!(one.id, b);
        assert_eq!(
            one.assessment.measures["values"]["eo_firm.cop.rms_ML"]["value"],
            0.5
        );
        assert_eq!(s.assessment(b + 100).unwrap(), None);
    }

    #[test]
    fn bad_assessments_are_refused_naming_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(&dir.path().join("s.sqlite")).unwrap();
        let mut a = assessment("p1", 0.3);
        a.started_at = "yesterday".into();
        let e = s.add_assessment(&a).unwrap_err().to_string();
        assert!(e.contains("started_at"), "{e}");
        let mut a = assessment("p1", 0.3);
        a.t_to_s = 1.0;
        let e = s.add_assessment(&a).unwrap_err().to_string();
        assert!(e.contains("time range"), "{e}");
        assert!(s.assessments("p1", None).unwrap().is_empty());
    }
}

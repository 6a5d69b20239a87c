//! The dashboard's downloads: a session's or an assessment's 15 Hz ticks as CSV or C3D, written
//! by `sesc export`'s own writers (`crate::export`), the CoM from the subject's latest stored
//! SESC (as the session's plot; none stored: the CoM columns are empty). An assessment's are its
//! recording over its own time range. Opened by address (a link), so a ticket or the token
//! header opens them, like the reports (tickets.rs).

use std::path::{Path, PathBuf};

use axum::extract::{Path as UrlPath, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};

use super::routes::{error, positive_id, session_id, session_recording, SeriesError, WebState};
use crate::export::{tick_c3d_bytes, write_tick_csv, ExportSource};
use crate::signal::SignalSettings;
use crate::store::Store;

/// What a download holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickFormat {
    Csv,
    C3d,
}

impl TickFormat {
    fn extension(self) -> &'static str {
        match self {
            TickFormat::Csv => "csv",
            TickFormat::C3d => "c3d",
        }
    }

    fn content_type(self) -> &'static str {
        match self {
            TickFormat::Csv => "text/csv; charset=utf-8",
            // C3D has no registered media type
            TickFormat::C3d => "application/octet-stream",
        }
    }
}

/// Whose ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TicksOf {
    Session(i64),
    Assessment(i64),
}

/// A file name's part from stored text (a subject id, a kind): ASCII letters, digits, `-`,
/// `_` and `.` kept, anything else `_`, at most 64 characters; so the name needs no quoting
/// and cannot name a directory.
pub fn safe_file_part(text: &str) -> String {
    let part: String = text
        .chars()
        .take(64)
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    part.trim_start_matches('.').to_string()
}

/// `GET /api/v1/sessions/{id}/ticks.csv`
pub async fn session_csv(state: State<WebState>, id: UrlPath<String>) -> Response {
    session_ticks(state, id, TickFormat::Csv).await
}

/// `GET /api/v1/sessions/{id}/ticks.c3d`
pub async fn session_c3d(state: State<WebState>, id: UrlPath<String>) -> Response {
    session_ticks(state, id, TickFormat::C3d).await
}

/// `GET /api/v1/assessments/{id}/ticks.csv`
pub async fn assessment_csv(state: State<WebState>, id: UrlPath<String>) -> Response {
    assessment_ticks(state, id, TickFormat::Csv).await
}

/// `GET /api/v1/assessments/{id}/ticks.c3d`
pub async fn assessment_c3d(state: State<WebState>, id: UrlPath<String>) -> Response {
    assessment_ticks(state, id, TickFormat::C3d).await
}

async fn session_ticks(
    State(state): State<WebState>,
    UrlPath(id): UrlPath<String>,
    format: TickFormat,
) -> Response {
    match session_id(&id) {
        Ok(id) => download(state, TicksOf::Session(id), format).await,
        Err(r) => r,
    }
}

async fn assessment_ticks(
    State(state): State<WebState>,
    UrlPath(id): UrlPath<String>,
    format: TickFormat,
) -> Response {
    match positive_id(&id, "assessment", "GET /api/v1/subjects/{id}/assessments") {
        Ok(id) => download(state, TicksOf::Assessment(id), format).await,
        Err(r) => r,
    }
}

async fn download(state: WebState, of: TicksOf, format: TickFormat) -> Response {
    let path = state.store_path.clone();
    let signal = state.signal;
    let result = tokio::task::spawn_blocking(move || export(&path, &signal, of, format)).await;
    match result {
        Ok(Ok((bytes, name))) => (
            [
                (header::CONTENT_TYPE, format.content_type().to_string()),
                (
                    header::CONTENT_DISPOSITION,
                    format!("attachment; filename=\"{name}\""),
                ),
            ],
            bytes,
        )
            .into_response(),
        Ok(Err(SeriesError::NotFound(m))) => error(StatusCode::NOT_FOUND, "not_found", m),
        Ok(Err(SeriesError::Failed(m))) => error(StatusCode::SERVICE_UNAVAILABLE, "export", m),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string()),
    }
}

/// The file's bytes and its name.
fn export(
    store_path: &Path,
    signal: &SignalSettings,
    of: TicksOf,
    format: TickFormat,
) -> Result<(Vec<u8>, String), SeriesError> {
    let failed = |e: &dyn std::fmt::Display| SeriesError::Failed(e.to_string());
    let store = Store::open_read_only(store_path).map_err(|e| failed(&e))?;
    let (recording, subject, range_s, stem): (PathBuf, Option<String>, _, String) = match of {
        TicksOf::Session(id) => {
            let (recording, subject) = session_recording(&store, id)?;
            (recording, subject, None, format!("sesc-session-{id}"))
        }
        TicksOf::Assessment(id) => {
            let a = store
                .assessment(id)
                .map_err(|e| failed(&e))?
                .ok_or_else(|| SeriesError::NotFound(format!("no assessment {id}")))?
                .assessment;
            let name = a.recording.ok_or_else(|| {
                SeriesError::NotFound(format!(
                    "assessment {id} has no recording (the daemon recorded no session then)"
                ))
            })?;
            let pruned = store
                .sessions(None)
                .map_err(|e| failed(&e))?
                .into_iter()
                .find(|s| s.recording.as_deref() == Some(name.as_str()))
                .and_then(|s| s.recording_pruned_at);
            if let Some(at) = pruned {
                return Err(SeriesError::NotFound(format!(
                    "assessment {id}: its recording {name} was deleted by the retention policy \
                     at {at}"
                )));
            }
            // a name without a directory is the state directory's, the store's beside it
            let recording = PathBuf::from(&name);
            let recording = match store_path.parent() {
                Some(dir) if recording.is_relative() => dir.join(recording),
                _ => recording,
            };
            let stem = format!("sesc-assessment-{id}-{}", safe_file_part(&a.kind));
            (
                recording,
                Some(a.subject_id),
                Some((a.t_from_s, a.t_to_s)),
                stem,
            )
        }
    };
    if !recording.exists() {
        return Err(SeriesError::NotFound(format!(
            "the recording {} no longer exists",
            recording.display()
        )));
    }
    let profile = match &subject {
        Some(s) => store.latest_profile(s).map_err(|e| failed(&e))?,
        None => None,
    };
    let estimator = profile
        .as_ref()
        .map(|(_, p)| crate::profile::Estimator::from_profile(p));
    let source = ExportSource {
        recording: &recording,
        signal,
        camera: None,
        estimator: estimator.as_ref(),
        range_s,
    };
    let bytes = match format {
        TickFormat::Csv => {
            let mut out = Vec::new();
            write_tick_csv(&source, &mut out).map_err(|e| failed(&e))?;
            out
        }
        TickFormat::C3d => tick_c3d_bytes(&source).map_err(|e| failed(&e))?,
    };
    let who = subject
        .as_deref()
        .map(|s| format!("-{}", safe_file_part(s)))
        .unwrap_or_default();
    Ok((bytes, format!("{stem}{who}.{}", format.extension())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_name_part_keeps_only_safe_characters() {
        assert_eq!(safe_file_part("sim-1"), "sim-1");
        assert_eq!(safe_file_part("quiet_standing"), "quiet_standing");
        assert_eq!(safe_file_part("a\"b/c\\d\r\n"), "a_b_c_d__");
        assert_eq!(safe_file_part("../etc"), "_etc");
        assert_eq!(safe_file_part("é"), "_");
        assert_eq!(safe_file_part(&"x".repeat(100)).len(), 64);
    }
}

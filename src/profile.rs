//! Subject profiles (an identified SESC, written by `sesc identify`) and the CoM estimators the
//! commands use: a profile's SESC or a literature model.

use std::path::Path;

use nalgebra::Vector3;

use crate::body::{BodyPose, ModelKind, SescModel};
use crate::identify::QualityReport;
use crate::literature::{literature_parameters, BodyMeasurements, LiteratureError};
use crate::model::{Model, Table};
use crate::recording::Subject;
use crate::settings::AnalysisSettings;

/// The `format` of a profile file.
pub const PROFILE_FORMAT: &str = "sesc-profile";
/// The profile format version this code writes and reads.
pub const PROFILE_VERSION: u64 = 1;

/// The subject as the profile records it.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProfileSubject {
    pub id: Option<String>,
    pub height_m: Option<f64>,
    pub mass_kg: Option<f64>,
    /// "f" or "m".
    pub sex: Option<String>,
}

impl From<&Subject> for ProfileSubject {
    fn from(s: &Subject) -> Self {
        ProfileSubject {
            id: s.id.clone(),
            height_m: s.height_m,
            mass_kg: s.mass_kg,
            sex: s.sex.map(|x| x.code().to_string()),
        }
    }
}

/// One named parameter value.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NamedParameter {
    pub name: String,
    pub value_m: f64,
}

/// A subject's identified SESC.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Profile {
    pub format: String,
    pub version: u64,
    /// RFC 3339, UTC.
    pub created_at: String,
    pub software: String,
    pub subject: ProfileSubject,
    pub model: SescModel,
    pub parameters: Vec<NamedParameter>,
    pub report: QualityReport,
    pub settings: AnalysisSettings,
    /// The calibration recordings, as given on the command line.
    pub recordings: Vec<String>,
}

/// A profile file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a profile: {message}")]
    Invalid { path: String, message: String },
}

impl Profile {
    /// A profile of this format version for an identification, created now.
    pub fn new(
        software: &str,
        subject: ProfileSubject,
        identification: &crate::identify::Identification,
        settings: AnalysisSettings,
        recordings: Vec<String>,
    ) -> Profile {
        let model = identification.report.model;
        Profile {
            format: PROFILE_FORMAT.to_string(),
            version: PROFILE_VERSION,
            created_at: humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
            software: software.to_string(),
            subject,
            model,
            parameters: model
                .parameters()
                .iter()
                .zip(&identification.parameters_m)
                .map(|(info, v)| NamedParameter {
                    name: info.name.to_string(),
                    value_m: *v,
                })
                .collect(),
            report: identification.report.clone(),
            settings,
            recordings,
        }
    }

    pub fn parameters_m(&self) -> Vec<f64> {
        self.parameters.iter().map(|p| p.value_m).collect()
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a profile always serialises")
    }

    pub fn write(&self, path: &Path) -> Result<(), ProfileError> {
        std::fs::write(path, self.to_json() + "\n").map_err(|source| ProfileError::Io {
            path: path.display().to_string(),
            source,
        })
    }

    pub fn read(path: &Path) -> Result<Profile, ProfileError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ProfileError::Io {
            path: name.clone(),
            source,
        })?;
        Self::from_json(&text, &name)
    }

    pub fn from_json(text: &str, name: &str) -> Result<Profile, ProfileError> {
        let invalid = |message: String| ProfileError::Invalid {
            path: name.to_string(),
            message,
        };
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| invalid(format!("not JSON ({e})")))?;
        match value.get("format").and_then(|f| f.as_str()) {
            Some(PROFILE_FORMAT) => {}
            Some(other) => {
                return Err(invalid(format!(
                    "format is \"{other}\", expected \"{PROFILE_FORMAT}\""
                )))
            }
            None => return Err(invalid("no \"format\" field".to_string())),
        }
        match value.get("version").and_then(|v| v.as_u64()) {
            Some(v) if v <= PROFILE_VERSION && v >= 1 => {}
            Some(v) => {
                return Err(invalid(format!(
                    "version {v} is newer than this sesc reads ({PROFILE_VERSION})"
                )))
            }
            None => {
                return Err(invalid(
                    "\"version\" must be a positive integer".to_string(),
                ))
            }
        }
        let profile: Profile = serde_json::from_value(value).map_err(|e| invalid(e.to_string()))?;
        let expected = profile.model.parameter_count();
        if profile.parameters.len() != expected {
            return Err(invalid(format!(
                "model {} needs {expected} parameters, the file has {}",
                profile.model.kind.name(),
                profile.parameters.len()
            )));
        }
        if let Some(p) = profile.parameters.iter().find(|p| !p.value_m.is_finite()) {
            return Err(invalid(format!(
                "parameter {} is not a finite number",
                p.name
            )));
        }
        Ok(profile)
    }
}

/// A way of computing the CoM from a pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimator {
    /// `sesc`, `winter`, `deleva` (the [`Model`] without a table's version): what the replay and
    /// validation outputs call it.
    pub name: &'static str,
    /// Longer description for tables (`deleva-female`).
    pub label: String,
    pub model: SescModel,
    pub parameters_m: Vec<f64>,
}

impl Estimator {
    pub fn from_profile(profile: &Profile) -> Estimator {
        Estimator {
            name: Model::Sesc.name(),
            label: format!(
                "sesc ({}{})",
                profile.model.kind.name(),
                if profile.model.board_offset {
                    " + offset"
                } else {
                    ""
                }
            ),
            model: profile.model,
            parameters_m: profile.parameters_m(),
        }
    }

    /// A literature model with the segment lengths measured on this recording's skeletons.
    pub fn literature(
        table: Table,
        body: &BodyMeasurements,
        height_m: Option<f64>,
    ) -> Result<Estimator, LiteratureError> {
        let p = literature_parameters(table, body, height_m)?;
        Ok(Estimator {
            name: Model::Literature(table.generic()).name(),
            label: table.name().to_string(),
            model: SescModel::new(ModelKind::PerSide, false),
            parameters_m: p.to_vec(),
        })
    }

    pub fn centre_of_mass(&self, pose: &BodyPose) -> Vector3<f64> {
        self.model.centre_of_mass(pose, &self.parameters_m)
    }
}

//! Subject profiles (an identified SESC, written by `sesc identify`) and the CoM estimators the
//! commands use: a profile's SESC or a literature model.

use std::path::Path;

use nalgebra::Vector3;

use crate::body::Limb;
use crate::body::{BodyPose, ModelKind, SescModel};
use crate::identify::QualityReport;
use crate::literature::{literature_parameters, BodyMeasurements, LiteratureError};
use crate::model::{Model, Table};
use crate::recording::Subject;
use crate::settings::AnalysisSettings;

/// The `format` of a profile file.
pub const PROFILE_FORMAT: &str = "sesc-profile";
/// The profile format version this code writes and reads. Version 2 added `body` (the
/// subject's measured segment lengths), version 3 the model's `trunk_terms` (12 more
/// parameters, so a reader before it must refuse the file by its version rather than by a
/// parameter count it cannot explain); version 1 and 2 profiles still load, without them.
pub const PROFILE_VERSION: u64 = 3;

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
    /// The segment lengths measured on the calibration's skeletons (medians): what tells this
    /// subject's recordings from another's. `None` in version 1 profiles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub body: Option<BodyMeasurements>,
}

/// How much the segments measured on a recording may differ from the profile's before the
/// recording is taken for another subject's: the median over the 9 segments of the relative
/// differences. Measured on simulated sessions (docs/outputs.md, "Whose profile"): the same
/// subject's sessions 0.2–0.5 % (one arm segment up to 8 %: the tracker's posture-dependent
/// error), different subjects 4.9–27 %. The median ignores one or two noisy arm segments.
pub const SEGMENT_LENGTH_TOLERANCE: f64 = 0.03;

/// Why a profile does not belong to the subject of a recording (or of the daemon's board).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProfileMismatch {
    #[error("the profile is subject \"{profile}\"'s, the recording's subject is \"{recording}\"")]
    Subject { profile: String, recording: String },
    #[error(
        "the profile is {whose}, and the segments measured here differ from its lengths by {median_percent:.0} % (median; the limit is {tolerance_percent:.0} %): {lengths}",
        whose = whose(.profile_subject),
        lengths = .lengths.join(", ")
    )]
    Lengths {
        profile_subject: Option<String>,
        median_percent: f64,
        tolerance_percent: f64,
        /// "upper arm L 0.312 m here, 0.281 m in the profile (+11 %)"
        lengths: Vec<String>,
    },
}

fn whose(id: &Option<String>) -> String {
    match id {
        Some(id) => format!("subject \"{id}\"'s"),
        None => "of a subject without an id".to_string(),
    }
}

/// The segments compared: the 8 limbs and the trunk (hip centre → shoulder centre), metres.
fn segment_lengths_m(body: &BodyMeasurements) -> Vec<(&'static str, f64)> {
    let mut out: Vec<(&'static str, f64)> = Limb::ALL
        .iter()
        .map(|l| (l.name(), body.limb_lengths_m[l.index()]))
        .collect();
    let trunk = body.shoulder_centre_in_torso_m;
    out.push((
        "trunk",
        (trunk[0] * trunk[0] + trunk[1] * trunk[1] + trunk[2] * trunk[2]).sqrt(),
    ));
    out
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
            body: None,
        }
    }

    /// The profile with the segment lengths measured on its calibration.
    pub fn with_body(mut self, body: Option<BodyMeasurements>) -> Profile {
        self.body = body;
        self
    }

    /// Whether this profile belongs to the subject `subject_id` whose skeletons measure `body`.
    /// An id on only one side, or lengths on only one side, cannot disagree.
    pub fn check_subject(
        &self,
        subject_id: Option<&str>,
        body: Option<&BodyMeasurements>,
    ) -> Result<(), ProfileMismatch> {
        if let (Some(profile), Some(recording)) = (&self.subject.id, subject_id) {
            if profile != recording {
                return Err(ProfileMismatch::Subject {
                    profile: profile.clone(),
                    recording: recording.to_string(),
                });
            }
        }
        let (Some(ours), Some(theirs)) = (&self.body, body) else {
            return Ok(());
        };
        let segments: Vec<(&str, f64, f64, f64)> = segment_lengths_m(ours)
            .into_iter()
            .zip(segment_lengths_m(theirs))
            .map(|((name, profile_m), (_, measured_m))| {
                (
                    name,
                    profile_m,
                    measured_m,
                    (measured_m - profile_m) / profile_m,
                )
            })
            .collect();
        let mut magnitudes: Vec<f64> = segments.iter().map(|s| s.3.abs()).collect();
        magnitudes.sort_by(f64::total_cmp);
        let median = magnitudes[magnitudes.len() / 2];
        if median <= SEGMENT_LENGTH_TOLERANCE {
            return Ok(());
        }
        let lengths = segments
            .iter()
            .filter(|s| s.3.abs() > SEGMENT_LENGTH_TOLERANCE)
            .map(|(name, profile_m, measured_m, relative)| {
                format!(
                    "{name} {measured_m:.3} m here, {profile_m:.3} m in the profile ({:+.0} %)",
                    100.0 * relative
                )
            })
            .collect();
        Err(ProfileMismatch::Lengths {
            profile_subject: self.subject.id.clone(),
            median_percent: 100.0 * median,
            tolerance_percent: 100.0 * SEGMENT_LENGTH_TOLERANCE,
            lengths,
        })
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
        let text =
            crate::regular_file::read_to_string(path).map_err(|source| ProfileError::Io {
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
            Some(v) if (1..=PROFILE_VERSION).contains(&v) => {}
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
                profile.model.label(),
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
    /// What the CoM's standard deviation is propagated from: a profile with the parameters'
    /// covariance has one, older profiles and the literature tables none.
    pub uncertainty: Option<ComUncertainty>,
}

/// The parameters' covariance Σ (m², the model's parameter order) and the per-axis sd of a
/// posture's CoP − CoM misfit the fit left (m): the error a pose's CoM carries.
#[derive(Debug, Clone, PartialEq)]
pub struct ComUncertainty {
    pub covariance_m2: nalgebra::DMatrix<f64>,
    pub misfit_sd_m: f64,
    /// The per-frame sd within a held posture per board axis (m; 0 in profiles before it).
    pub frame_sd_m: [f64; 2],
}

impl ComUncertainty {
    /// From a quality report: None without a covariance of the model's size (profiles before
    /// it), or with a non-finite one.
    pub fn from_report(report: &QualityReport) -> Option<ComUncertainty> {
        let rows = report.estimation.parameter_covariance_m2.as_ref()?;
        let c = report.model.parameter_count();
        if rows.len() != c || rows.iter().any(|r| r.len() != c) {
            return None;
        }
        let covariance_m2 = nalgebra::DMatrix::from_fn(c, c, |i, j| rows[i][j]);
        let misfit_sd_m = report.estimation.posture_sd_m.unwrap_or(0.0);
        let frame_sd_m = report
            .estimation
            .frame_sd_m
            .filter(|f| f.iter().all(|v| v.is_finite()))
            .unwrap_or([0.0; 2]);
        (covariance_m2.iter().all(|v| v.is_finite()) && misfit_sd_m.is_finite()).then_some(
            ComUncertainty {
                covariance_m2,
                misfit_sd_m,
                frame_sd_m,
            },
        )
    }

    /// The standard deviation of the CoM's ground projection at this pose, per board axis, mm:
    /// √(b Σ bᵀ + σ² + σ_f²) with b the pose's regressor row of that axis (the parameters'
    /// share), σ the posture misfit (the joints' posture errors and the model's share) and σ_f
    /// the per-frame noise within a posture (docs/accuracy.md).
    pub fn com_sd_mm(&self, model: &SescModel, pose: &BodyPose) -> [f64; 2] {
        let b = model.regressor(pose);
        std::array::from_fn(|axis| {
            let row = b.row(axis);
            let parameters_m2 = (row * &self.covariance_m2 * row.transpose())[(0, 0)].max(0.0);
            let frame_m2 = self.frame_sd_m[axis] * self.frame_sd_m[axis];
            (parameters_m2 + self.misfit_sd_m * self.misfit_sd_m + frame_m2).sqrt() * 1000.0
        })
    }
}

/// The estimator options of `method` for `model` with a subject's measured segments: the
/// prior of map-robust is centred on Winter's SESC of these segments (none without them, with
/// a warning). `sesc identify` and the daemon's calibration both use it.
pub fn estimation_options(
    method: crate::identify::EstimationMethod,
    model: &SescModel,
    body: Option<&BodyMeasurements>,
    height_m: Option<f64>,
) -> crate::identify::EstimationOptions {
    let winter = body.and_then(|b| literature_parameters(Table::Winter, b, height_m).ok());
    if method == crate::identify::EstimationMethod::MapRobust && winter.is_none() {
        tracing::warn!("no segment lengths measured: identifying without the prior");
    }
    method.options(model, winter.as_ref())
}

impl Estimator {
    pub fn from_profile(profile: &Profile) -> Estimator {
        Estimator {
            name: Model::Sesc.name(),
            label: format!("sesc ({})", profile.model.label()),
            model: profile.model,
            parameters_m: profile.parameters_m(),
            uncertainty: ComUncertainty::from_report(&profile.report),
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
            uncertainty: None,
        })
    }

    pub fn centre_of_mass(&self, pose: &BodyPose) -> Vector3<f64> {
        self.model.centre_of_mass(pose, &self.parameters_m)
    }

    /// The CoM projection's standard deviation per board axis at this pose, mm; None without
    /// a covariance (a literature table, a profile written before it).
    /// A pose with an inferred limb (a hand absent, its forearm put along the upper arm) adds
    /// that limb's share ([`SescModel::inferred_com_sd_m`]) in quadrature.
    pub fn com_sd_mm(&self, pose: &BodyPose) -> Option<[f64; 2]> {
        let inferred_mm = self.model.inferred_com_sd_m(pose, &self.parameters_m) * 1000.0;
        self.uncertainty.as_ref().map(|u| {
            u.com_sd_mm(&self.model, pose)
                .map(|sd| (sd * sd + inferred_mm * inferred_mm).sqrt())
        })
    }
}

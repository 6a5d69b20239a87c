//! `--profile`, `--model` and `--force`: how `sesc replay`, `export`, `metrics` and `report`
//! choose the CoM model, declared once (the same flags and help everywhere, flattened into
//! each command's arguments) and resolved once ([`ModelArgs::estimator`]: the profile checked
//! against the recording's subject, refused unless `--force`). `sesc validate` compares several
//! models at once (`--model` repeatable, beside `--profile`), so it declares its own.

use std::path::PathBuf;

use sesc::profile::{Estimator, Profile};

use super::{check_profile_subject, estimators, Analysed, CliResult, LiteratureChoice};

/// `--force` alone (no profile to force).
pub const FORCE_WITHOUT_PROFILE: &str = "--force is about a profile: give --profile too";

#[derive(clap::Args, Debug, Clone, Default)]
pub struct ModelArgs {
    /// The subject's profile from `sesc identify`.
    #[arg(long, value_name = "PROFILE.json", conflicts_with = "model")]
    pub profile: Option<PathBuf>,
    /// A literature model instead of a profile.
    #[arg(long, value_enum)]
    pub model: Option<LiteratureChoice>,
    /// Use the profile (--profile, or for `sesc report SESSION_ID` the store's) even when the
    /// recording's subject (id or measured segment lengths) is not the profile's.
    #[arg(long)]
    pub force: bool,
}

impl ModelArgs {
    /// Whether a model was asked for.
    pub fn is_given(&self) -> bool {
        self.profile.is_some() || self.model.is_some()
    }

    /// The profile of `--profile`, read, with its path (the name its messages give it).
    pub fn read_profile(&self) -> CliResult<Option<(Profile, PathBuf)>> {
        Ok(match &self.profile {
            Some(path) => Some((Profile::read(path)?, path.clone())),
            None => None,
        })
    }

    /// The estimator for `analysed`: `loaded` (a profile read elsewhere, the store's, with its
    /// name) or `--profile`, checked against the recording's subject; else `--model`. Neither:
    /// an error that names both flags.
    pub fn estimator(
        &self,
        analysed: &Analysed,
        loaded: Option<&(Profile, PathBuf)>,
    ) -> CliResult<Estimator> {
        let profile = match loaded {
            Some(p) => Some(p.clone()),
            None => self.read_profile()?,
        };
        match &profile {
            Some((p, path)) => check_profile_subject(p, path, analysed, self.force)?,
            None if self.force => return Err(FORCE_WITHOUT_PROFILE.into()),
            None => {}
        }
        let models: Vec<LiteratureChoice> = self.model.into_iter().collect();
        let profile = profile.map(|(p, _)| p);
        Ok(estimators(analysed, profile.as_ref(), &models)?.remove(0))
    }
}

//! `profile = "FILE"` in a dataset spec: a realism profile (`sim::profile`) for
//! every run. Its sensor model and robot field apply to each run; its distortion
//! (a built-in name) and σ are the defaults of the spec's `distortions` and
//! `noise_ut`, which override them as `magsim generate`'s flags do. A spec without
//! `worlds` runs in the profile's world; a spec's `worlds` list, when given, names
//! the worlds, as `--world` overrides a profile's for `generate`. The manifest
//! records the profile's entry and the sha256 of its bytes with every run.

use toml::Spanned;

use super::spec::{sha256_hex, Source};
use crate::error::Result;

/// A spec's profile, loaded and checked.
pub struct SpecProfile {
    /// The entry as the spec writes it (relative to the spec).
    pub entry: String,
    pub sha256: String,
    pub profile: sim::profile::Profile,
}

impl SpecProfile {
    /// What a run takes from the profile itself (the spec's lists give the rest).
    pub fn realism(&self) -> sim::profile::Profile {
        sim::profile::Profile {
            sensor_model: self.profile.sensor_model.clone(),
            robot_field: self.profile.robot_field.clone(),
            ..Default::default()
        }
    }
}

/// The `profile` entry, loaded beside the spec; an error names the spec's line.
pub(super) fn profile(
    entry: Option<&Spanned<String>>,
    src: &Source,
) -> Result<Option<SpecProfile>> {
    let Some(entry) = entry else {
        return Ok(None);
    };
    let at = |message: String| src.error_at(entry.span(), message);
    let file = src.beside(entry.get_ref());
    let bytes = std::fs::read(&file)
        .map_err(|e| at(format!("cannot read profile {}: {e}", file.display())))?;
    let profile = sim::profile::Profile::from_file(&file).map_err(|e| at(e.to_string()))?;
    // The sensor model is resolved now, so a bad model file fails before any run.
    if let Some(model) = &profile.sensor_model {
        sim::sensor_model::SensorModel::resolve(model).map_err(|e| at(e.to_string()))?;
    }
    if let Some(d) = &profile.distortion {
        if !["default", "random", "identity"].contains(&d.as_str()) {
            return Err(at(format!(
                "profile {}: in a dataset a profile's distortion is a built-in name (default, random, identity), got '{d}'; list files under the spec's distortions",
                file.display()
            )));
        }
    }
    Ok(Some(SpecProfile {
        entry: entry.get_ref().clone(),
        sha256: sha256_hex(&bytes),
        profile,
    }))
}

/// The defaults of `distortions` and `noise_ut`: the profile's, else "default" and
/// the ideal readout's 0.2 µT.
pub(super) fn defaults(profile: Option<&SpecProfile>) -> (String, f64) {
    let p = profile.map(|p| &p.profile);
    (
        p.and_then(|p| p.distortion.clone())
            .unwrap_or_else(|| "default".into()),
        p.and_then(|p| p.noise_ut)
            .unwrap_or(sim::run::RunConfig::default().noise_ut),
    )
}

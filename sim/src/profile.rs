//! A realism profile (`magsim generate --profile FILE`): one TOML naming the
//! effects of a run, so that "a consumer sensor on a noisy robot in a busy
//! warehouse" is a file, not a line of flags. Every key is optional; paths are
//! relative to the profile's folder; a flag given on the command line overrides
//! the profile's value.
//!
//! ```toml
//! sensor_model = "lis3mdl"                       # a name or a model file
//! robot_field = "../../robots/scout_mini.field.toml"
//! world = "../warehouse-busy.toml"               # movers, mains
//! distortion = "default"
//! noise_ut = 0.2                                 # the ideal sensor's σ
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Result};

/// A parsed profile, its paths resolved against its folder.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Profile {
    /// `--sensor-model`: a builtin name, or a file's path (resolved).
    pub sensor_model: Option<String>,
    pub robot_field: Option<PathBuf>,
    pub world: Option<PathBuf>,
    pub distortion: Option<String>,
    pub noise_ut: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileProfile {
    // For the file's readers; a run does not use them.
    #[serde(default)]
    #[allow(dead_code)]
    name: Option<String>,
    #[serde(default)]
    #[allow(dead_code)]
    description: Option<String>,
    sensor_model: Option<String>,
    robot_field: Option<PathBuf>,
    world: Option<PathBuf>,
    distortion: Option<String>,
    noise_ut: Option<f64>,
}

impl Profile {
    /// Read a profile and check what it names: the sensor model (name or file),
    /// the robot-field file's existence, the world's existence. An error names the
    /// profile and the line of the key (or the named file's own line).
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        let parsed: FileProfile = toml::from_str(&text).map_err(|e| Error::Parse {
            path: Some(path.into()),
            line: e
                .span()
                .map(|s| magsim_msgs::error::line_of(&text, s.start)),
            message: e.message().to_string(),
        })?;
        let at = |key: &str, message: String| Error::Parse {
            path: Some(path.into()),
            line: crate::sensor_model::line_of_key(&text, key),
            message,
        };
        let dir = path.parent().unwrap_or(Path::new("."));
        let relative = |p: &Path| {
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                dir.join(p)
            }
        };
        let sensor_model = match parsed.sensor_model {
            Some(name) if name == "ideal" || crate::sensor_model::builtin(&name).is_some() => {
                Some(name)
            }
            Some(file) if file.ends_with(".toml") => {
                Some(relative(Path::new(&file)).to_string_lossy().into_owned())
            }
            Some(other) => {
                return Err(at(
                    "sensor_model",
                    format!(
                        "unknown sensor model '{other}' (known: ideal, {}; or a .toml file)",
                        crate::sensor_model::BUILTIN_NAMES.join(", ")
                    ),
                ))
            }
            None => None,
        };
        let existing = |key: &str, p: Option<PathBuf>| -> Result<Option<PathBuf>> {
            match p.map(|p| relative(&p)) {
                Some(p) if !p.is_file() => {
                    Err(at(key, format!("{key}: no such file {}", p.display())))
                }
                other => Ok(other),
            }
        };
        if let Some(n) = parsed.noise_ut {
            if !(n.is_finite() && n >= 0.0) {
                return Err(at("noise_ut", format!("noise_ut must be ≥ 0 µT, got {n}")));
            }
        }
        Ok(Self {
            sensor_model,
            robot_field: existing("robot_field", parsed.robot_field)?,
            world: existing("world", parsed.world)?,
            distortion: parsed.distortion,
            noise_ut: parsed.noise_ut,
        })
    }
}

impl Profile {
    /// This profile under `over`: each value `over` sets replaces this one's (the
    /// command line's flags over a profile's keys).
    pub fn under(self, over: Profile) -> Profile {
        Profile {
            sensor_model: over.sensor_model.or(self.sensor_model),
            robot_field: over.robot_field.or(self.robot_field),
            world: over.world.or(self.world),
            distortion: over.distortion.or(self.distortion),
            noise_ut: over.noise_ut.or(self.noise_ut),
        }
    }

    /// Set what the profile names on a run's settings (the world aside, which the
    /// caller loads): the sensor model, the robot field (placed on `robot`'s
    /// wheels), the distortion and the ideal sensor's σ; the rest stays.
    pub fn apply(
        &self,
        config: &mut crate::run::RunConfig,
        robot: &crate::robot::Robot,
    ) -> Result<()> {
        if let Some(name) = &self.sensor_model {
            config.sensor_model = crate::sensor_model::SensorModel::resolve(name)?;
        }
        if let Some(path) = &self.robot_field {
            config.robot_field = Some(crate::robot_field::RobotField::from_file(path, robot)?);
        }
        if let Some(d) = &self.distortion {
            config.distortion = d.parse().unwrap_or_else(|never| match never {});
        }
        if let Some(n) = self.noise_ut {
            if !(n.is_finite() && n >= 0.0) {
                return Err(Error::Invalid {
                    what: format!("the ideal sensor's σ must be a finite number ≥ 0 µT, got {n}"),
                });
            }
            config.noise_ut = n;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_profiles_load_and_bad_ones_name_file_and_line() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../worlds/profiles");
        for name in ["ideal", "lab-grade", "consumer", "busy-floor", "everything"] {
            let p = Profile::from_file(&Path::new(dir).join(format!("{name}.toml")));
            assert!(p.is_ok(), "{name}: {p:?}");
        }
        let tmp = std::env::temp_dir().join(format!("magsim-profile-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        let bad = tmp.join("bad.toml");
        for (text, want) in [
            (
                "name = \"x\"\nsensor_model = \"hmc5883\"\n",
                "bad.toml:2: unknown sensor model 'hmc5883'",
            ),
            ("noise_ut = -1\n", "bad.toml:1: noise_ut must be ≥ 0"),
            (
                "\nrobot_field = \"missing.toml\"\n",
                "bad.toml:2: robot_field: no such file",
            ),
            ("speed = 3\n", "bad.toml:1:"),
        ] {
            std::fs::write(&bad, text).unwrap();
            let e = Profile::from_file(&bad).unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
        std::fs::remove_dir_all(&tmp).ok();
    }
}

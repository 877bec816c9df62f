//! What opens a run's log: the `magsim` metadata record (the settings), the world
//! file and the URDF as attachments, `/tf_static` and `/truth/calibration`.

use std::collections::BTreeMap;

use magsim_msgs as msgs;
use msgs::topics;

use super::RunConfig;
use crate::error::Result;
use crate::robot::Robot;
use crate::sensors::Calibration;
use crate::world::{Route, World};
use magsim_msgs::LogWriter;

/// Everything the header records about a run.
pub(super) struct Header<'a> {
    pub(super) world: &'a World,
    pub(super) world_text: &'a str,
    pub(super) robot: &'a Robot,
    pub(super) config: &'a RunConfig,
    pub(super) route: &'a Route,
    pub(super) distortions: &'a [Calibration],
    pub(super) dipoles: usize,
    /// Physics steps per second: the magnetometers' and ground truth's rate.
    pub(super) step_rate_hz: u32,
}

impl Header<'_> {
    pub(super) fn write(&self, log: &mut LogWriter) -> Result<()> {
        log.metadata(topics::METADATA_NAME, self.settings())?;
        log.attach("world.toml", "application/toml", self.world_text.as_bytes())?;
        log.attach(
            "robot.urdf",
            "application/xml",
            self.robot.urdf_text.as_bytes(),
        )?;
        self.write_frames(log)?;
        self.write_calibration(log)
    }

    /// The run's settings, as the `magsim` metadata record.
    fn settings(&self) -> BTreeMap<String, String> {
        let (world, robot, config, route) = (self.world, self.robot, self.config, self.route);
        let mut settings = BTreeMap::new();
        let mut set = |k: &str, v: String| {
            settings.insert(k.to_string(), v);
        };
        set("version", env!("CARGO_PKG_VERSION").into());
        set("world", world.name.clone());
        set("robot", robot.name.clone());
        set("route", route.name.clone());
        set("route_kind", format!("{:?}", route.kind).to_lowercase());
        set("seed", config.seed.to_string());
        set(
            "duration_s",
            config
                .duration_s
                .map(|d| d.to_string())
                .unwrap_or_else(|| "route".into()),
        );
        set("distortion", config.distortion.to_string());
        set("noise_ut", config.noise_ut.to_string());
        set("mag_rate_hz", self.step_rate_hz.to_string());
        set(
            "odom_rate_hz",
            format!("{}", self.step_rate_hz / config.odom_every),
        );
        set("ground_truth_rate_hz", self.step_rate_hz.to_string());
        set("sensors", robot.sensors.len().to_string());
        set("dipoles", self.dipoles.to_string());
        set("magnetics_seed", world.magnetics.seed.to_string());
        set("wheel_radius_m", robot.wheel_radius_m.to_string());
        set(
            "odometry_effective_track_m",
            (robot.track_m * config.track_scale).to_string(),
        );
        set("units", "SI: tesla, metres, radians, seconds".into());
        if let Some(model) = &config.sensor_model {
            set("sensor_model", model.name.clone());
            if let Some(rate) = model.rate_hz {
                set("sensor_rate_hz", rate.to_string());
            }
        }
        settings
    }

    /// `/tf_static`: each sensor's frame on `base_link`.
    fn write_frames(&self, log: &mut LogWriter) -> Result<()> {
        let stamp = msgs::Time::from_nanos(0);
        let transforms = self
            .robot
            .sensors
            .iter()
            .map(|s| {
                let pose = msgs::Pose::from_isometry(&s.base_from_sensor);
                msgs::TransformStamped {
                    header: msgs::Header {
                        stamp,
                        frame_id: "base_link".into(),
                    },
                    child_frame_id: s.frame_id.clone(),
                    transform: msgs::Transform {
                        translation: pose.position,
                        rotation: pose.orientation,
                    },
                }
            })
            .collect();
        log.write(topics::TF_STATIC, 0, &msgs::TfMessage { transforms })?;
        Ok(())
    }

    /// `/truth/calibration`: each sensor's true distortion (C, and b in T).
    fn write_calibration(&self, log: &mut LogWriter) -> Result<()> {
        for (s, d) in self.robot.sensors.iter().zip(self.distortions) {
            log.write(topics::TRUTH_CALIBRATION, 0, &d.to_msg(&s.frame_id))?;
        }
        Ok(())
    }
}

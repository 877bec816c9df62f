//! The calibration (distortion) file, for a robot with the Scout Mini's eight
//! sensors.

use super::{kind_of, text, Outcome};

pub const DICTIONARY: &[&str] = &[
    "[[sensor]]",
    "frame_id",
    "\"mag_0\"",
    "\"mag_7\"",
    "\"mag_8\"",
    "c",
    "b_ut",
    " = ",
    "\n",
    "[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]",
    "[0.0, 0.0, 0.0]",
    "[",
    "]",
    ",",
];

pub fn run(data: &[u8]) -> Outcome {
    let Some(text) = text(data) else {
        return "not UTF-8".into();
    };
    let frames: Vec<String> = (0..8).map(magsim_msgs::mag_frame).collect();
    match magsim_msgs::calibration::from_str(text, &frames) {
        Ok(thetas) => {
            for t in &thetas {
                assert!(t.theta().iter().all(|v| v.is_finite()), "{t:?}");
                let raw = t.distort(&nalgebra::Vector3::new(20.0, 5.0, -44.0));
                assert!(raw.iter().all(|v| v.is_finite()), "{t:?}");
            }
            "Ok".into()
        }
        Err(e) => kind_of(&e),
    }
}

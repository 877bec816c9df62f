//! A wrong start with uncalibrated sensors on the warehouse (issue 14's
//! kidnapping criterion, on a generated log instead of the unit tests'
//! synthetic floor): RoSLAC from the identity θ, started 2 m and 30° off the
//! true start on the default distortions' raw readings, with the demo's GP map.

use estimator::localizer::Planar;
use estimator::score::{timeline, EstimateTrack};
use estimator::session::{estimate_files, SessionConfig, StartNoise};
use sim::run::RunConfig;

/// While θ is its prior the consistency test cannot see a wrong place (it
/// expects the hard iron's tens of µT), so the start check, a joint search
/// beside the tracking, is what finds it (`roslac::lost`; before it, seed 51
/// from this offset was 20 m off, saying `tracking`). `lost` is raised within
/// 5 s, and from 10 s on the error's median is under 0.15 m and its worst under
/// 0.5 m: the position is found, but on this route's first straight aisle the
/// heading only roughly (a hard iron still unknown absorbs a heading error
/// until the robot turns), so the bound is not the synthetic floor's 0.2 m.
/// Measured from this offset on seeds 51, 55, 56 (README, "Knowing when it is
/// lost"): lost at 2.7 s, median 0.05–0.08 m, worst 0.20–0.21 m; the bounds are
/// twice that. (From the README's other offset the check's heading was 10° off
/// on two seeds: worst 0.52 and 0.74 m.)
#[test]
fn a_wrong_start_with_uncalibrated_sensors_is_found_on_the_warehouse() {
    let (dir, map) = super::gp_map();
    let (log, _) = super::common::generate(
        dir.path(),
        "wrong-start.mcap",
        &RunConfig {
            seed: 57,
            duration_s: Some(30.0),
            ..Default::default()
        },
    );
    let config = SessionConfig {
        start_noise: StartNoise {
            offset: Planar::new(1.2, 1.6, 30f64.to_radians()),
            ..Default::default()
        },
        ..Default::default()
    };
    let outcome = estimate_files(&log, map, None, config).expect("estimate runs");
    let truth = estimator::log::read_truth(&log).unwrap();
    let frames = timeline(&truth, &EstimateTrack::from_outcome(&outcome));
    let t0 = frames[0].t_ns;
    let at = |f: &estimator::score::integrity::TimelineFrame| (f.t_ns - t0) as f64 * 1e-9;
    let error = |f: &estimator::score::integrity::TimelineFrame| {
        (f.estimate[0] - f.truth[0]).hypot(f.estimate[1] - f.truth[1])
    };
    let lost_at = frames
        .iter()
        .find(|f| {
            f.health
                .is_some_and(|h| h.state == estimator::roslac::TrackState::Lost)
        })
        .map(at);
    assert!(
        lost_at.is_some_and(|t| t <= 5.0),
        "lost raised at {lost_at:?} s"
    );
    let mut after: Vec<f64> = frames.iter().filter(|f| at(f) >= 10.0).map(error).collect();
    after.sort_by(f64::total_cmp);
    let (median, worst) = (after[after.len() / 2], after[after.len() - 1]);
    eprintln!(
        "wrong start: lost at {lost_at:?} s, error from 10 s: median {median:.3} m, \
         worst {worst:.3} m"
    );
    assert!(
        median < 0.15 && worst < 0.5,
        "median {median:.3} m, worst {worst:.3} m"
    );
}

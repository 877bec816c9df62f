//! RoSLAC's losses, searches and hand-overs in closed loop on the kidnapping
//! floor ([`crate::test_floor::Kidnap`]).

use super::super::probation::Probation;
use super::*;

/// RoSLAC on the kidnapping scenario's floor, started at `start`.
fn on_kidnap_floor<F>(kidnap: &crate::test_floor::Kidnap<F>, start: Planar) -> Roslac {
    Roslac::new(
        RoslacConfig::default(),
        kidnap.map.clone(),
        kidnap.extrinsics.clone(),
        start,
        kidnap.z0,
    )
    .with_seed(1)
}

/// A hand-over from a search, as `search_step` leaves it: the estimate at `found`,
/// which becomes the last good pose, on probation against `replaced`, undone only
/// with a lead of `margin`.
fn force_handover(roslac: &mut Roslac, found: Planar, replaced: Planar, margin: f64) {
    roslac.pose = found;
    roslac.good = Some((found, roslac.last_odom.expect("moving")));
    roslac.probation = Some(Probation::new(replaced, roslac.health.sigma_r_ut(), margin));
}

/// A four-sensor array driving a 5 m circle at 1 m/s, started 2 m and 30° off,
/// then teleported 2 m after a minute without odometry knowing: each time the loss
/// is declared within 5 s and tracking (error under 0.2 m) regained within 30 s,
/// from readings and odometry alone (the kidnapping criterion).
#[test]
fn a_wrong_start_and_a_kidnap_are_detected_and_recovered() {
    let kidnap = crate::test_floor::Kidnap::new();
    let mut roslac = on_kidnap_floor(&kidnap, kidnap.start());
    let log = kidnap.run(|odom, readings| roslac.step(odom, readings));
    kidnap.assert_detected_and_recovered(&log);
    // Both hand-overs were right, and kept on probation.
    assert_eq!(roslac.undone_handovers, 0);
}

/// The kidnapping run read by distorted sensors (hard iron of 5–9 µT), RoSLAC
/// from the identity θ: the wrong start is met with θ still its prior, which
/// misfits every pose by the hard iron, so the search carries a θ per particle
/// (a joint search); the kidnap comes after θ has been learnt. Each is declared
/// within 5 s and recovered within 30 s, as with ideal sensors; the θ learnt
/// calibrates the floor's mean field, read at any heading, to within 0.5 µT
/// (the identity misses it by the 5–9 µT of hard iron). (Its b_z alone is not
/// told from C's vertical column on a level floor.)
#[test]
fn a_wrong_start_with_an_uncalibrated_array_is_recovered_by_a_joint_search() {
    let kidnap = crate::test_floor::Kidnap::new().distorted();
    let mut roslac = on_kidnap_floor(&kidnap, kidnap.start());
    let mut searches = Vec::new();
    let log = kidnap.run(|odom, readings| {
        let searching = roslac.search.is_some();
        let estimate = roslac.step(odom, readings);
        if let (false, Some(search)) = (searching, roslac.search.as_ref()) {
            searches.push((roslac.travelled_m, search.joint()));
        }
        estimate
    });
    kidnap.assert_detected_and_recovered(&log);
    assert_eq!(searches.first().map(|s| s.1), Some(true), "{searches:?}");
    let mean_field = Vector3::new(18.0, 4.0, -42.0);
    for (learnt, truth) in roslac.reported.iter().zip(&kidnap.distortion) {
        for k in 0..8 {
            let field = crate::localizer::rot_z(f64::from(k) * 0.785) * mean_field;
            let error = (learnt.apply(&truth.distort(&field)) - field).norm();
            assert!(error < 0.5, "{error:.2} µT: {learnt:?} against {truth:?}");
        }
    }
}

/// A hand-over on probation, in closed loop on the informative floor: a search
/// that handed over to a place 1.6 m off (forced here; on the changed warehouse
/// a wrong place that fits the readings beside an unmapped pallet does it) is
/// undone within two windows of travel, back to the pose it replaced, which is
/// then where a new search would start; one that handed over to the right place,
/// replacing a pose 1.6 m off, is confirmed after `confirm_m` and kept.
#[test]
fn a_hand_over_is_undone_when_the_pose_it_replaced_explains_the_readings_after() {
    let kidnap = crate::test_floor::Kidnap::new();
    const HANDOVER_M: f64 = 20.0;
    let sideways = Planar::new(0.0, 1.6, 0.0);
    for wrong in [true, false] {
        let mut roslac = on_kidnap_floor(&kidnap, kidnap.true_start());
        let (mut frame, mut handover_frame, mut undo_checked) = (0, None, false);
        let log = kidnap.run_without_kidnap(|odom, readings| {
            if handover_frame.is_none() && roslac.travelled_m >= HANDOVER_M {
                handover_frame = Some(frame);
                let (found, replaced) = match wrong {
                    true => (roslac.pose.compose(&sideways), roslac.pose),
                    false => (roslac.pose, roslac.pose.compose(&sideways)),
                };
                force_handover(&mut roslac, found, replaced, (3000f64).ln());
            }
            frame += 1;
            let estimate = roslac.step(odom, readings);
            if roslac.undone_handovers == 1 && !undo_checked {
                undo_checked = true;
                assert_eq!(roslac.good.map(|(pose, _)| pose), Some(roslac.pose));
            }
            estimate
        });
        let t0 = log[handover_frame.expect("handed over")].0;
        // The circle is driven at 1 m/s: a window of travel is `window_m` seconds.
        let after = |s: f64| log.iter().filter(move |(t, ..)| *t >= t0 + s);
        let window_s = roslac.config.window_m;
        if wrong {
            assert_eq!(roslac.undone_handovers, 1);
            assert!(
                after(2.0 * window_s).all(|(_, err, _)| *err < 0.2),
                "{:?}",
                after(0.0).step_by(50).take(10).collect::<Vec<_>>()
            );
        } else {
            assert_eq!(roslac.undone_handovers, 0);
            assert!(roslac.probation.is_none(), "confirmed");
            assert!(after(0.0).all(|(_, err, _)| *err < 0.2));
        }
        assert!(
            log.iter().all(|(.., s)| *s != Some(TrackState::Lost)),
            "wrong {wrong}: {:?}",
            log.iter()
                .filter(|(.., s)| *s == Some(TrackState::Lost))
                .take(3)
                .collect::<Vec<_>>()
        );
    }
}

/// A loss while a hand-over is on probation searches from the hypothesis that
/// leads: a hand-over forced 1.6 m off whose undo needs an unreachable margin is
/// declared lost at the wrong place, and the search starts from the pose it had
/// replaced, refined alongside, not from the wrong one.
#[test]
fn a_loss_on_probation_searches_from_the_leading_hypothesis() {
    let kidnap = crate::test_floor::Kidnap::new();
    let mut roslac = on_kidnap_floor(&kidnap, kidnap.true_start());
    let (mut handed_over, mut searched_from) = (false, None);
    kidnap.run_without_kidnap(|odom, readings| {
        if !handed_over && roslac.travelled_m >= 20.0 {
            handed_over = true;
            let replaced = roslac.pose;
            let found = replaced.compose(&Planar::new(0.0, 1.6, 0.0));
            force_handover(&mut roslac, found, replaced, f64::INFINITY);
        }
        let replaced = roslac.probation.as_ref().map(|p| p.replaced);
        let estimate = roslac.step(odom, readings);
        if let (Some(replaced), true, None) = (replaced, roslac.search.is_some(), searched_from) {
            searched_from = Some((replaced, roslac.good.expect("a start").0));
        }
        estimate
    });
    let (replaced, start) = searched_from.expect("lost on probation");
    let d = ((start.x - replaced.x).powi(2) + (start.y - replaced.y).powi(2)).sqrt();
    assert!(
        d < 0.05,
        "the search starts {d:.2} m from the replaced pose"
    );
    assert_eq!(roslac.undone_handovers, 0);
}

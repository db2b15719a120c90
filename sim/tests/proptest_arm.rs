//! Property tests of the AUBO i5 kinematics: inverse kinematics inverts forward
//! kinematics for random reachable joint vectors.

use nalgebra::Isometry3;
use proptest::prelude::*;
use sim::robot::arm::{Arm, IkOptions};

/// Pose difference `(position m, rotation angle rad)` between two flange poses, computed directly (not
/// through `Arm::pose_error`, which the IK itself minimises).
fn pose_distance(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let dp = (a.translation.vector - b.translation.vector).norm();
    let dr = a.rotation.angle_to(&b.rotation);
    (dp, dr)
}

/// A joint vector strictly inside the AUBO i5's limits (a 0.02 rad margin).
fn joints() -> impl Strategy<Value = [f64; 6]> {
    let arm = Arm::aubo_i5();
    let ranges: Vec<_> = (0..6).map(|i| (arm.lower_limits_rad[i] + 0.02)..(arm.upper_limits_rad[i] - 0.02)).collect();
    (ranges[0].clone(), ranges[1].clone(), ranges[2].clone(), ranges[3].clone(), ranges[4].clone(), ranges[5].clone())
        .prop_map(|(a, b, c, d, e, f)| [a, b, c, d, e, f])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// For random joints `q` and a seed within ±0.3 rad of them per joint (how the capture planner seeds IK),
    /// IK of `FK(q)` succeeds with joints inside the limits, and `FK(IK(FK(q)))` equals `FK(q)` within
    /// 1e-4 m / 1e-4 rad (the IK's own default tolerance is 1e-6, checked too).
    #[test]
    fn ik_inverts_fk_from_a_nearby_seed(q in joints(), offsets in prop::array::uniform6(-0.3f64..0.3)) {
        let arm = Arm::aubo_i5();
        let goal = arm.forward_kinematics(&q);
        let mut seed = q;
        for (s, o) in seed.iter_mut().zip(offsets) {
            *s += o;
        }
        let opts = IkOptions::default();
        let solved = arm.inverse_kinematics(&goal, &seed, &opts);
        prop_assert!(solved.is_ok(), "q {q:?}, seed {seed:?}: {:?}", solved.err());
        let q_ik = solved.unwrap_or_default();
        prop_assert!(arm.within_limits(&q_ik), "{q_ik:?} outside the limits");
        let (dp, dr) = pose_distance(&arm.forward_kinematics(&q_ik), &goal);
        prop_assert!(dp <= 1e-4 && dr <= 1e-4, "q {q:?} -> {q_ik:?}: {dp} m, {dr} rad");
        prop_assert!(dp <= 2.0 * opts.position_tolerance_m && dr <= 2.0 * opts.rotation_tolerance_rad,
            "beyond the IK tolerance: {dp} m, {dr} rad");
    }

    /// IK is a pure function of its inputs (fixed-seed restarts), and solving again from its own answer
    /// returns that answer's pose.
    #[test]
    fn ik_is_deterministic_and_idempotent(q in joints(), offsets in prop::array::uniform6(-0.3f64..0.3)) {
        let arm = Arm::aubo_i5();
        let goal = arm.forward_kinematics(&q);
        let mut seed = q;
        for (s, o) in seed.iter_mut().zip(offsets) {
            *s += o;
        }
        let opts = IkOptions::default();
        let a = arm.inverse_kinematics(&goal, &seed, &opts);
        let b = arm.inverse_kinematics(&goal, &seed, &opts);
        prop_assert_eq!(&a.as_ref().ok(), &b.as_ref().ok());
        if let Ok(qa) = a {
            let again = arm.inverse_kinematics(&arm.forward_kinematics(&qa), &qa, &opts);
            prop_assert!(again.is_ok());
            let (dp, dr) = pose_distance(&arm.forward_kinematics(&again.unwrap_or_default()), &goal);
            prop_assert!(dp <= 1e-4 && dr <= 1e-4, "{dp} m, {dr} rad");
        }
    }

    /// Whole turns of a joint that stay inside the limits do not move the flange, and `wrap_and_clamp`
    /// brings such a wound joint vector back inside the limits with the same pose.
    #[test]
    fn whole_turns_keep_the_pose(q in joints(), joint in 0usize..6, turns in -2i32..=2) {
        let arm = Arm::aubo_i5();
        let mut wound = q;
        wound[joint] += f64::from(turns) * std::f64::consts::TAU;
        let back = arm.wrap_and_clamp(&wound);
        prop_assert!(arm.within_limits(&back));
        let (dp, dr) = pose_distance(&arm.forward_kinematics(&back), &arm.forward_kinematics(&q));
        prop_assert!(dp <= 1e-9 && dr <= 1e-9, "joint {joint} by {turns} turns: {dp} m, {dr} rad");
    }
}

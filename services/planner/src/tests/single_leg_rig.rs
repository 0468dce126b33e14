//! The single-leg rig (Fig. 10).

use super::*;

#[test]
fn the_rig_steps_one_leg_and_keeps_five_standing() {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let mut c = cfg();
    (c.gait, c.rig_leg, c.step_time_s) = (GaitKind::SingleLeg, "RM".into(), 2.0);
    let mut p = Planner::new(&c, Cycle::default(), &robot);
    let t0 = p.walk_start();
    let mut phases = std::collections::BTreeSet::new();
    for k in 0..4000u64 {
        let sp = p.step(&PlannerInputs {
            cycle: (t0 * 1000.0) as u64 + k,
            terrain: None,
            ..Default::default()
        });
        for (l, s) in sp.iter().enumerate() {
            if l == 4 {
                phases.insert(s.phase);
            } else {
                assert_eq!(s.phase, phase::SUPPORT);
                assert_eq!(s.foot_pos[0], robot.stance[l][0]);
            }
        }
        let total: f64 = sp.iter().map(|s| s.force_desired).sum();
        assert!((total - robot.weight()).abs() < 1e-6, "{k}: {total}");
        if sp[4].phase == phase::TRANSITION {
            assert_eq!(sp[4].force_desired, 6000.0);
        }
    }
    assert_eq!(phases.len(), 3, "{phases:?}");
}

#[test]
fn the_rig_ramp_profile_sets_the_support_force() {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let mut c = cfg();
    (c.gait, c.step_time_s, c.rig_profile) = (GaitKind::SingleLeg, 2.0, RigProfile::Ramp);
    let mut p = Planner::new(&c, Cycle::default(), &robot);
    // support starts 0.75 + 0.5 s into the period; 0.5 s later: 6000 + 4000 x 0.5
    let t = p.walk_start() + 1.75;
    let sp = p.step(&PlannerInputs {
        cycle: (t * 1000.0).round() as u64,
        terrain: None,
        ..Default::default()
    });
    assert_eq!(sp[1].phase, phase::SUPPORT);
    assert!(
        (sp[1].force_desired - 8000.0).abs() < 1e-6,
        "{}",
        sp[1].force_desired
    );
    let total: f64 = sp.iter().map(|s| s.force_desired).sum();
    assert!((total - robot.weight()).abs() < 1e-6);
}

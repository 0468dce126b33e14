//! The gait timeline: swing groups, continuity, reach, the transition force.

use super::*;

/// The tripod: three legs of one group swing, or all six are down; the swing groups
/// alternate; the weight is carried throughout; feet continuous and reachable.
#[test]
fn the_tripod_swings_three_legs_at_a_time() {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let mut p = tripod();
    let t0 = p.walk_start();
    let start = (t0 * 1000.0).round() as u64;
    let mut last = p.step(&PlannerInputs {
        cycle: start,
        terrain: None,
        ..Default::default()
    });
    let mut groups_seen = [false; 2];
    for n in start + 1..start + 12_000 {
        let sp = p.step(&PlannerInputs {
            cycle: n,
            terrain: None,
            ..Default::default()
        });
        let swinging: Vec<usize> = (0..LEGS).filter(|&l| sp[l].phase == phase::SWING).collect();
        match swinging.as_slice() {
            [] => {}
            [a, b, c] => {
                let g = TRIPODS
                    .iter()
                    .position(|t| t == &[*a, *b, *c])
                    .expect("a tripod");
                groups_seen[g] = true;
            }
            other => panic!("cycle {n}: {other:?} swing"),
        }
        let total: f64 = sp.iter().map(|s| s.force_desired).sum();
        assert!((total - 3550.0 * 9.81).abs() < 1e-6, "{n}: {total}");
        for l in 0..LEGS {
            let d = Vector3::from(sp[l].foot_pos) - Vector3::from(last[l].foot_pos);
            assert!(d.norm() < 2e-3, "leg {l} jumps at {n}");
            let leg = &robot.legs[l];
            let q = leg.ik(&Vector3::from(sp[l].foot_pos)).unwrap();
            assert!(leg.in_range(&q), "{n} {l}");
        }
        last = sp;
    }
    assert_eq!(groups_seen, [true, true]);
    // twice the speed of the four-leg gait's, nearly: fewer legs wait in support
    assert!(
        p.speed() > 1.8 * planner().speed(),
        "{} vs {}",
        p.speed(),
        planner().speed()
    );
}

#[test]
fn walking_has_two_legs_in_swing_or_six_down() {
    let mut p = planner();
    let t0 = p.walk_start();
    for k in 0..9000 {
        let sp = p.step(&PlannerInputs {
            cycle: ((t0 + k as f64 * 1e-3) * 1000.0).round() as u64,
            terrain: None,
            ..Default::default()
        });
        let swing = sp.iter().filter(|s| s.phase == phase::SWING).count();
        assert!(swing == 2 || swing == 0, "{k}: {swing}");
        let total: f64 = sp.iter().map(|s| s.force_desired).sum();
        assert!((total - 3550.0 * 9.81).abs() < 1e-6, "{k}: {total}");
        assert!(sp.iter().all(|s| s.force_desired >= 0.0));
    }
}

#[test]
fn feet_are_continuous_and_support_feet_move_back_at_body_speed() {
    let mut p = planner();
    let mut last = p.step(&PlannerInputs {
        cycle: 0,
        terrain: None,
        ..Default::default()
    });
    for n in 1..30_000u64 {
        let sp = p.step(&PlannerInputs {
            cycle: n,
            terrain: None,
            ..Default::default()
        });
        for l in 0..LEGS {
            let d = Vector3::from(sp[l].foot_pos) - Vector3::from(last[l].foot_pos);
            assert!(d.norm() < 2e-3, "leg {l} jumps {} at cycle {n}", d.norm());
            if sp[l].phase == phase::SUPPORT && last[l].phase == phase::SUPPORT {
                assert!((d.x / 1e-3 + p.speed()).abs() < 1e-6);
            }
        }
        last = sp;
    }
}

#[test]
fn every_foot_stays_reachable() {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let mut p = planner();
    for n in (0..30_000u64).step_by(7) {
        for sp in p.step(&PlannerInputs {
            cycle: n,
            terrain: None,
            ..Default::default()
        }) {
            let leg = &robot.legs[sp.leg as usize];
            let q = leg.ik(&Vector3::from(sp.foot_pos)).unwrap();
            assert!(leg.in_range(&q), "cycle {n} leg {} q {q:?}", sp.leg);
        }
    }
}

#[test]
fn transition_legs_expect_the_constant_force() {
    let mut p = planner();
    let t = p.walk_start() + 2.7; // in step 0's co-support
    let sp = p.step(&PlannerInputs {
        cycle: (t * 1000.0) as u64,
        terrain: None,
        ..Default::default()
    });
    for l in PAIRS[0] {
        assert_eq!(sp[l].phase, phase::TRANSITION);
        assert_eq!(sp[l].force_desired, 6000.0);
    }
}

//! What the planner takes for a cycle: the delayed terrain estimate, the clearance, the slope.

use super::*;

/// The estimate of n - TERRAIN_DELAY, none owed before; a stale one is used and counted;
/// the rest of the inputs is the state's, for n + PLAN_LEAD.
#[test]
fn the_planner_takes_the_delayed_estimate_and_plans_ahead_on_the_state() {
    assert_eq!(terrain_cycle(TERRAIN_DELAY - 1), None);
    assert_eq!(terrain_cycle(10), Some(10 - TERRAIN_DELAY));
    let e = sloped(0.1);
    let mut stale = 0;
    assert_eq!(take_terrain(Input::Exact(e), &mut stale), Some(e));
    assert_eq!(take_terrain(Input::Missing, &mut stale), None);
    assert_eq!(stale, 0);
    assert_eq!(take_terrain(Input::Stale(e), &mut stale), Some(e));
    assert_eq!(stale, 1);

    let mut state = RobotState::default();
    state.header.seq = 40;
    state.imu.rpy = [0.01, -0.02, 0.3];
    state.legs[2].foot_force = 5000.0;
    state.legs[4].foot_force_xyz = [1.0, 2.0, 3.0];
    let i = PlannerInputs::on_state(&state, Some(&e), None);
    assert_eq!(i.cycle, 40 + PLAN_LEAD);
    assert_eq!(i.yaw, Some(0.3));
    assert_eq!(i.rpy, Some(state.imu.rpy));
    assert_eq!(i.foot_force.unwrap()[2], 5000.0);
    assert_eq!(i.foot_force_xyz.unwrap()[4], [1.0, 2.0, 3.0]);
    assert!(i.terrain.is_some() && i.obstacles.is_none());
}

/// The estimated torso clearance under the safety zone lifts the target height until it
/// clears; a clear torso lets the lift go again, slowly.
#[test]
fn a_torso_too_near_the_ground_is_lifted() {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let c = PlannerConfig {
        posture: Some(posture_cfg()),
        ..cfg()
    };
    let mut p = Planner::new(&c, Cycle::default(), &robot);
    let mut est = sloped(0.0);
    let start = (p.walk_start() * 1000.0) as u64;
    let run = |p: &mut Planner, est: &TerrainEstimate, from: u64, n: u64| {
        for k in from..from + n {
            p.step(&PlannerInputs {
                cycle: k,
                terrain: Some(est),
                ..Default::default()
            });
        }
    };
    run(&mut p, &est, 0, start + 1000);
    assert_eq!(p.posture_report().unwrap().lift, 0.0);
    // 3 cm short of the zone for 0.2 s: 5 / s x 0.03 m x 0.2 s = 0.03 m
    est.clearance = posture_cfg().min_clearance_m - 0.03;
    run(&mut p, &est, start + 1000, 200);
    let lift = p.posture_report().unwrap().lift;
    assert!((lift - 0.03).abs() < 1e-3, "{lift}");
    // clear by 0.1 m: it gives way at 0.2 / s x 0.1 m = 0.02 m/s
    est.clearance = posture_cfg().min_clearance_m + 0.1;
    run(&mut p, &est, start + 1200, 1000);
    let after = p.posture_report().unwrap().lift;
    assert!((after - 0.01).abs() < 1e-3, "{after}");
    run(&mut p, &est, start + 2200, 1000);
    assert_eq!(p.posture_report().unwrap().lift, 0.0);
}

/// The setpoints when walking starts, the torso set by `cfg` against `est`.
fn at_walk_start(cfg: PlannerConfig, est: &TerrainEstimate) -> [LegSetpoint; LEGS] {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let mut p = Planner::new(&cfg, Cycle::default(), &robot);
    let n = (p.walk_start() * 1000.0) as u64;
    let mut sp = None;
    for k in 0..=n {
        sp = Some(p.step(&PlannerInputs {
            cycle: k,
            terrain: Some(est),
            ..Default::default()
        }));
    }
    sp.unwrap()
}

/// A level torso (pitch 0) on a 10 deg uphill slope: the feet planned in the torso frame
/// rise towards the front with the slope; parallel (pitch 10) they lie level. A roll alone
/// keeps them level along the slope and tilts them across.
#[test]
fn the_torso_pitch_is_set_against_the_estimated_slope() {
    let slope = 10f64.to_radians();
    let est = sloped(-slope);
    for (pitch, rise) in [(0.0, slope.tan()), (10.0, 0.0), (5.0, (slope / 2.0).tan())] {
        let cfg = PlannerConfig {
            torso_pitch_deg: Some(pitch),
            ..cfg()
        };
        let sp = at_walk_start(cfg, &est);
        // LF (front) and LR (rear), both down at the start of walking
        let (f, r) = (sp[0].foot_pos, sp[2].foot_pos);
        let measured = (f[2] - r[2]) / (f[0] - r[0]);
        assert!(
            (measured - rise).abs() < 1e-3,
            "pitch {pitch}: {measured} vs {rise}"
        );
    }
    // left side up 4 deg: the left feet lower in the torso frame
    let cfg = PlannerConfig {
        torso_roll_deg: Some(4.0),
        ..cfg()
    };
    let sp = at_walk_start(cfg, &est);
    let (f, r, lm, rm) = (
        sp[0].foot_pos,
        sp[2].foot_pos,
        sp[1].foot_pos,
        sp[4].foot_pos,
    );
    assert!(((f[2] - r[2]) / (f[0] - r[0])).abs() < 1e-3);
    let across = (lm[2] - rm[2]) / (lm[1] - rm[1]);
    assert!((across + 4f64.to_radians().tan()).abs() < 1e-3, "{across}");
}

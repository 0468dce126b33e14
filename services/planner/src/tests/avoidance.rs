//! Heading hold and obstacle avoidance (eq. 11).

use super::*;

fn avoiding(heading_deg: f64, gait: GaitKind) -> Planner {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    Planner::new(
        &PlannerConfig {
            gait,
            avoid: Some(hexmesh_config::AvoidConfig {
                heading_deg,
                ..avoid::tests::cfg()
            }),
            ..cfg()
        },
        Cycle::default(),
        &robot,
    )
}

/// Turning to a goal heading 30 deg left at the yaw-rate limit: every support foot stays
/// put on the ground (its world position from the odometry is constant), feet are
/// continuous and reachable, the weight is carried, and the heading is reached.
#[test]
fn turning_keeps_support_feet_on_their_ground_points() {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    for gait in [GaitKind::FourLeg, GaitKind::Tripod] {
        let mut p = avoiding(30.0, gait);
        let start = (p.walk_start() * 1000.0).round() as u64;
        let world = |pose: [f64; 3], f: [f64; 3]| {
            let (s, c) = pose[2].sin_cos();
            [pose[0] + c * f[0] - s * f[1], pose[1] + s * f[0] + c * f[1]]
        };
        let mut last = p.step(&PlannerInputs {
            cycle: start,
            ..Default::default()
        });
        let mut last_pose = p.pose;
        let mut max_rate: f64 = 0.0;
        for n in start + 1..start + 40_000 {
            let sp = p.step(&PlannerInputs {
                cycle: n,
                ..Default::default()
            });
            max_rate = max_rate.max((p.pose[2] - last_pose[2]).abs() / 1e-3);
            for l in 0..LEGS {
                let d = Vector3::from(sp[l].foot_pos) - Vector3::from(last[l].foot_pos);
                assert!(d.norm() < 2e-3, "{gait:?} leg {l} jumps at {n}");
                let leg = &robot.legs[l];
                let q = leg.ik(&Vector3::from(sp[l].foot_pos)).unwrap();
                assert!(
                    leg.in_range(&q),
                    "{gait:?} cycle {n} leg {l} unreachable: {q:?}"
                );
                if sp[l].phase != phase::SWING && last[l].phase != phase::SWING {
                    let (a, b) = (
                        world(last_pose, last[l].foot_pos),
                        world(p.pose, sp[l].foot_pos),
                    );
                    assert!(
                        (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-9,
                        "{gait:?} support foot {l} slides at {n}"
                    );
                }
            }
            let total: f64 = sp.iter().map(|s| s.force_desired).sum();
            assert!((total - robot.weight()).abs() < 1e-6);
            (last, last_pose) = (sp, p.pose);
        }
        assert!(max_rate <= 2f64.to_radians() + 1e-9, "{max_rate}");
        assert!(
            (p.pose[2].to_degrees() - 30.0).abs() < 0.5,
            "{gait:?} heading {}",
            p.pose[2].to_degrees()
        );
        assert_eq!(p.status(), WalkStatus::Walking);
    }
}

/// A wall across the way: the step under way ends, then all six feet stay down and still.
#[test]
fn a_wall_ahead_stops_the_walk_with_all_feet_down() {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let mut p = avoiding(0.0, GaitKind::FourLeg);
    let start = (p.walk_start() * 1000.0).round() as u64;
    let mut wall = Obstacles {
        count: 1,
        ..Default::default()
    };
    wall.obstacles[0] = ipc_types::ObstacleReport {
        class: 5,
        reserved: 0,
        position: [7.0, 0.0, 0.0],
        size: [0.4, 16.0, 2.0],
    };
    for n in start..start + 4000 {
        wall.header.seq = n;
        p.step(&PlannerInputs {
            cycle: n,
            obstacles: Some(&wall),
            ..Default::default()
        });
    }
    assert_eq!(p.status(), WalkStatus::Stopped);
    let first = p.step(&PlannerInputs {
        cycle: start + 4000,
        ..Default::default()
    });
    for n in start + 4001..start + 12_000 {
        let sp = p.step(&PlannerInputs {
            cycle: n,
            ..Default::default()
        });
        assert!(sp.iter().all(|s| s.phase == phase::SUPPORT));
        assert!(sp.iter().zip(&first).all(|(a, b)| a.foot_pos == b.foot_pos));
        let total: f64 = sp.iter().map(|s| s.force_desired).sum();
        assert!((total - robot.weight()).abs() < 1e-6);
    }
    assert!(p.stopped_steps() >= 3);
}

/// On a support plane steeper than `max_slope_deg` (30 deg of roll against 25) every step
/// begins with every foot down and the feet hold still; back at 10 deg the walk swings again.
#[test]
fn a_plane_too_steep_holds_every_foot_down() {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let mut p = Planner::new(&cfg(), Cycle::default(), &robot);
    let start = (p.walk_start() * 1000.0).round() as u64;
    let plane = |roll_deg: f64| TerrainEstimate {
        slope_roll: roll_deg.to_radians(),
        plane_valid: 1,
        contact_mask: 0b111111,
        ..Default::default()
    };
    let (steep, gentle) = (plane(30.0), plane(10.0));
    let step = |p: &mut Planner, n: u64, t: &TerrainEstimate| {
        p.step(&PlannerInputs {
            cycle: n,
            terrain: Some(t),
            ..Default::default()
        })
    };
    let first = step(&mut p, start, &steep);
    for n in start + 1..start + 12_000 {
        let sp = step(&mut p, n, &steep);
        assert!(sp.iter().all(|s| s.phase != phase::SWING), "cycle {n}");
        assert!(sp.iter().zip(&first).all(|(a, b)| a.foot_pos == b.foot_pos));
    }
    assert!(p.too_steep());
    assert_eq!(p.status(), WalkStatus::Stopped);
    assert!(p.steep_steps() >= 3, "{}", p.steep_steps());
    assert_eq!(p.stopped_steps(), 0, "not the avoidance's stop");
    // 24.5 deg: within the degree of hysteresis, still held
    let held = plane(24.5);
    for n in start + 12_000..start + 18_000 {
        step(&mut p, n, &held);
    }
    assert!(p.too_steep());
    let mut swung = false;
    for n in start + 18_000..start + 30_000 {
        swung |= step(&mut p, n, &gentle)
            .iter()
            .any(|s| s.phase == phase::SWING);
    }
    assert!(!p.too_steep() && swung);
    assert_eq!(p.status(), WalkStatus::Walking);
}

//! The force distribution: friction cones and the pose spring.

use super::*;

/// A support foot pushed sideways is planned the normal force its friction cone needs
/// (`[planner.friction]`); the other feet carry the rest of the weight.
#[test]
fn a_foot_pushed_sideways_is_planned_inside_its_cone() {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let c = PlannerConfig {
        friction: Some(hexmesh_config::FrictionConfig {
            mu_min: 0.5,
            margin: 0.6,
        }),
        ..cfg()
    };
    let k = (Planner::new(&c, Cycle::default(), &robot).walk_start() * 1000.0) as u64 - 500;
    let feet = Planner::new(&c, Cycle::default(), &robot).step(&PlannerInputs {
        cycle: k,
        ..Default::default()
    });
    let mut est = sloped(0.0);
    for (b, sp) in est.foot_b.iter_mut().zip(&feet) {
        *b = sp.foot_pos.into();
    }
    let plan = |xyz: [[f64; 3]; LEGS]| {
        let mut p = Planner::new(&c, Cycle::default(), &robot);
        let sp = p.step(&PlannerInputs {
            cycle: k,
            terrain: Some(&est),
            foot_force_xyz: Some(xyz),
            rpy: Some([0.0; 3]),
            ..Default::default()
        });
        (sp.map(|s| s.force_desired), p.cones)
    };
    let mut xyz = [[0.0, 0.0, 5800.0]; LEGS];
    let (plain, cones) = plan(xyz);
    assert_eq!(cones.raised, 0);
    // 2 kN sideways at mu 0.5, margin 0.6: 2000 / 0.3 N along the normal
    xyz[1][1] = 2000.0;
    let (coned, cones) = plan(xyz);
    let need = 2000.0 / 0.3;
    assert!(plain[1] < need - 500.0, "{plain:?}");
    assert!((coned[1] - need).abs() < 1e-6, "{coned:?}");
    assert_eq!((cones.raised, cones.unkept), (1, 0));
    let total: f64 = coned.iter().sum();
    assert!((total - robot.weight()).abs() < 1e-6, "{total}");
    assert!(coned.iter().all(|f| *f >= 500.0 - 1e-9), "{coned:?}");
}

/// The support's rigid-body spring: six feet standing 1 cm below their plan (the torso
/// 1 cm high) ask k n d less force and no moment; a pattern no plane explains (a saddle,
/// d ~ x y) asks nothing; a foot off the ground does not count; the damper answers the
/// plane's rate; fewer than three feet, nothing.
#[test]
fn the_pose_spring_sees_the_support_plane_only() {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let k = 1e4;
    let mut p = Planner::new(
        &PlannerConfig {
            pose_stiffness_n_m: k,
            ..cfg()
        },
        Cycle::default(),
        &robot,
    );
    let xy = [
        [1.6, 1.2],
        [0.0, 1.4],
        [-1.6, 1.2],
        [1.6, -1.2],
        [0.0, -1.4],
        [-1.6, -1.2],
    ];
    let plans: [FootPlan; LEGS] = core::array::from_fn(|l| FootPlan {
        pos: [xy[l][0], xy[l][1], -0.4],
        vel: [0.0; 3],
        phase: phase::SUPPORT,
        fixed: None,
        share: 1.0,
    });
    let share = [1.0; LEGS];
    let wrench = |p: &mut Planner, d: &dyn Fn(usize) -> f64, mask: u32| {
        let t = TerrainEstimate {
            foot_b: core::array::from_fn(|l| ipc_types::Vec3 {
                x: xy[l][0],
                y: xy[l][1],
                z: -0.4 + d(l),
            }),
            contact_mask: mask,
            plane_valid: 1,
            ..Default::default()
        };
        let inp = PlannerInputs {
            cycle: 0,
            terrain: Some(&t),
            yaw: None,
            obstacles: None,
            foot_force: None,
            foot_force_xyz: None,
            rpy: Some([0.0; 3]),
        };
        p.pose_wrench(&inp, &plans, &share, &xy)
    };
    let w = wrench(&mut p, &|_| -0.01, 0b111111);
    assert!((w[0] + k * 6.0 * 0.01).abs() < 1e-9, "{w:?}");
    assert!(w[1].abs() < 1e-9 && w[2].abs() < 1e-9, "{w:?}");
    // a saddle: every foot off its plan, no plane through them
    let w = wrench(&mut p, &|l| 0.01 * xy[l][0] * xy[l][1], 0b111111);
    assert!(w.iter().all(|v| v.abs() < 1e-9), "{w:?}");
    // pitched 0.01 rad nose down in the support plane: the front feet high, a moment only
    let w = wrench(&mut p, &|l| 0.01 * xy[l][0], 0b111111);
    let sxx: f64 = xy.iter().map(|q| q[0] * q[0]).sum();
    assert!(
        w[0].abs() < 1e-9 && (w[1] - k * 0.01 * sxx).abs() < 1e-9,
        "{w:?}"
    );
    // LF in the air and 5 cm below its plan: only the five feet down count
    let w = wrench(&mut p, &|l| if l == 0 { -0.05 } else { 0.0 }, 0b111110);
    assert!(w.iter().all(|v| v.abs() < 1e-9), "{w:?}");
    // LF 10 cm below the others' plane (its own soft ground): left out of the plane
    let w = wrench(&mut p, &|l| if l == 0 { -0.1 } else { -0.01 }, 0b111111);
    assert!((w[0] + k * 5.0 * 0.01).abs() < 1e-6, "{w:?}");
    // two feet down: no plane, nothing asked
    let w = wrench(&mut p, &|_| -0.01, 0b000011);
    assert_eq!(w, [0.0; 3]);
    // pitched 0.5 rad off the plan (a torso position control lets go): the moment stops
    // where the centre of pressure would move half-way to the farthest foot, 1.6 m ahead
    let w = wrench(&mut p, &|l| 0.5 * xy[l][0], 0b111111);
    let bound = 0.25 * robot.weight() * (1.6 + robot.com.x.abs());
    assert!(
        k * 0.5 * sxx > 2.0 * bound,
        "the case must exceed the bound"
    );
    assert!(w[1] > 0.0 && w[1] <= bound + 1e-6, "{w:?} {bound}");
    assert!(w[0].abs() < 1e-6 && w[2].abs() < 1e-6, "{w:?}");

    // the damper alone: the plane rising by 1 mm per cycle (1 m/s) asks b n 1 m/s, filtered
    let b = 1e3;
    let mut p = Planner::new(
        &PlannerConfig {
            pose_stiffness_n_m: 0.0,
            pose_damping_n_s_m: b,
            ..cfg()
        },
        Cycle::default(),
        &robot,
    );
    let mut w = [0.0; 3];
    for n in 0..1000 {
        w = wrench(&mut p, &|_| 1e-3 * n as f64, 0b111111);
    }
    assert!((w[0] - b * 6.0).abs() < 1e-3, "{w:?}");
    // LF lands 2 cm off the others' plane: the fitted plane jumps, its rate does not
    let before = wrench(&mut p, &|_| 1e-3 * 1000.0, 0b111110);
    let after = wrench(&mut p, &|l| 1.0 + if l == 0 { 0.02 } else { 0.0 }, 0b111111);
    assert!((before[0] - b * 5.0).abs() < 1e-3, "{before:?}");
    assert!((after[0] - b * 6.0).abs() < 1.0, "{after:?}");
}

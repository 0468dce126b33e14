//! The planner's unit tests, by topic; the shared configuration and planners here.

use super::*;
use hexmesh_config::{GaitKind, RigProfile};
use hexmesh_robot::DEFAULT_ROBOT_TOML;

mod avoidance;
mod force_distribution;
mod gait_timeline;
mod inputs;
mod posture_online;
mod single_leg_rig;
mod touchdown;

#[global_allocator]
static A: alloc_count::Counting = alloc_count::Counting;

pub(crate) fn cfg() -> PlannerConfig {
    PlannerConfig {
        stand_time_s: 4.0,
        settle_time_s: 1.0,
        body_height: 0.4,
        step_length: 0.8,
        step_time_s: 3.0,
        transition_time_s: 0.5,
        lift_height: 0.3,
        transition_force: 6000.0,
        lockstep_input_timeout_ms: 100,
        gait: GaitKind::FourLeg,
        rig_leg: "LM".into(),
        rig_profile: RigProfile::Distribution,
        rig_ramp: 4000.0,
        rig_accel: 8000.0,
        rig_footholds: Vec::new(),
        torso_pitch_deg: None,
        torso_roll_deg: None,
        avoid: None,
        posture: None,
        force_floor_n: 500.0,
        pose_stiffness_n_m: 0.0,
        pose_damping_n_s_m: 0.0,
        max_slope_deg: 25.0,
        touchdown: None,
        friction: None,
    }
}

/// An estimate of feet and ground on a slope of `pitch` (eq. 2 convention, negative uphill).
pub(crate) fn sloped(pitch: f64) -> TerrainEstimate {
    TerrainEstimate {
        plane_valid: 1,
        plane: [-0.4, -pitch.tan(), 0.0],
        ground: [-0.4, -pitch.tan(), 0.0],
        slope_pitch: pitch,
        clearance: 0.2,
        ..Default::default()
    }
}

fn posture_cfg() -> hexmesh_config::PostureConfig {
    hexmesh_config::PostureConfig {
        tilt_rate_deg_s: 1.0,
        ..posture::tests::cfg()
    }
}

fn planner() -> Planner {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    Planner::new(&cfg(), Cycle::default(), &robot)
}

fn tripod() -> Planner {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    Planner::new(
        &PlannerConfig {
            gait: GaitKind::Tripod,
            ..cfg()
        },
        Cycle::default(),
        &robot,
    )
}

#[test]
fn a_step_allocates_nothing() {
    for mut p in [planner(), reacting()] {
        let (n, ()) = alloc_count::count(|| {
            for c in 0..20_000 {
                std::hint::black_box(p.step(&PlannerInputs {
                    cycle: c,
                    terrain: None,
                    foot_force: Some([(c % 3000) as f64; LEGS]),
                    ..Default::default()
                }));
            }
        });
        assert_eq!(n, 0);
    }
    // the friction cones' path: a terrain estimate and measured forces every cycle
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let c = PlannerConfig {
        friction: Some(hexmesh_config::FrictionConfig {
            mu_min: 0.5,
            margin: 0.6,
        }),
        ..cfg()
    };
    let mut p = Planner::new(&c, Cycle::default(), &robot);
    let mut est = sloped(0.05);
    for (l, b) in est.foot_b.iter_mut().enumerate() {
        *b = ipc_types::Vec3 {
            x: [1.2, 0.0, -1.2][l % 3],
            y: if l < 3 { 0.9 } else { -0.9 },
            z: -0.4,
        };
    }
    let (n, ()) = alloc_count::count(|| {
        for c in 0..20_000 {
            std::hint::black_box(p.step(&PlannerInputs {
                cycle: c,
                terrain: Some(&est),
                foot_force_xyz: Some([[900.0, -400.0, 5800.0]; LEGS]),
                rpy: Some([0.0, 0.05, 0.0]),
                ..Default::default()
            }));
        }
    });
    assert_eq!(n, 0);
    assert!(p.cones.raised > 0, "the cones' path ran: {:?}", p.cones);
}

fn reacting() -> Planner {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let c = PlannerConfig {
        touchdown: Some(hexmesh_config::TouchdownConfig {
            force_n: 1000.0,
            search_speed_m_s: 0.05,
            search_depth_m: 0.1,
            unload_time_s: 0.25,
            lift_wait_s: 1.0,
            lift_force_n: 500.0,
        }),
        ..cfg()
    };
    Planner::new(&c, Cycle::default(), &robot)
}

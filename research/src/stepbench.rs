//! Cost of one step of each 1 kHz logic, in process, with the shipped configuration: the
//! median and worst time per step over batches, and allocations per step (the `hexmesh`
//! binary counts allocations per thread; the tests prove zero, this shows it under load).

use anyhow::Result;
use hexmesh_config::Launch;
use hexmesh_protocol::{encode_state, StateFrame, STATE_FRAME_LEN};
use hexmesh_robot::RobotModel;
use ipc_types::{Header, LegCommand, RobotState, LEGS};
use nalgebra::Vector3;
use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

pub struct StepCost {
    pub name: &'static str,
    pub median_ns: f64,
    pub worst_batch_ns: f64,
    pub allocs_per_step: f64,
}

fn measure(
    name: &'static str,
    batches: usize,
    per_batch: usize,
    mut f: impl FnMut(u64),
) -> StepCost {
    let mut times = Vec::with_capacity(batches);
    let mut allocs = 0usize;
    let mut n = 0u64;
    for _ in 0..batches {
        let t = Instant::now();
        let (a, ()) = alloc_count::count(|| {
            for _ in 0..per_batch {
                f(n);
                n += 1;
            }
        });
        times.push(t.elapsed().as_nanos() as f64 / per_batch as f64);
        allocs += a;
    }
    times.sort_by(f64::total_cmp);
    StepCost {
        name,
        median_ns: hexmesh_stats::quantile(&times, 0.5).unwrap_or(0.0),
        worst_batch_ns: *times.last().unwrap(),
        allocs_per_step: allocs as f64 / (batches * per_batch) as f64,
    }
}

/// sensor-io: decode a frame, gather six commands, build the command frame.
fn sensor_io_cost() -> StepCost {
    let peer = "127.0.0.1:47100".parse().unwrap();
    let mut io = sensor_io::SensorIo::new(peer);
    let mut buf = [0u8; STATE_FRAME_LEN];
    measure(
        "sensor-io (frame in, 6 commands, frame out)",
        200,
        1000,
        |n| {
            encode_state(
                &StateFrame {
                    seq: n + 1,
                    robot_time_ns: (n + 1) * 1_000_000,
                    ..Default::default()
                },
                &mut buf,
            );
            let st = io.on_datagram(&buf, peer).unwrap();
            black_box(sensor_io::to_robot_state(&st, false, 0));
            for l in 0..LEGS {
                let c = LegCommand {
                    header: Header {
                        seq: st.cycle,
                        ..Default::default()
                    },
                    leg: l as u32,
                    ..Default::default()
                };
                io.on_command(&c);
            }
            black_box(io.finish_cycle(0, 0));
        },
    )
}

/// The launch file's planner on a 10 deg slope estimate with a trunk reported ahead: the
/// posture network, heading hold and the obstacle map every cycle.
fn full_planner_cost(launch: &Launch, robot: &RobotModel, walk: u64) -> Result<StepCost> {
    let f = &launch.file;
    let a = 10f64.to_radians().tan();
    let slope = ipc_types::TerrainEstimate {
        plane_valid: 1,
        plane: [-0.4, a, 0.0],
        ground: [-0.4, a, 0.0],
        slope_pitch: -10f64.to_radians(),
        ..Default::default()
    };
    let mut trunk = ipc_types::Obstacles {
        count: 1,
        ..Default::default()
    };
    trunk.obstacles[0] = ipc_types::ObstacleReport {
        class: 2,
        reserved: 0,
        position: [7.0, -0.4, 0.0],
        size: [0.5, 0.5, 3.0],
    };
    let mut full = planner::Planner::new(&f.planner, f.mesh.cycle(), robot);
    if let Some(n) = &launch.posture_net_path {
        full.set_posture_net(planner::posture::Net::load(n)?)
            .map_err(anyhow::Error::msg)?;
    }
    Ok(measure(
        "planner (+ posture network, heading, obstacle map, friction cones)",
        200,
        1000,
        |n| {
            trunk.header.seq = n;
            black_box(full.step(&planner::PlannerInputs {
                cycle: walk + n,
                terrain: Some(&slope),
                yaw: Some(0.01),
                obstacles: Some(&trunk),
                foot_force: Some([5800.0; ipc_types::LEGS]),
                foot_force_xyz: Some([[300.0, -200.0, 5800.0]; ipc_types::LEGS]),
                rpy: Some([0.0, 0.02, 0.01]),
            }));
        },
    ))
}

pub fn run(file: &Path) -> Result<Vec<StepCost>> {
    let launch = Launch::load(file)?;
    let robot = RobotModel::load(&launch.robot_path)?;
    let f = &launch.file;
    let mut state = RobotState::default();
    for l in 0..LEGS {
        let s = robot.stance[l];
        state.legs[l].q = robot.legs[l].ik(&Vector3::new(s[0], s[1], -0.4)).unwrap();
        state.legs[l].foot_force = 5800.0;
    }
    let mut planner = planner::Planner::new(&f.planner, f.mesh.cycle(), &robot);
    let walk = f.mesh.cycle().cycles(planner.walk_start());
    let mut out = Vec::new();

    out.push(sensor_io_cost());

    // the costliest outer loop: adaptive fuzzy impedance, with the learning inner loop
    let mut af = f.leg_ctrl.clone();
    af.method = hexmesh_config::ForceMethod::Af;
    af.inner.enabled = true;
    let mut ctrl = leg_ctrl::LegController::new(&af, f.mesh.cycle(), &robot.legs, 2, 1);
    out.push(measure(
        "leg-ctrl (AF impedance + IK + FEL inner loop, one leg)",
        200,
        1000,
        |n| {
            let sp = planner.step(&planner::PlannerInputs {
                cycle: walk + n % 9000,
                terrain: None,
                ..Default::default()
            })[2];
            state.header.seq = n;
            black_box(ctrl.step(&leg_ctrl::LegInputs {
                state: &state,
                setpoint: Some(&sp),
                stale: false,
            }));
        },
    ));

    let mut est = estimator::Estimator::new(&f.estimator, f.mesh.cycle(), &robot);
    out.push(measure(
        "estimator (FK, contact, planes, sinkage)",
        200,
        1000,
        |n| {
            state.header.seq = n;
            black_box(est.step(&state, &[Some(ipc_types::phase::SUPPORT); ipc_types::LEGS]));
        },
    ));

    out.push(measure(
        "planner (gait, swing, force distribution)",
        200,
        1000,
        |n| {
            black_box(planner.step(&planner::PlannerInputs {
                cycle: walk + n % 9000,
                terrain: None,
                ..Default::default()
            }));
        },
    ));

    out.push(full_planner_cost(&launch, &robot, walk)?);
    if let Some(pc) = &f.planner.posture {
        let model = planner::energy_model(
            &f.planner,
            f.mesh.cycle(),
            pc,
            &robot,
            planner::POSTURE_SEARCH_DT,
        );
        let sl = planner::posture::Slope {
            pitch: -25f64.to_radians(),
            roll: 0.0,
        };
        out.push(measure(
            "planner posture search, one stride evaluation (fallback)",
            50,
            100,
            |n| {
                let p = planner::posture::Posture {
                    height: 0.4,
                    pitch: sl.pitch + (n % 7) as f64 * 0.01,
                    roll: 0.0,
                };
                black_box(model.evaluate(&p, &sl));
            },
        ));
    }

    if let (Some(pc), Some(tp)) = (&f.plant, &launch.terrain_path) {
        let terrain = hexsim::terrain::Terrain::load(tp)?;
        let mut plant = hexsim::Plant::new(pc.clone(), f.mesh.cycle(), robot.clone(), terrain, 1);
        out.push(measure(
            "plant (one cycle of physics, the file's sub-steps)",
            100,
            200,
            |_| {
                black_box(plant.step());
            },
        ));
    }
    Ok(out)
}

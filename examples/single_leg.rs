//! The paper's single-leg rig (Fig. 10) in one process: the plant, sensor-io's frame handling,
//! the planner and six leg controllers stepped in one loop, once per method of the rig leg.
//! The mesh runs the planner two cycles ahead of the legs; here it plans the cycle itself.
//!
//! `cargo run --release --example single_leg -- [LAUNCH] [SECONDS]`
//! (default `launch-single-leg.toml`, 8 s: LM steps onto foam every 2 s)

use anyhow::{Context, Result};
use hexmesh_config::{ForceMethod, Launch};
use hexmesh_protocol::{encode_state, STATE_FRAME_LEN};
use hexmesh_robot::{RobotModel, LEGS};
use hexsim::{terrain::Terrain, Plant};
use ipc_types::phase;
use leg_ctrl::{LegController, LegInputs};
use planner::{Planner, PlannerInputs};
use sensor_io::{to_robot_state, SensorIo};
use std::path::Path;

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let file = args.next().unwrap_or("launch-single-leg.toml".into());
    let seconds: f64 = args.next().map_or(Ok(8.0), |s| s.parse())?;
    let launch = Launch::load(Path::new(&file))?;
    let f = &launch.file;
    let robot = RobotModel::load(&launch.robot_path)?;
    let plant_cfg = f.plant.clone().context("the launch file has no [plant]")?;
    let terrain = launch.terrain_path.as_ref().context("no terrain")?;
    let rig = hexmesh_robot::LEG_NAMES
        .iter()
        .position(|n| *n == f.planner.rig_leg)
        .context("rig_leg")?;
    println!(
        "{} for {seconds} s, rig leg {}",
        terrain.display(),
        f.planner.rig_leg
    );
    for method in [ForceMethod::Ic, ForceMethod::Ad, ForceMethod::Af] {
        let mut cfg = f.leg_ctrl.clone();
        cfg.methods.insert(f.planner.rig_leg.clone(), method);
        let peer = f.sensor_io.robot.parse()?;
        let mut plant = Plant::new(
            plant_cfg.clone(),
            f.mesh.cycle(),
            robot.clone(),
            Terrain::load(terrain)?,
            f.mesh.seed,
        );
        let mut io = SensorIo::new(peer);
        let mut planner = Planner::new(&f.planner, f.mesh.cycle(), &robot);
        let mut legs: [LegController; LEGS] = core::array::from_fn(|l| {
            LegController::new(&cfg, f.mesh.cycle(), &robot.legs, l as u32, f.mesh.seed)
        });
        let mut buf = [0u8; STATE_FRAME_LEN];
        let (mut sq, mut n) = (0.0, 0u32);
        for _ in 0..(seconds * 1000.0) as u64 {
            encode_state(&plant.step(), &mut buf);
            let Some(cycle) = io.on_datagram(&buf, peer) else {
                continue;
            };
            let state = to_robot_state(&cycle, false, 0);
            let plan = planner.step(&PlannerInputs {
                cycle: state.header.seq,
                ..Default::default()
            });
            for (l, leg) in legs.iter_mut().enumerate() {
                let cmd = leg.step(&LegInputs {
                    state: &state,
                    setpoint: Some(&plan[l]),
                    stale: false,
                });
                if l == rig && cmd.phase == phase::SUPPORT {
                    sq += cmd.force_error * cmd.force_error;
                    n += 1;
                }
                io.on_command(&cmd);
            }
            if let Some(frame) = io.finish_cycle(0, 0) {
                plant.apply(&frame);
            }
        }
        let rms = (sq / n.max(1) as f64).sqrt();
        println!(
            "{method:?}: rms force error of the rig leg in support {rms:.0} N over {n} cycles"
        );
    }
    Ok(())
}

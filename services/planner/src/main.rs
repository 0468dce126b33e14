//! planner: on the robot state of cycle n, reads the terrain estimate of cycle
//! n - TERRAIN_DELAY (lockstep waits for it) and publishes every leg's setpoint for cycle
//! n + PLAN_LEAD.

use anyhow::Result;
use clap::Parser;
use hexmesh_mesh::{drain, now_ns, publish, try_drain, wait, SeqRing, Shell, ShellArgs};
use hexmesh_robot::RobotModel;
use ipc_types::{names, LegSetpoint, RobotState, TerrainEstimate, PLAN_LEAD, TERRAIN_DELAY};
use planner::{Planner, PlannerInputs};
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(about = "hexmesh planner: stand-up, gait, swing trajectories and foot forces")]
struct Args {
    #[command(flatten)]
    shell: ShellArgs,
}

#[derive(serde::Serialize, Default)]
struct Stats {
    cycles: u64,
    stale_terrain: u64,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let shell = Shell::open(&args.shell, "planner")?;
    let robot = RobotModel::load(&shell.launch.robot_path)?;
    let cfg = shell.launch.file.planner.clone();
    let state_sub = shell.subscriber::<RobotState>(names::ROBOT_STATE, 64)?;
    let terrain_sub = shell.subscriber::<TerrainEstimate>(names::EST_TERRAIN, 16)?;
    let state_ev = shell.listener(names::EV_STATE)?;
    let terrain_ev = shell.listener(names::EV_TERRAIN)?;
    let plan_pubs = names::PLAN_LEG
        .iter()
        .map(|n| shell.publisher::<LegSetpoint>(n))
        .collect::<Result<Vec<_>>>()?;
    let plan_ev = shell.notifier(names::EV_PLAN)?;
    let input_wait = shell.input_wait(cfg.lockstep_input_timeout_ms);
    let planner = Planner::new(&cfg, &robot);
    let mut terrain: SeqRing<TerrainEstimate, 32> = SeqRing::default();
    let mut stats = Stats::default();
    shell.ready();

    // every state in order: each one owes the leg workers the setpoints for n + PLAN_LEAD
    while !shell.stopping() {
        wait(&state_ev, Duration::from_millis(100));
        try_drain(&state_sub, |state| {
            let n = state.header.seq;
            drain(&terrain_sub, |t| terrain.insert(t.header.seq, *t));
            let want = n.saturating_sub(TERRAIN_DELAY);
            let mut t = terrain.exact(want);
            if t.is_none() && n >= TERRAIN_DELAY {
                let start = Instant::now();
                while t.is_none() && start.elapsed() < input_wait && !shell.stopping() {
                    wait(&terrain_ev, input_wait - start.elapsed());
                    drain(&terrain_sub, |e| terrain.insert(e.header.seq, *e));
                    t = terrain.exact(want);
                }
                if t.is_none() {
                    stats.stale_terrain += 1;
                    t = terrain.newest_not_after(want).map(|(_, e)| e);
                }
            }
            let setpoints = planner.step(&PlannerInputs {
                cycle: n + PLAN_LEAD,
                terrain: t.as_ref(),
            });
            let now = now_ns();
            for (p, mut sp) in plan_pubs.iter().zip(setpoints) {
                sp.header.publish_time_ns = now;
                publish(p, sp)?;
            }
            plan_ev
                .notify()
                .map_err(|e| anyhow::anyhow!("notify: {e:?}"))?;
            stats.cycles += 1;
            Ok(())
        })?;
    }
    shell.write_stats("planner", &stats)?;
    Ok(())
}

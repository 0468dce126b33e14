//! estimator: waits for each robot state and publishes that cycle's terrain estimate.

use anyhow::Result;
use clap::Parser;
use estimator::Estimator;
use hexmesh_mesh::{now_ns, publish, try_drain, wait, Shell, ShellArgs};
use hexmesh_robot::RobotModel;
use ipc_types::{names, RobotState, TerrainEstimate};
use std::time::Duration;

#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;

#[derive(Parser)]
#[command(about = "hexmesh estimator: support plane and contacts from the feet")]
struct Args {
    #[command(flatten)]
    shell: ShellArgs,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let shell = Shell::open(&args.shell, "estimator")?;
    let robot = RobotModel::load(&shell.launch.robot_path)?;
    let state_sub = shell.subscriber::<RobotState>(names::ROBOT_STATE, 64)?;
    let state_ev = shell.listener(names::EV_STATE)?;
    let est_pub = shell.publisher::<TerrainEstimate>(names::EST_TERRAIN)?;
    let est_ev = shell.notifier(names::EV_TERRAIN)?;
    let mut est = Estimator::new(&shell.launch.file.estimator, &robot);
    let mut steady = alloc_count::SteadyState::new(100);
    let mut last = 0;
    shell.ready();
    // every state in order: contact hysteresis and the planner's lockstep input depend on it
    while !shell.stopping() {
        wait(&state_ev, Duration::from_millis(100));
        let n = try_drain(&state_sub, |state| {
            last = state.header.seq;
            let mut out = est.step(state);
            out.header.publish_time_ns = now_ns();
            publish(&est_pub, out)
        })?;
        if n > 0 {
            est_ev
                .notify()
                .map_err(|e| anyhow::anyhow!("notify: {e:?}"))?;
            steady.cycle(last);
        }
    }
    let stats = hexmesh_mesh::SteadyStats::from(steady.result());
    shell.write_stats("estimator", &stats)?;
    Ok(())
}

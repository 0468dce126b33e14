//! estimator: waits for each robot state, takes the phases the planner planned for that cycle
//! (lockstep waits for them; realtime takes the newest) and publishes the cycle's terrain
//! estimate.

use anyhow::Result;
use clap::Parser;
use estimator::Estimator;
use hexmesh_mesh::{
    now_ns, publish, told_late, try_drain, wait, CycleInputs, Shell, ShellArgs, WaitStats,
};
use hexmesh_robot::RobotModel;
use ipc_types::{names, plan_owed, LegSetpoint, RobotState, TerrainEstimate, LEGS};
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
    let subs = names::PLAN_LEG.map(|n| shell.subscriber::<LegSetpoint>(n, 16));
    let mut plans: CycleInputs<LegSetpoint, 32, LEGS> = CycleInputs::many(
        subs.into_iter()
            .collect::<Result<Vec<_>>>()?
            .try_into()
            .map_err(|_| anyhow::anyhow!("six plan subscribers"))?,
        shell.listener(names::EV_PLAN)?,
        |p| p.header.seq,
    );
    // the legs' wait for the same setpoints; a mesh without a planner has none to wait for
    let planned_mesh =
        shell.launch.file.process.iter().any(|p| {
            std::path::Path::new(p.binary.get_ref()).file_name() == Some("planner".as_ref())
        });
    if !planned_mesh {
        tracing::info!("no planner in the launch file: contact from the foot forces alone");
    }
    let plan_wait = shell.input_wait(shell.launch.file.leg_ctrl.lockstep_plan_timeout_ms);
    let est_pub = shell.publisher::<TerrainEstimate>(names::EST_TERRAIN)?;
    let est_ev = shell.notifier(names::EV_TERRAIN)?;
    let mut est = Estimator::new(
        &shell.launch.file.estimator,
        shell.launch.file.mesh.cycle(),
        &robot,
    );
    let mut steady = alloc_count::SteadyState::new(100);
    let mut last = 0;
    let mut state_waits = WaitStats::default();
    let late_notify = shell.late_notify();
    shell.ready();
    // every state in order: contact hysteresis and the planner's lockstep input depend on it
    while !shell.stopping() {
        let notified = wait(&state_ev, Duration::from_millis(100));
        let n = try_drain(&state_sub, |state| {
            last = state.header.seq;
            // before PLAN_LEAD no setpoint is owed yet: do not wait for one
            let wait_for = if plan_owed(last) {
                plan_wait
            } else {
                Duration::ZERO
            };
            let planned = if !planned_mesh {
                [None; LEGS]
            } else {
                estimator::planned_phases(last, &plans.get_all(last, wait_for, || shell.stopping()))
            };
            let mut out = est.step(state, &planned);
            out.header.publish_time_ns = now_ns();
            publish(&est_pub, out)?;
            // each estimate is told at once: the next state's plans may wait on it (a batch
            // told at its end stalled lockstep until the planner's wait ran out)
            est_ev
                .notify()
                .map_err(|e| anyhow::anyhow!("notify: {e:?}"))?;
            Ok(())
        })?;
        state_waits.idle_wait(notified, n, || told_late(&state_ev, late_notify));
        if n > 0 {
            steady.cycle(last);
        }
    }
    let stats = hexmesh_mesh::SteadyStats::from(steady.result());
    shell.write_stats("estimator", &stats)?;
    shell.write_waits(&[
        (names::ROBOT_STATE, state_waits),
        ("hexmesh/plan/leg/*", plans.waits()),
    ])?;
    Ok(())
}

//! leg-ctrl `--leg N`: waits for each robot state, takes the planner's setpoint for exactly
//! that cycle (lockstep waits for it; realtime takes the newest and counts it stale), steps
//! the controller and publishes the leg's command.

use anyhow::{bail, Result};
use clap::Parser;
use hexmesh_mesh::{drain, now_ns, publish, told_late, wait, CycleInput, Shell, ShellArgs};
use hexmesh_robot::RobotModel;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::EventId;
use ipc_types::{names, plan_owed, LegCommand, LegSetpoint, RobotState, LEGS};
use leg_ctrl::{take_setpoint, LegController, LegInputs};
use std::time::Duration;

#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;

#[derive(Parser)]
#[command(about = "hexmesh leg worker: impedance force-position control of one leg")]
struct Args {
    /// Leg index 0..5 (LF, LM, LR, RF, RM, RR).
    #[arg(long)]
    leg: usize,
    #[command(flatten)]
    shell: ShellArgs,
}

fn main() -> Result<()> {
    let args = Args::parse();
    if args.leg >= LEGS {
        bail!("--leg must be 0..5, got {}", args.leg);
    }
    let shell = Shell::open(&args.shell, &format!("leg-ctrl-{}", args.leg))?;
    let robot = RobotModel::load(&shell.launch.robot_path)?;
    let cfg = shell.launch.file.leg_ctrl.clone();
    let state_sub = shell.subscriber::<RobotState>(names::ROBOT_STATE, 4)?;
    let mut plans: CycleInput<LegSetpoint, 32> = CycleInput::new(
        shell.subscriber(names::PLAN_LEG[args.leg], 16)?,
        shell.listener(names::EV_PLAN)?,
        |p| p.header.seq,
    );
    let state_ev = shell.listener(names::EV_STATE)?;
    let cmd_pub = shell.publisher::<LegCommand>(names::LEG_COMMAND[args.leg])?;
    let cmd_ev = shell.notifier(names::EV_COMMAND)?;
    // sensor-io is woken once a cycle, by the worker whose command completes it
    let gather = hexmesh_mesh::Gather::open(&shell.domain)?;
    let plan_wait = shell.input_wait(cfg.lockstep_plan_timeout_ms);
    let mut ctrl = LegController::new(
        &cfg,
        shell.launch.file.mesh.cycle(),
        &robot.legs,
        args.leg as u32,
        shell.seed,
    );
    tracing::info!(leg = args.leg, method = ?ctrl.method(), inner = cfg.inner.enabled, "leg worker running");
    let mut steady = alloc_count::SteadyState::new(100);
    // the notifier connects to sensor-io's listener on its first notify (allocating); a worker
    // may complete its first cycle long after the warm-up, so it connects on its first state
    // (sensor-io, started after the workers, is up by then)
    let mut connected = false;
    let mut state_waits = hexmesh_mesh::WaitStats::default();
    let late_notify = shell.late_notify();
    shell.ready();

    while !shell.stopping() {
        let notified = wait(&state_ev, Duration::from_millis(100));
        let mut state = None;
        let found = drain(&state_sub, |s| state = Some(*s));
        state_waits.idle_wait(notified, found, || told_late(&state_ev, late_notify));
        let Some(state) = state else { continue };
        if !connected {
            cmd_ev
                .update_connections()
                .map_err(|e| anyhow::anyhow!("connecting to sensor-io's listener: {e:?}"))?;
            connected = true;
        }
        let n = state.header.seq;
        // before PLAN_LEAD no setpoint is owed yet: do not wait for one
        let wait_for = if plan_owed(n) {
            plan_wait
        } else {
            Duration::ZERO
        };
        let (setpoint, stale) = take_setpoint(n, plans.get(n, wait_for, || shell.stopping()));
        let mut cmd = ctrl.step(&LegInputs {
            state: &state,
            setpoint: setpoint.as_ref(),
            stale,
        });
        cmd.header.publish_time_ns = now_ns();
        publish(&cmd_pub, cmd)?;
        if gather.report(n, LEGS as u64) {
            cmd_ev
                .notify_with_custom_event_id(EventId::new(args.leg))
                .map_err(|e| anyhow::anyhow!("notify: {e:?}"))?;
        }
        steady.cycle(n);
    }
    let stats = leg_ctrl::RunStats {
        leg: *ctrl.stats(),
        steady: steady.result().into(),
    };
    shell.write_stats(
        &format!("leg-ctrl-{}-{}", args.leg, std::process::id()),
        &stats,
    )?;
    shell.write_waits(&[
        (names::ROBOT_STATE, state_waits),
        (names::PLAN_LEG[args.leg], plans.waits()),
    ])?;
    Ok(())
}

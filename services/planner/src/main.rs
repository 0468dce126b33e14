//! planner: on the robot state of cycle n, reads the terrain estimate of cycle
//! n - TERRAIN_DELAY (lockstep waits for it) and publishes every leg's setpoint for cycle
//! n + PLAN_LEAD.

use anyhow::Result;
use clap::Parser;
use hexmesh_mesh::{
    drain, now_ns, publish, told_late, try_drain, wait, CycleInput, Shell, ShellArgs, WaitStats,
};
use hexmesh_robot::RobotModel;
use ipc_types::{names, LegSetpoint, Obstacles, RobotState, TerrainEstimate};
use planner::{ObstacleReports, Planner, PlannerInputs, PostureStats, RunStats, WalkStatus};
use std::time::Duration;

#[derive(Parser)]
#[command(about = "hexmesh planner: stand-up, gait, swing trajectories and foot forces")]
struct Args {
    #[command(flatten)]
    shell: ShellArgs,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let shell = Shell::open(&args.shell, "planner")?;
    let robot = RobotModel::load(&shell.launch.robot_path)?;
    let cfg = shell.launch.file.planner.clone();
    let state_sub = shell.subscriber::<RobotState>(names::ROBOT_STATE, 64)?;
    let mut terrain: CycleInput<TerrainEstimate, 32> = CycleInput::new(
        shell.subscriber(names::EST_TERRAIN, 16)?,
        shell.listener(names::EV_TERRAIN)?,
        |t| t.header.seq,
    );
    let state_ev = shell.listener(names::EV_STATE)?;
    let plan_pubs = names::PLAN_LEG
        .iter()
        .map(|n| shell.publisher::<LegSetpoint>(n))
        .collect::<Result<Vec<_>>>()?;
    let plan_ev = shell.notifier(names::EV_PLAN)?;
    let obstacle_sub = shell.subscriber::<Obstacles>(names::OBSTACLES, 8)?;
    let mut reports = ObstacleReports::default();
    let mut status = WalkStatus::Preparing;
    let input_wait = shell.input_wait(cfg.lockstep_input_timeout_ms);
    let mut planner = Planner::new(&cfg, shell.launch.file.mesh.cycle(), &robot);
    if let Some(path) = &shell.launch.posture_net_path {
        if let Err(e) = planner.set_posture_net(planner::posture::Net::load(path)?) {
            tracing::warn!("{}: {e}", path.display());
        }
    }
    let mut stats = RunStats::default();
    let mut held_by_io = false;
    let mut state_waits = WaitStats::default();
    let late_notify = shell.late_notify();
    shell.ready();

    // every state in order: each one owes the leg workers the setpoints for n + PLAN_LEAD
    while !shell.stopping() {
        let notified = wait(&state_ev, Duration::from_millis(100));
        let found = try_drain(&state_sub, |state| {
            let n = state.header.seq;
            if (state.session_hold != 0) != held_by_io {
                held_by_io = !held_by_io;
                if held_by_io {
                    tracing::warn!(
                        cycle = n,
                        session = state.session,
                        "sensor-io holds every leg where it stands (robot restart or stop): the walk does not resume; restart the mesh to walk again"
                    );
                }
            }
            // before TERRAIN_DELAY no estimate is owed yet: none is taken (not a race with
            // the estimator's first one)
            let t = planner::terrain_cycle(n).and_then(|k| {
                let found = terrain.get(k, input_wait, || shell.stopping());
                planner::take_terrain(found, &mut stats.stale_terrain)
            });
            stats.obstacle_reports += drain(&obstacle_sub, |o| reports.push(*o)) as u64;
            let setpoints = planner.step(&PlannerInputs::on_state(
                state,
                t.as_ref(),
                reports.up_to(n),
            ));
            if planner.status() != status {
                status = planner.status();
                if status == WalkStatus::Stopped && planner.too_steep() {
                    tracing::warn!(
                        cycle = n,
                        max_slope_deg = cfg.max_slope_deg,
                        "the ground is steeper than max_slope_deg: stopped with all feet down"
                    );
                } else if status == WalkStatus::Stopped {
                    tracing::warn!(cycle = n, "no safe heading: stopped with all feet down");
                } else {
                    tracing::info!(cycle = n, "{status:?}");
                }
            }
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
        state_waits.idle_wait(notified, found, || told_late(&state_ev, late_notify));
    }
    stats.stopped_steps = planner.stopped_steps();
    stats.steep_steps = planner.steep_steps();
    stats.touchdowns = planner.touchdowns;
    stats.cones = planner.cones;
    stats.mapped_obstacles = planner.avoidance().map_or(0, |a| a.mapped().len());
    stats.posture = planner.posture_report().map(PostureStats::from);
    shell.write_stats("planner", &stats)?;
    shell.write_waits(&[
        (names::ROBOT_STATE, state_waits),
        (names::EST_TERRAIN, terrain.waits()),
    ])?;
    Ok(())
}

//! `hexmesh`: launches, checks and benchmarks the mesh. With no arguments it runs
//! `hexmesh launch launch.toml` (so `cargo run --release` is the main job).

mod doctor;
mod record;
mod review;
mod sim;

use clap::{Parser, Subcommand};
use hexmesh_launcher::{args, launch, nodes, summary};
use hexmesh_research::{bench, experiment, plot, posture_train};

/// Counts allocations per thread, for `hexmesh bench`'s step costs; otherwise the system allocator.
#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;

#[derive(Parser)]
#[command(
    name = "hexmesh",
    version,
    about = "Real-time control mesh for a heavy hydraulic hexapod"
)]
struct Cli {
    /// Log lines as text or as JSON objects (one per line: timestamp, level, fields), for
    /// hexmesh and every process it starts (`HEXMESH_LOG_FORMAT`).
    #[arg(long, global = true, value_enum, env = "HEXMESH_LOG_FORMAT")]
    log_format: Option<hexmesh_mesh::LogFormat>,
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Start the mesh from a launch file, watch it, stop it cleanly.
    Launch(launch::LaunchArgs),
    /// The launch file's mesh stepped in one process: the same payloads as `launch --clock lockstep`.
    Sim(sim::SimArgs),
    /// Benchmark: ping-pong floor, realtime loop latency, lockstep rate, CPU per process.
    Bench(bench::BenchArgs),
    /// The paper's experiments on the plant: `rig` (Fig. 10), `robot` (Table 4), `posture`
    /// (Table 3), `obstacles` (Fig. 13).
    Experiment(experiment::ExperimentArgs),
    /// Optimise the torso posture over a grid of slopes and train the planner's posture network.
    PostureTrain(posture_train::TrainArgs),
    /// Attach a recorder to a running mesh (discovers its services), until Ctrl-C or --duration.
    Record(record::RecordArgs),
    /// Serve a running mesh live to the Foxglove app (WebSocket), until Ctrl-C or --duration.
    View(record::ViewArgs),
    /// Review a recording: summary, `--plot DIR` PNGs, `--recover` a truncated file.
    Review(review::ReviewArgs),
    /// The robot as URDF (RViz, MoveIt, Gazebo, Foxglove's URDF layer), from the robot file.
    Urdf {
        /// Robot file.
        #[arg(long, default_value = "robot.toml")]
        robot: std::path::PathBuf,
        /// Write here instead of to stdout.
        #[arg(long)]
        output: Option<std::path::PathBuf>,
    },
    /// Can this host run the launch file's cycle? Timer wake-ups, kernel, limits, NIC: a verdict.
    Doctor(doctor::DoctorArgs),
    /// (internal) The echo side of the benchmark's ping-pong.
    #[command(hide = true)]
    BenchPeer(bench::PeerArgs),
    /// List the iceoryx2 nodes of a domain with their pids (like `iox2 node list`).
    Nodes {
        /// iceoryx2 domain ("" = iceoryx2's default).
        #[arg(long, default_value = "")]
        domain: String,
        /// List the domain's services instead, with the number of nodes attached to each.
        #[arg(long)]
        services: bool,
    },
}

fn main() {
    let cli = Cli::parse();
    if let Some(f) = cli.log_format {
        // the mesh's processes inherit it
        std::env::set_var("HEXMESH_LOG_FORMAT", f.as_str());
    }
    hexmesh_mesh::init_tracing();
    let cmd = cli
        .cmd
        .unwrap_or_else(|| Cmd::Launch(launch::LaunchArgs::parse_default()));
    let code = match cmd {
        Cmd::Launch(a) => launch::run(a),
        Cmd::Nodes { domain, services } => nodes::run(&domain, services),
        Cmd::Bench(a) => bench::run(a),
        Cmd::Sim(a) => sim::run(a),
        Cmd::Experiment(a) => experiment::run(a),
        Cmd::Review(a) => review::run(a),
        Cmd::PostureTrain(a) => posture_train::run(a),
        // signals to `hexmesh record` are forwarded to its recorder, which finalises its file
        Cmd::Record(a) => record::run(a),
        Cmd::View(a) => record::view(a),
        Cmd::BenchPeer(a) => bench::peer(a),
        Cmd::Doctor(a) => doctor::run(a),
        Cmd::Urdf { robot, output } => urdf(&robot, output.as_deref()),
    };
    match code {
        Ok(c) => std::process::exit(c),
        Err(e) => {
            eprintln!("hexmesh: error: {e:#}");
            let bad_config = e.downcast_ref::<launch::BadConfig>().is_some()
                || e.downcast_ref::<review::BadFile>().is_some();
            std::process::exit(if bad_config { 2 } else { 1 });
        }
    }
}

/// `hexmesh urdf`: the robot file as URDF; a bad robot file exits 2.
fn urdf(robot: &std::path::Path, output: Option<&std::path::Path>) -> anyhow::Result<i32> {
    let m = hexmesh_robot::RobotModel::load(robot).map_err(|e| launch::BadConfig(e.to_string()))?;
    let text = hexmesh_robot::urdf::urdf(&m, "hexmesh");
    match output {
        Some(p) => std::fs::write(p, text)?,
        None => print!("{text}"),
    }
    Ok(0)
}

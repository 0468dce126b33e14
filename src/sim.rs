//! `hexmesh sim FILE`: the launch file's mesh stepped in one process (`hexmesh_sim`), with the
//! same payloads as `hexmesh launch FILE --clock lockstep` and the same summary.

use crate::launch::BadConfig;
use crate::summary::Summary;
use anyhow::Result;
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct SimArgs {
    /// Launch file.
    #[arg(default_value = "launch.toml")]
    pub file: PathBuf,
    /// Run length in s of robot time (overrides the file's; it must be finite).
    #[arg(long, value_parser = crate::args::duration_s)]
    pub duration: Option<f64>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// The plant's terrain file (overrides the file's `plant.terrain`).
    #[arg(long)]
    pub terrain: Option<PathBuf>,
    /// Record to this file (none by default; an existing file is never overwritten).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Write the summary as JSON here.
    #[arg(long)]
    pub summary_json: Option<PathBuf>,
    /// Override a launch-file key, checked as the file is (repeatable), as `hexmesh launch --set`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<hexmesh_config::overrides::Set>,
}

pub fn run(a: SimArgs) -> Result<i32> {
    let launch =
        hexmesh_config::Launch::load_with(&a.file, &a.set).map_err(|e| BadConfig(e.to_string()))?;
    let opt = hexmesh_sim::SimOptions {
        duration_s: a.duration,
        seed: a.seed,
        terrain: a.terrain.clone(),
    };
    let dir = std::env::temp_dir().join(format!("hexmesh-sim-{}", std::process::id()));
    let started = std::time::Instant::now();
    let files = match hexmesh_sim::run(&launch, &opt, a.record.as_deref(), &dir) {
        Ok(f) => f,
        Err(e) if e.downcast_ref::<hexmesh_sim::SimError>().is_some() => {
            let _ = std::fs::remove_dir_all(&dir);
            return Err(BadConfig(format!("{e:#}")).into());
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&dir);
            return Err(e);
        }
    };
    let wall_s = started.elapsed().as_secs_f64();
    let mut summary = Summary::collect(
        &dir,
        files.first().map(|p| p.as_path()),
        &[],
        wall_s,
        "duration reached (one process)",
        0,
        Vec::new(),
    );
    summary.add_stride_energy(&launch);
    let _ = std::fs::remove_dir_all(&dir);
    // one process did all of it
    if let Some(cpu) = summary.cpu_s.remove("plant") {
        summary.cpu_s.insert("hexmesh sim".into(), cpu);
    }
    print!("{}", summary.human());
    if let Some(p) = &a.summary_json {
        summary.wall_s = wall_s;
        std::fs::write(p, serde_json::to_vec_pretty(&summary)?)?;
    }
    Ok(if summary.recording_failed.is_some() {
        crate::launch::PERMANENT_FAILURE
    } else {
        0
    })
}

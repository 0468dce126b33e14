//! Steps the estimator's library on the robot states of a recording and compares what it
//! finds with the estimates the mesh's estimator published in the same run.
//!
//! `cargo run --release --example estimate_terrain -- RUN.mcap LAUNCH.toml`
//! (the launch file the run was made with: its `[estimator]` and robot file)

use anyhow::{Context, Result};
use hexmesh_config::Launch;
use hexmesh_robot::RobotModel;
use ipc_types::{names, LegSetpoint, RobotState, TerrainEstimate, LEGS};
use std::collections::BTreeMap;
use std::path::Path;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [rec, launch] = &args[..] else {
        anyhow::bail!("usage: estimate_terrain RUN.mcap LAUNCH.toml");
    };
    let launch = Launch::load(Path::new(launch))?;
    let robot = RobotModel::load(&launch.robot_path)?;
    let bytes = std::fs::read(rec).with_context(|| format!("reading {rec}"))?;
    // the run's states, estimates and planned phases by cycle (the file is in arrival order)
    let (mut states, mut recorded) = (BTreeMap::new(), BTreeMap::new());
    let mut planned: BTreeMap<u64, [Option<u32>; LEGS]> = BTreeMap::new();
    let mut decoder = recorder::decode::Decoder::default();
    for m in mcap::MessageStream::new(&bytes)? {
        let m = m?;
        match m.channel.topic.as_str() {
            "/hexmesh/robot/state" => {
                let s: RobotState = serde_json::from_value(decoder.value(&m)?)?;
                states.insert(s.header.seq, s);
            }
            "/hexmesh/est/terrain" => {
                let t: TerrainEstimate = serde_json::from_value(decoder.value(&m)?)?;
                recorded.insert(t.header.seq, t);
            }
            t if names::PLAN_LEG
                .iter()
                .any(|p| t.strip_prefix('/') == Some(p)) =>
            {
                let p: LegSetpoint = serde_json::from_value(decoder.value(&m)?)?;
                if (p.leg as usize) < LEGS {
                    planned.entry(p.header.seq).or_default()[p.leg as usize] = Some(p.phase);
                }
            }
            _ => {}
        }
    }
    let mut est =
        estimator::Estimator::new(&launch.file.estimator, launch.file.mesh.cycle(), &robot);
    let (mut compared, mut worst_slope, mut worst_nesm) = (0, 0.0f64, 0.0f64);
    for (seq, s) in &states {
        let mine = est.step(s, &planned.get(seq).copied().unwrap_or_default());
        if let Some(theirs) = recorded.get(seq).filter(|t| t.plane_valid == 1) {
            let d = (mine.slope_pitch - theirs.slope_pitch).abs();
            worst_slope = worst_slope.max(d.max((mine.slope_roll - theirs.slope_roll).abs()));
            worst_nesm = worst_nesm.max((mine.nesm - theirs.nesm).abs());
            compared += 1;
        }
    }
    println!(
        "{} states stepped, {compared} estimates compared: largest difference {:.3e} rad of \
         slope, {:.3e} m of NESM",
        states.len(),
        worst_slope,
        worst_nesm
    );
    Ok(())
}

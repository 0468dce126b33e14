//! `hexmesh experiment attitude` (the paper's Fig. 6): a stride's energy against the torso's
//! pitch alpha and roll beta on terrains that pitch and roll together, (5, 30), (10, 20) and
//! (10, 10) deg (`terrain/pitch-P-roll-R.toml`, hard ground), at the paper's 0.4 m torso
//! height:
//!
//! - the planner's energy model (`posture::EnergyModel`, the one the posture network is
//!   trained on) on a fine grid of alpha and beta from level to parallel to the ground;
//! - the plant's energy meter on a coarse grid (alpha and beta each level, half-way and
//!   parallel): the last complete stride of a 30 s walk, as `hexmesh experiment posture`
//!   measures it, marked instead where the torso came within 2 cm of the ground.
//!
//! The paper's claim: "when the pitch angle of the terrain is small, and the alpha and beta
//! values are close to the terrain slope, the robot consumes less energy".

use crate::experiment::{posture_run, shipped, shipped_model, ExperimentArgs};
use anyhow::Result;
use hexmesh_config::overrides::LaunchEdit;
use serde_json::Value;

/// (pitch, roll) of each terrain, deg (the paper's Fig. 6).
const TERRAINS: [(i32, i32); 3] = [(5, 30), (10, 20), (10, 10)];
/// Torso height of every run, m (the paper's optimum height in section 4).
const HEIGHT_M: f64 = 0.4;
/// A run whose torso ends this far to the side of its start slid down the slope, m.
const SLID_M: f64 = 0.5;
/// Steps of the model's grid between level and parallel.
const MODEL_STEPS: usize = 6;

fn terrain(p: i32, r: i32) -> String {
    format!("terrain/pitch-{p}-roll-{r}.toml")
}

/// alpha and beta of the plant's grid on terrain (p, r), deg.
fn plant_grid(p: i32, r: i32) -> Vec<(f64, f64)> {
    let steps = |v: i32| [0.0, f64::from(v) / 2.0, f64::from(v)];
    steps(p)
        .into_iter()
        .flat_map(|a| steps(r).into_iter().map(move |b| (a, b)))
        .collect()
}

pub fn run(a: &ExperimentArgs) -> Result<i32> {
    let repo = std::env::current_dir()?;
    let exe = std::env::current_exe()?;
    std::fs::create_dir_all(&a.out)?;
    let base = shipped(a, &repo, "launch.toml")?.to_string();
    let (model, _) = shipped_model(&repo)?;
    let runs: usize = TERRAINS.iter().map(|&(p, r)| plant_grid(p, r).len()).sum();
    let progress = crate::progress::Progress::new("experiment attitude", runs);
    let mut out = Vec::new();
    for (p, r) in TERRAINS {
        // the model: the slope as the estimator reports it (eq. 2: pitch positive nose down)
        let slope = planner::posture::Slope {
            pitch: -f64::from(p).to_radians(),
            roll: f64::from(r).to_radians(),
        };
        // the model's stride energy where the legs reach, kJ, and whether the planner would
        // take the posture (safety zone, stability margin, pump pressure)
        let model_at = |alpha: f64, beta: f64| -> (Option<f64>, bool) {
            let pose = planner::posture::Posture {
                height: HEIGHT_M,
                pitch: -alpha.to_radians(),
                roll: beta.to_radians(),
            };
            let e = model.evaluate(&pose, &slope);
            (
                e.reachable.then_some(e.energy / 1e3),
                model.cost(&pose, &slope).is_finite(),
            )
        };
        let mut model_cells = Vec::new();
        for i in 0..=MODEL_STEPS {
            for j in 0..=MODEL_STEPS {
                let alpha = f64::from(p) * i as f64 / MODEL_STEPS as f64;
                let beta = f64::from(r) * j as f64 / MODEL_STEPS as f64;
                let (kj, ok) = model_at(alpha, beta);
                model_cells.push(serde_json::json!({
                    "alpha_deg": alpha, "beta_deg": beta, "model_kj": kj, "model_feasible": ok,
                }));
            }
        }
        let mut plant_cells = Vec::new();
        for (alpha, beta) in plant_grid(p, r) {
            let mut e = LaunchEdit::parse(&base).map_err(anyhow::Error::msg)?;
            e.remove("planner.posture")
                .and_then(|e| e.replace("planner.body_height", HEIGHT_M))
                .and_then(|e| e.set("planner.torso_pitch_deg", alpha))
                .and_then(|e| e.set("planner.torso_roll_deg", beta))
                .map_err(anyhow::Error::msg)?;
            let slug = format!("attitude-{p}-{r}-a{alpha}-b{beta}");
            eprintln!("experiment: terrain ({p}, {r}) deg, pitch {alpha} deg, roll {beta} deg ...");
            let (ran, s) = posture_run(a, &exe, &repo, &slug, &e.to_string(), &terrain(p, r))?;
            progress.tick();
            plant_cells.push(plant_cell(alpha, beta, ran, &s, model_at(alpha, beta)));
        }
        out.push(serde_json::json!({
            "terrain_pitch_deg": p, "terrain_roll_deg": r,
            "model": model_cells, "plant": plant_cells,
        }));
    }
    print_tables(&out);
    plot(&a.out.join("attitude.png"), &out)?;
    std::fs::write(
        a.out.join("attitude.json"),
        serde_json::to_vec_pretty(&out)?,
    )?;
    println!("\nJSON and the PNG plot in {}", a.out.display());
    Ok(0)
}

/// One plant run: valid when it ran, the torso kept 2 cm clear of the ground without touching
/// it, did not slide sideways by [`SLID_M`], and a stride's energy was metered.
fn plant_cell(alpha: f64, beta: f64, ran: bool, s: &Value, model: (Option<f64>, bool)) -> Value {
    let pl = &s["plant"];
    let end = &pl["end_truth"];
    let clear = end["torso_clearance_m"].as_f64().unwrap_or(0.0);
    let touched = end["torso_ground_force_n"].as_f64().unwrap_or(1.0) > 0.0;
    let energy = pl["stride_energy_j"].as_f64().unwrap_or(0.0);
    // the walk runs along x: a torso carried sideways is the robot sliding down the roll
    let y = |k: &str| pl[k][1].as_f64().unwrap_or(f64::NAN);
    let slid = (y("end") - y("start")).abs();
    let valid = ran && !touched && clear > 0.02 && energy > 0.0 && slid < SLID_M;
    serde_json::json!({
        "alpha_deg": alpha, "beta_deg": beta, "valid": valid,
        "plant_kj": energy / 1e3, "model_kj": model.0, "model_feasible": model.1,
        "end_clearance_m": clear, "walked_m": s["distance_m"], "slid_m": slid,
        "limit_cycles": s["limit_cycles_per_leg"].as_array().map_or(0, |v| {
            v.iter().filter_map(Value::as_u64).sum::<u64>()
        }),
        "end_rpy_deg": end["rpy_deg"],
    })
}

fn print_tables(out: &[Value]) {
    let kj = |v: &Value| match v.as_f64() {
        Some(x) => format!("{x:>8.1}"),
        None => format!("{:>8}", "-"),
    };
    // the model's figure, starred where the planner would refuse the posture
    let model_kj = |c: &Value| match c["model_kj"].as_f64() {
        Some(x) if c["model_feasible"] == true => format!("{x:>8.1} "),
        Some(x) => format!("{x:>8.1}*"),
        None => format!("{:>8} ", "-"),
    };
    for t in out {
        let (p, r) = (&t["terrain_pitch_deg"], &t["terrain_roll_deg"]);
        println!(
            "\nterrain pitch {p} deg, roll {r} deg: the model's stride energy, kJ (rows torso pitch, \
             columns torso roll; a star: outside the planner's safety zone, stability margin or \
             pump pressure; a dash: out of the legs' reach)"
        );
        let cells = t["model"].as_array().map_or(&[][..], |v| v.as_slice());
        let betas: Vec<f64> = cells
            .iter()
            .filter(|c| c["alpha_deg"].as_f64() == Some(0.0))
            .filter_map(|c| c["beta_deg"].as_f64())
            .collect();
        let head: Vec<String> = betas.iter().map(|b| format!("{b:>8.1} ")).collect();
        println!("{:>10} {}", "alpha\\beta", head.join(""));
        for row in cells.chunks(betas.len().max(1)) {
            let a = row[0]["alpha_deg"].as_f64().unwrap_or(f64::NAN);
            let v: Vec<String> = row.iter().map(model_kj).collect();
            println!("{a:>10.1} {}", v.join(""));
        }
        println!(
            "the plant's last complete stride, kJ, beside the model (a dash: the torso within 2 cm \
             of the ground, or slid {SLID_M} m or more sideways)"
        );
        println!(
            "{:>8} {:>8} {:>9} {:>10} {:>10} {:>9} {:>8} {:>8}",
            "alpha", "beta", "plant", "model", "clearance", "walked m", "slid m", "limits"
        );
        for c in t["plant"].as_array().into_iter().flatten() {
            let plant = if c["valid"] == true {
                kj(&c["plant_kj"])
            } else {
                format!("{:>8}", "-")
            };
            println!(
                "{:>8.1} {:>8.1} {plant:>9} {:>10} {:>10.3} {:>9.2} {:>8.2} {:>8}",
                c["alpha_deg"].as_f64().unwrap_or(f64::NAN),
                c["beta_deg"].as_f64().unwrap_or(f64::NAN),
                model_kj(c),
                c["end_clearance_m"].as_f64().unwrap_or(f64::NAN),
                c["walked_m"].as_f64().unwrap_or(f64::NAN),
                c["slid_m"].as_f64().unwrap_or(f64::NAN),
                c["limit_cycles"],
            );
        }
    }
}

/// Per terrain, the model's energy against the torso's roll, a line per torso pitch, and the
/// plant's valid runs as lines of their own.
fn plot(path: &std::path::Path, out: &[Value]) -> Result<()> {
    use crate::plot::{figure, Panel, Series};
    let mut panels = Vec::new();
    for t in out {
        let mut series = Vec::new();
        let alphas: Vec<f64> = {
            let mut v: Vec<f64> = t["plant"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(|c| c["alpha_deg"].as_f64())
                .collect();
            v.dedup();
            v
        };
        for (i, &alpha) in alphas.iter().enumerate() {
            for (src, key, name) in [
                ("model", "model_kj", "model"),
                ("plant", "plant_kj", "plant"),
            ] {
                let points: Vec<(f64, f64)> = t[src]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter(|c| c["alpha_deg"].as_f64() == Some(alpha))
                    .filter(|c| src == "model" || c["valid"] == true)
                    .filter_map(|c| Some((c["beta_deg"].as_f64()?, c[key].as_f64()?)))
                    .collect();
                series.push(Series {
                    name: format!("{name}, pitch {alpha:.1} deg"),
                    colour: if src == "model" { i + 1 } else { i + 4 },
                    points,
                });
            }
        }
        panels.push(Panel {
            y_label: format!(
                "({}, {}) deg: stride kJ",
                t["terrain_pitch_deg"], t["terrain_roll_deg"]
            ),
            series,
        });
    }
    figure(
        path,
        "a stride's energy against the torso's roll and pitch on terrains that pitch and roll (Fig. 6)",
        "torso roll beta, deg",
        &panels,
    )
}

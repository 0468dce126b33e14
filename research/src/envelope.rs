//! `hexmesh experiment envelope`: the paper's claimed climbing capability (40 deg
//! longitudinal and 30 deg lateral slopes, 1 m obstacles, 1.2 m trenches), each case one
//! lockstep walk of the shipped launch file, reported as what the robot does:
//!
//! - **crossed**: past the feature (the slope climbed 1 m, the boulder passed);
//! - **held**: the planner stopped it with every foot down, with its reason (the ground
//!   steeper than `[planner] max_slope_deg`, or no safe heading), and it stayed put;
//! - **slid**: the torso ended more than 0.3 m lower than it stood (down the slope);
//! - **torso down**: a torso corner on the ground at the end;
//! - **not modelled**: the plant has no such terrain (a trench: the terrain file refuses a
//!   step below the plane).
//!
//! Beside each slope, the friction that holding any body on it takes (tan of the slope)
//! against the ground's.

use crate::experiment::{posture_run, shipped, ExperimentArgs};
use anyhow::{Context, Result};
use hexsim::terrain::Terrain;
use serde_json::Value;

/// A case: its name, the paper's claim, its terrain file (`None`: not modelled), its robot
/// time, s, and the x the robot must pass to have crossed (slopes: `None`, 1 m of climb).
struct Case {
    name: &'static str,
    claim: &'static str,
    terrain: Option<&'static str>,
    duration_s: f64,
    past_x: Option<f64>,
}

const CASES: [Case; 4] = [
    Case {
        name: "40 deg slope",
        claim: "climbs a 40 deg longitudinal slope",
        terrain: Some("terrain/slope-40.toml"),
        duration_s: 60.0,
        past_x: None,
    },
    Case {
        name: "30 deg cross slope",
        claim: "walks across a 30 deg lateral slope",
        terrain: Some("terrain/cross-slope-30.toml"),
        duration_s: 60.0,
        past_x: None,
    },
    Case {
        name: "1 m boulder",
        claim: "crosses 1 m obstacles",
        terrain: Some("terrain/boulder-1m.toml"),
        duration_s: 120.0,
        past_x: Some(9.0),
    },
    Case {
        name: "1.2 m trench",
        claim: "crosses 1.2 m trenches",
        terrain: None,
        duration_s: 0.0,
        past_x: None,
    },
];

/// A torso this much lower at the end than where it stood slid down, m.
const SLID_M: f64 = 0.3;
/// A slope counts as climbed after this much rise, m.
const CLIMB_M: f64 = 1.0;

pub fn run(a: &ExperimentArgs) -> Result<i32> {
    let repo = std::env::current_dir()?;
    let exe = std::env::current_exe()?;
    std::fs::create_dir_all(&a.out)?;
    let text = shipped(a, &repo, "launch.toml")?.to_string();
    let progress = crate::progress::Progress::new("experiment envelope", CASES.len());
    let mut rows = Vec::new();
    for c in &CASES {
        let row = match c.terrain {
            None => serde_json::json!({
                "case": c.name, "claim": c.claim, "outcome": "not modelled",
                "reason": "the plant's terrain has no trench: a terrain file refuses a step below the plane",
            }),
            Some(file) => {
                let terrain =
                    Terrain::load(&repo.join(file)).with_context(|| format!("terrain {file}"))?;
                eprintln!("experiment: {} ...", c.name);
                let a2 = ExperimentArgs {
                    duration: Some(a.duration.unwrap_or(c.duration_s)),
                    ..a.clone()
                };
                let slug = format!("envelope-{}", c.name.replace(' ', "-"));
                let (ran, s) = posture_run(&a2, &exe, &repo, &slug, &text, file)?;
                outcome(c, &terrain, ran, &s)
            }
        };
        progress.tick();
        rows.push(row);
    }
    print_rows(&rows);
    std::fs::write(
        a.out.join("envelope.json"),
        serde_json::to_vec_pretty(&rows)?,
    )?;
    println!("\nJSON in {}", a.out.display());
    Ok(0)
}

/// What the robot did in the run with summary `s` on `terrain`.
fn outcome(c: &Case, terrain: &Terrain, ran: bool, s: &Value) -> Value {
    let pl = &s["plant"];
    let at = |k: &str, i: usize| pl[k][i].as_f64().unwrap_or(f64::NAN);
    let (dx, dy, dz) = (
        at("end", 0) - at("start", 0),
        at("end", 1) - at("start", 1),
        at("end", 2) - at("start", 2),
    );
    let end = &pl["end_truth"];
    let down = end["torso_ground_force_n"].as_f64().unwrap_or(0.0) > 0.0;
    let steep = s["planner"]["steep_steps"].as_u64().unwrap_or(0);
    let limits: u64 = s["limit_cycles_per_leg"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(Value::as_u64)
        .sum();
    let stopped = s["planner"]["stopped_steps"].as_u64().unwrap_or(0);
    let slope_deg = terrain.slope().to_degrees();
    let mu = terrain.materials.hard.friction;
    // the torso stands up from the ground: its rise counts from a standing height
    let stood = s["stood_up"] == true;
    let crossed = match c.past_x {
        Some(x) => at("end", 0) > x,
        None => dz > CLIMB_M,
    };
    let (outcome, reason) = if !ran {
        ("failed", "the run did not end cleanly".to_string())
    } else if !stood {
        ("did not stand", String::new())
    } else if down {
        ("torso down", String::new())
    } else if dz < -SLID_M {
        (
            "slid",
            format!(
                "{:.0} m down the slope; holding any body on {slope_deg:.0} deg takes a friction of {:.2}, the ground's is {mu:.2}",
                -dz / terrain.slope().sin().max(1e-9),
                terrain.slope().tan()
            ),
        )
    } else if crossed && dy.abs() > 1.0 {
        (
            "crossed",
            format!("around it, {:.1} m to the side: higher than [planner.avoid] step_height_m, so avoided", dy.abs()),
        )
    } else if crossed {
        ("crossed", String::new())
    } else if steep > 0 {
        (
            "held",
            format!("the ground steeper than max_slope_deg: {steep} steps with every foot down"),
        )
    } else if stopped > 0 {
        (
            "held",
            format!("no safe heading: {stopped} steps with every foot down"),
        )
    } else {
        ("short", "walked, but not past the feature".to_string())
    };
    serde_json::json!({
        "case": c.name, "claim": c.claim, "outcome": outcome, "reason": reason,
        "slope_deg": slope_deg, "friction_needed": terrain.slope().tan(), "friction": mu,
        "dx_m": dx, "dy_m": dy, "dz_m": dz, "walked_m": s["distance_m"],
        "max_tilt_deg": s["max_tilt_deg"], "min_clearance_m": s["min_clearance_m"],
        "steep_steps": steep, "stopped_steps": stopped, "limit_cycles": limits,
        "mapped_obstacles": s["planner"]["mapped_obstacles"],
    })
}

fn print_rows(rows: &[Value]) {
    println!(
        "\n{:<20} {:<13} {:>7} {:>7} {:>7} {:>9} {:>9} {:>7}  reason",
        "case", "outcome", "dx m", "dy m", "dz m", "max tilt", "clearance", "limits"
    );
    let f = |v: &Value| match v.as_f64() {
        Some(x) => format!("{x:.2}"),
        None => "-".into(),
    };
    for r in rows {
        println!(
            "{:<20} {:<13} {:>7} {:>7} {:>7} {:>9} {:>9} {:>7}  {}",
            r["case"].as_str().unwrap_or(""),
            r["outcome"].as_str().unwrap_or(""),
            f(&r["dx_m"]),
            f(&r["dy_m"]),
            f(&r["dz_m"]),
            f(&r["max_tilt_deg"]),
            f(&r["min_clearance_m"]),
            r["limit_cycles"]
                .as_u64()
                .map_or("-".into(), |v| v.to_string()),
            r["reason"].as_str().unwrap_or("")
        );
    }
    println!("(limits: leg-cycles whose joint targets lay past a joint's range, clamped)");
    println!("(the paper claims, in order: {})", {
        let c: Vec<&str> = CASES.iter().map(|c| c.claim).collect();
        c.join("; ")
    });
}

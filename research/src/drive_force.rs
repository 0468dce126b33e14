//! `hexmesh experiment drive-force` (the paper's Fig. 5): the thigh and shin cylinders' forces
//! holding a constant vertical foot force, against where the foot stands below its hip joint,
//! H0 (depth) and B0 (horizontal reach in the leg plane), from the robot file's geometry: the
//! joint torques J^T f (eq. 1's Jacobian) through each cylinder's lever arm (law of cosines on
//! its mounting pins). The hydraulic system's drive force is the larger of the two (the
//! paper: "determined by the maximum load"); the pressure it needs is that force over the
//! chamber area it pushes on. Every leg has the same links and cylinders, so one leg stands
//! for all (the paper shows its Leg 5). The foot force is a third of the weight: a tripod's
//! share (the paper's Legs 1, 3 and 5 in support); the forces scale with it.
//!
//! A statics computation on the same geometry the plant integrates, no run of the plant.

use anyhow::{Context, Result};
use hexmesh_robot::RobotModel;
use nalgebra::Vector3;
use std::path::Path;

/// The grid, m: the paper's B0 range 0.65-1.75 m and a little beyond, H0 over the legs' reach.
const B0: (f64, f64, f64) = (0.5, 2.0, 0.05);
const H0: (f64, f64, f64) = (0.2, 1.6, 0.05);
/// B0 of the plotted lines, m (the paper's range, its ends included).
const LINES: [f64; 5] = [0.65, 0.95, 1.25, 1.55, 1.75];

/// One foot position's forces.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Cell {
    pub b0_m: f64,
    pub h0_m: f64,
    /// Push of the thigh and the shin cylinder (negative: pulling), N.
    pub thigh_n: f64,
    pub shin_n: f64,
    /// The larger magnitude, N, and the pressure it needs, MPa.
    pub drive_n: f64,
    pub pressure_mpa: f64,
}

/// The forces with the foot at (b0, h0) from leg `l`'s hip joint carrying `f` N upward, or
/// `None` out of reach or past a joint's range.
pub fn cell(robot: &RobotModel, l: usize, b0: f64, h0: f64, f: f64) -> Option<Cell> {
    let leg = &robot.legs[l];
    let (s, c) = leg.yaw.sin_cos();
    let pos = leg.mount + Vector3::new(c * b0, s * b0, -h0);
    let q = leg.ik(&pos).ok().filter(|q| leg.in_range(q))?;
    let (_, jac) = leg.fk_jacobian(&q);
    let tau = jac.transpose() * Vector3::new(0.0, 0.0, f); // the ground's force on the foot
    let push = |k: usize| {
        let cyl = &robot.cylinders[k];
        let (_, lever) = cyl.length(q[k]);
        let push = -tau[k] / lever; // the cylinder holds the joint against the foot's torque
        let area = if push >= 0.0 { cyl.area_a } else { cyl.area_b };
        (push, push.abs() / area)
    };
    let ((thigh, p2), (shin, p3)) = (push(1), push(2));
    Some(Cell {
        b0_m: b0,
        h0_m: h0,
        thigh_n: thigh,
        shin_n: shin,
        drive_n: thigh.abs().max(shin.abs()),
        pressure_mpa: p2.max(p3) / 1e6,
    })
}

/// from, from + by, ... to, rounded to the centimetre (the grid's values print as set).
fn steps((from, to, by): (f64, f64, f64)) -> Vec<f64> {
    let n = ((to - from) / by).round() as usize;
    (0..=n)
        .map(|i| ((from + by * i as f64) * 100.0).round() / 100.0)
        .collect()
}

/// Every cell of the grid for leg `l` (the reachable ones).
pub fn grid(robot: &RobotModel, l: usize, f: f64) -> Vec<Cell> {
    let mut out = Vec::new();
    for h0 in steps(H0) {
        for b0 in steps(B0) {
            out.extend(cell(robot, l, b0, h0, f));
        }
    }
    out
}

/// Along each B0 line: the H0 of the least drive force, whether the force first falls and then
/// rises with H0, and the share of H0 rows in which the force grows with B0.
fn trends(cells: &[Cell]) -> serde_json::Value {
    let at = |b0: f64| -> Vec<&Cell> {
        cells
            .iter()
            .filter(|c| (c.b0_m - b0).abs() < 1e-9)
            .collect()
    };
    let lines: Vec<serde_json::Value> = LINES
        .iter()
        .map(|&b0| {
            let line = at(b0);
            let best = line.iter().min_by(|a, b| a.drive_n.total_cmp(&b.drive_n));
            let u = best.is_some_and(|m| {
                line.first().is_some_and(|f| f.drive_n > m.drive_n)
                    && line.last().is_some_and(|l| l.drive_n > m.drive_n)
            });
            serde_json::json!({
                "b0_m": b0,
                "h0_range_m": [line.first().map(|c| c.h0_m), line.last().map(|c| c.h0_m)],
                "least_at_h0_m": best.map(|c| c.h0_m),
                "least_drive_kn": best.map(|c| c.drive_n / 1e3),
                "falls_then_rises": u,
            })
        })
        .collect();
    // rows of H0 over the paper's B0 range: the force at every larger B0 at least as large
    let (mut rows, mut growing) = (0, 0);
    for h0 in steps(H0) {
        let row: Vec<&Cell> = cells
            .iter()
            .filter(|c| (c.h0_m - h0).abs() < 1e-9 && c.b0_m >= 0.65 - 1e-9 && c.b0_m <= 1.75)
            .collect();
        if row.len() < 2 {
            continue;
        }
        rows += 1;
        if row.windows(2).all(|w| w[1].drive_n >= w[0].drive_n) {
            growing += 1;
        }
    }
    serde_json::json!({ "lines": lines, "rows": rows, "rows_growing_with_b0": growing })
}

fn plot(path: &Path, cells: &[Cell], f: f64) -> Result<()> {
    use crate::plot::{figure, Panel, Series};
    let series = |get: fn(&Cell) -> f64| -> Vec<Series> {
        LINES
            .iter()
            .enumerate()
            .map(|(i, &b0)| Series {
                name: format!("B0 {b0:.2} m"),
                colour: i + 1,
                points: cells
                    .iter()
                    .filter(|c| (c.b0_m - b0).abs() < 1e-9)
                    .map(|c| (c.h0_m, get(c)))
                    .collect(),
            })
            .collect()
    };
    figure(
        path,
        &format!(
            "drive forces holding {:.1} kN at the foot against its depth H0 below the hip joint",
            f / 1e3
        ),
        "H0, m",
        &[
            Panel {
                y_label: "thigh cylinder push, kN".into(),
                series: series(|c| c.thigh_n / 1e3),
            },
            Panel {
                y_label: "shin cylinder push, kN".into(),
                series: series(|c| c.shin_n / 1e3),
            },
            Panel {
                y_label: "drive force F = max(|thigh|, |shin|), kN".into(),
                series: series(|c| c.drive_n / 1e3),
            },
        ],
    )
}

pub fn run(out: &Path) -> Result<i32> {
    let repo = std::env::current_dir()?;
    std::fs::create_dir_all(out)?;
    let launch = hexmesh_config::Launch::load(&repo.join("launch.toml"))?;
    let robot = RobotModel::load(&launch.robot_path)
        .with_context(|| format!("robot file {}", launch.robot_path.display()))?;
    let f = robot.weight() / 3.0;
    let leg = 4; // RM: any leg, they share links and cylinders
    let cells = grid(&robot, leg, f);
    println!(
        "drive force F = max(|thigh|, |shin|), kN, holding {:.1} kN vertical at the foot \
         (a tripod's share of {:.0} kg); a dash: out of reach or past a joint's range",
        f / 1e3,
        robot.mass
    );
    let cols: Vec<f64> = steps((0.65, 1.75, 0.1));
    let head: Vec<String> = cols.iter().map(|b| format!("{b:>6.2}")).collect();
    println!("H0 m \\ B0 m {}", head.join(""));
    for h0 in steps((0.3, 1.5, 0.1)) {
        let row: Vec<String> = cols
            .iter()
            .map(|&b0| match cell(&robot, leg, b0, h0, f) {
                Some(c) => format!("{:>6.1}", c.drive_n / 1e3),
                None => format!("{:>6}", "-"),
            })
            .collect();
        println!("{h0:>10.2} {}", row.join(""));
    }
    let t = trends(&cells);
    println!("\nalong H0, per B0 (paper: F first falls, then rises, with H0):");
    for l in t["lines"].as_array().into_iter().flatten() {
        let n = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
        println!(
            "  B0 {:.2} m: reachable H0 {:.2} to {:.2} m, least F {:.1} kN at H0 {:.2} m; falls then rises: {}",
            n(&l["b0_m"]),
            n(&l["h0_range_m"][0]),
            n(&l["h0_range_m"][1]),
            n(&l["least_drive_kn"]),
            n(&l["least_at_h0_m"]),
            l["falls_then_rises"]
        );
    }
    println!(
        "along B0 0.65-1.75 m (paper: F grows with B0): in {} of {} rows of H0 it does at every step",
        t["rows_growing_with_b0"], t["rows"]
    );
    plot(&out.join("drive-force.png"), &cells, f)?;
    let mut csv = String::from("b0_m,h0_m,thigh_n,shin_n,drive_n,pressure_mpa\n");
    for c in &cells {
        csv.push_str(&format!(
            "{:.2},{:.2},{:.1},{:.1},{:.1},{:.3}\n",
            c.b0_m, c.h0_m, c.thigh_n, c.shin_n, c.drive_n, c.pressure_mpa
        ));
    }
    std::fs::write(out.join("drive-force.csv"), csv)?;
    std::fs::write(
        out.join("drive-force.json"),
        serde_json::to_vec_pretty(&serde_json::json!({
            "foot_force_n": f,
            "leg": hexmesh_robot::LEG_NAMES[leg],
            "trends": t,
            "grid": cells,
        }))?,
    )?;
    println!("\nCSV, JSON and the PNG plot in {}", out.display());
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexmesh_robot::DEFAULT_ROBOT_TOML;

    /// The cylinder forces do the foot force's virtual work: at a foot position reached by
    /// the joints, lever arm times push balances J^T f on each joint; and the same foot position
    /// on every leg gives the same forces (one geometry).
    #[test]
    fn the_forces_balance_the_foot_and_every_leg_is_alike() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let f = 11_000.0;
        let c = cell(&robot, 4, 1.2, 0.7, f).expect("a standing foot is reachable");
        let leg = &robot.legs[4];
        let (s, co) = leg.yaw.sin_cos();
        let q = leg
            .ik(&(leg.mount + Vector3::new(co * 1.2, s * 1.2, -0.7)))
            .unwrap();
        // the shin: the foot's moment about the knee, by hand (horizontal distance x force)
        let knee = leg.joint_points(&q)[2];
        let foot = leg.fk(&q);
        let arm = (foot - knee).xy().norm();
        let (_, lever) = robot.cylinders[2].length(q[2]);
        assert!(
            ((c.shin_n * lever).abs() - arm * f).abs() < 1e-6 * f,
            "{c:?}"
        );
        for l in 0..6 {
            let o = cell(&robot, l, 1.2, 0.7, f).unwrap();
            assert!((o.drive_n - c.drive_n).abs() < 1e-6, "leg {l}: {o:?}");
        }
        // out of reach: nothing
        assert!(cell(&robot, 4, 3.5, 0.5, f).is_none());
        // the forces scale with the foot force
        let d = cell(&robot, 4, 1.2, 0.7, 2.0 * f).unwrap();
        assert!((d.drive_n - 2.0 * c.drive_n).abs() < 1e-6);
    }
}

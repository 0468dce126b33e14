//! The learning inner loop on the plant (eq. 19-23): the network takes over from the PD.

mod common;

use common::*;

/// A 90 s lockstep walk with the shipped launch file, in one process (`hexmesh sim`, the
/// lockstep mesh's payloads bit for bit: tests/sim.rs): in swing, the PD's share of the inner
/// loop's command falls by at least 80 % from the first 5 s to the last, and the joint error
/// does not grow.
#[test]
fn the_network_takes_over_from_the_pd_on_the_plant() {
    let m = TestMesh::new("inner-loop", 41900, |t| t);
    let summary = m.summary_path().display().to_string();
    let out = m.sim(&["--duration", "90", "--summary-json", &summary]);
    assert_eq!(out.status.code(), Some(0));
    let s = m.summary();
    assert_eq!(s["deadline_misses"], 0);
    let i = &s["inner_loop"];
    let bins = |k: &str| -> Vec<f64> {
        i[k].as_array()
            .unwrap_or_else(|| panic!("inner_loop.{k} in {s}"))
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    let (pd, nn, err) = (bins("pd_mean"), bins("nn_mean"), bins("joint_err_rms"));
    assert_eq!(pd.len(), 18, "18 bins of 5 s: {i}");
    let share = |k: usize| pd[k] / (pd[k] + nn[k]);
    let (first, last) = (0, pd.len() - 1);
    eprintln!(
        "PD share {:.3} -> {:.3}, joint error {:.4} -> {:.4} rad",
        share(first),
        share(last),
        err[first],
        err[last]
    );
    assert!(share(last) <= 0.2 * share(first), "{i}");
    assert!(err[last] <= err[first], "{i}");
}

/// A 300 s lockstep walk with the shipped launch file, in one process: the learning stays out
/// of the network's saturation (eq. 21 alone drove it there after about 2 minutes, and then the
/// feet landed with up to 60 kN and the pump ran into its limit), so no foot ever carries more
/// than two thirds of the robot's weight on flat ground and the pump stays below 90 % of its
/// largest pressure.
#[test]
fn a_long_walk_keeps_the_learning_inner_loop_bounded() {
    let m = TestMesh::new("inner-long", 41910, |t| t);
    let summary = m.summary_path().display().to_string();
    let out = m.sim(&["--duration", "300", "--summary-json", &summary]);
    assert_eq!(out.status.code(), Some(0));
    let s = m.summary();
    let plant = &s["plant"];
    let robot = hexmesh_robot::RobotModel::load(&repo().join("robot.toml")).unwrap();
    let weight = robot.mass * 9.81;
    let max_foot = plant["max_foot_force_n"].as_f64().unwrap();
    eprintln!(
        "largest foot force {max_foot:.0} N ({:.0} % of m g), peak pump pressure {} MPa, last stride {} kJ",
        100.0 * max_foot / weight,
        plant["peak_supply_pressure_mpa"],
        plant["stride_energy_j"].as_f64().unwrap() / 1e3
    );
    assert!(max_foot < 2.0 / 3.0 * weight, "{plant}");
    let limit = robot.hydraulics.supply_max / 1e6;
    assert!(
        plant["peak_supply_pressure_mpa"].as_f64().unwrap() < 0.9 * limit,
        "{plant}"
    );
}

/// The same walk at 2 kHz as at 1 kHz (`mesh.cycle_us = 500`, the physics step 0.1 ms in
/// both: 10 sub-steps at 1 kHz, the file's 5 at 2 kHz): every controller's discretisation
/// follows the cycle, so the robot does what it did, within what a finer sampling changes.
#[test]
fn the_walk_at_2_khz_is_the_walk_at_1_khz() {
    let run = |name: &str, port: u16, edit: fn(String) -> String| {
        let m = TestMesh::new(name, port, edit);
        let summary = m.summary_path().display().to_string();
        let out = m.sim(&["--duration", "20", "--summary-json", &summary]);
        assert_eq!(out.status.code(), Some(0), "{name}");
        m.summary()
    };
    let a = run("rate-1k", 41920, |t| {
        edited(t, &[("substeps = 5 ", "substeps = 10 ")])
    });
    let b = run("rate-2k", 41930, |t| {
        edited(
            t,
            &[
                ("cycle_us = 1000 ", "cycle_us = 500 "),
                ("deadline_us = 800", "deadline_us = 400"),
            ],
        )
    });
    assert_eq!(
        (a["cycles"].as_u64(), b["cycles"].as_u64()),
        (Some(20_000), Some(40_000))
    );
    let f = |s: &serde_json::Value, k: &str| {
        k.split('.')
            .fold(s, |v, p| &v[p])
            .as_f64()
            .unwrap_or_else(|| panic!("{k} in {s}"))
    };
    for (k, tol) in [
        ("distance_m", 0.01),
        ("plant.energy_j", 0.02),
        ("force_rms", 0.05),
        ("plant.max_foot_force_n", 0.05),
    ] {
        let (x, y) = (f(&a, k), f(&b, k));
        eprintln!("{k}: 1 kHz {x:.4}, 2 kHz {y:.4}");
        assert!((y - x).abs() <= tol * x.abs(), "{k}: 1 kHz {x}, 2 kHz {y}");
    }
    // the 10 Hz obstacle frames stay 10 Hz
    assert_eq!(
        a["planner"]["obstacle_reports"],
        b["planner"]["obstacle_reports"]
    );
}

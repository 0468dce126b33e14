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

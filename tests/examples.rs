//! The examples in `examples/` run and say what they promise, as iceoryx2 keeps its examples
//! alive: each is built by `cargo test` and run here against the real binaries.

mod common;

use common::*;
use std::process::{Command, Stdio};

fn example(name: &str) -> Command {
    let dir = hexmesh().parent().unwrap().join("examples");
    let mut c = Command::new(dir.join(name));
    c.current_dir(repo());
    c
}

fn output(c: &mut Command) -> String {
    let out = c.stderr(Stdio::inherit()).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    eprintln!("{text}");
    assert!(out.status.success(), "{:?}: {}", c, out.status);
    text
}

/// The number before `word` in `text`.
fn number_before(text: &str, word: &str) -> f64 {
    let at = text
        .find(word)
        .unwrap_or_else(|| panic!("no `{word}` in {text}"));
    let num = text[..at].split_whitespace().last().unwrap();
    num.parse()
        .unwrap_or_else(|_| panic!("`{num}` before `{word}`"))
}

#[test]
fn single_leg_runs_three_methods_in_process() {
    let text = output(example("single_leg").args(["launch-single-leg.toml", "8"]));
    for m in ["Ic", "Ad", "Af"] {
        let line = text.lines().find(|l| l.starts_with(m)).expect(m);
        let rms = number_before(line, "N over");
        assert!(rms.is_finite() && rms > 0.0, "{line}");
        assert!(number_before(line, "cycles") > 0.0, "{line}");
    }
}

/// The estimator's library, stepped on a run's recorded states, finds what the estimator
/// process published in that run.
#[test]
fn the_estimator_library_agrees_with_the_recorded_estimates() {
    let _one = exclusive();
    let m = TestMesh::new("example-est", 42600, |t| t);
    assert!(m
        .run(&["--clock", "lockstep", "--duration", "4"])
        .status
        .success());
    let rec = recording(&m.summary());
    let text = output(example("estimate_terrain").arg(&rec).arg(&m.launch));
    assert!(number_before(&text, "estimates compared") > 500.0, "{text}");
    assert!(number_before(&text, "rad of slope") < 1e-9, "{text}");
    assert!(number_before(&text, "m of NESM") < 1e-9, "{text}");
}

#[test]
fn subscribe_state_receives_a_running_meshs_states() {
    let _one = exclusive();
    let m = TestMesh::new("example-sub", 42610, |t| t);
    let mut mesh = m.spawn(&["--clock", "lockstep", "--duration", "20", "--no-record"]);
    m.wait_mesh(Mesh::NoRecorder);
    let text = output(example("subscribe_state").args([m.domain.as_str(), "500"]));
    assert_eq!(number_before(&text, "states,"), 500.0, "{text}");
    assert!(text.contains("session 1"), "{text}");
    let status = wait_exit(&mut mesh, std::time::Duration::from_secs(60)).expect("the mesh ends");
    assert!(status.success());
}

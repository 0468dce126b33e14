//! Every experiment runs as shipped: short smoke runs of `rig`, `posture` and `obstacles` in one process and
//! of `robot` through the lockstep mesh (its launch files are written into `--out`, away from
//! the repository: every relative path in them must be made absolute).

mod common;

use common::*;
use std::path::Path;
use std::process::Command;

fn experiment(which: &str, out: &Path, extra: &[&str]) {
    let st = Command::new(hexmesh())
        .current_dir(repo())
        .args(["experiment", which, "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "experiment {which}: {}\n{}",
        String::from_utf8_lossy(&st.stdout),
        String::from_utf8_lossy(&st.stderr)
    );
}

fn csv_rows(p: &Path) -> usize {
    std::fs::read_to_string(p).unwrap().lines().count() - 1
}

fn mcaps(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "mcap")
        })
        .count()
}

fn out_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("hexmesh-exp-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn rig_runs_in_one_process() {
    let out = out_dir("rig");
    experiment(
        "rig",
        &out,
        &["--in-process", "--duration", "10", "--methods", "ic,af"],
    );
    // four grounds, two force profiles, two methods
    assert_eq!(csv_rows(&out.join("rig.csv")), 16);
    assert!(out.join("rig-foam-ramp.png").is_file());
    // each recording is deleted once scored, without --keep-recordings
    assert_eq!(mcaps(&out), 0);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn robot_runs_through_the_mesh() {
    let _one = exclusive();
    let out = out_dir("robot");
    experiment(
        "robot",
        &out,
        &["--duration", "3", "--methods", "ic", "--keep-recordings"],
    );
    // hard and soft ground, every leg or RR alone; asphalt, foam and sand, every leg
    assert_eq!(csv_rows(&out.join("robot.csv")), 7);
    assert_eq!(mcaps(&out), 7);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn posture_runs_in_one_process() {
    let out = out_dir("posture");
    experiment("posture", &out, &["--in-process", "--duration", "2"]);
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("posture.json")).unwrap()).unwrap();
    assert!(v["grid"].as_array().unwrap().len() >= 70, "{}", v["grid"]);
    assert_eq!(v["planner"].as_array().unwrap().len(), 2);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn obstacles_runs_in_one_process() {
    let out = out_dir("obstacles");
    experiment(
        "obstacles",
        &out,
        &[
            "--in-process",
            "--duration",
            "20",
            "--methods",
            "position-open,ic",
        ],
    );
    // a row per method and ground (stones or step, level)
    assert_eq!(csv_rows(&out.join("obstacles.csv")), 4);
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("obstacles.json")).unwrap()).unwrap();
    // the stand-up ends within 20 s: at least one whole gait cycle of 9 s is scored
    for run in v.as_array().unwrap() {
        assert!(!run["each"].as_array().unwrap().is_empty(), "{run}");
    }
    assert!(out.join("obstacles.png").is_file());
    assert!(out.join("obstacles-first-stone.png").is_file());
    assert_eq!(mcaps(&out), 0);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn drive_force_computes_its_grid() {
    let out = out_dir("drive-force");
    experiment("drive-force", &out, &[]);
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("drive-force.json")).unwrap()).unwrap();
    // a tripod's share of the weight at the foot; most of the 31 x 29 grid within reach
    assert!((v["foot_force_n"].as_f64().unwrap() - 3550.0 * 9.81 / 3.0).abs() < 50.0);
    assert!(v["grid"].as_array().unwrap().len() > 500, "{}", v["trends"]);
    assert!(csv_rows(&out.join("drive-force.csv")) > 500);
    assert!(out.join("drive-force.png").is_file());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn attitude_runs_in_one_process() {
    let out = out_dir("attitude");
    experiment("attitude", &out, &["--in-process", "--duration", "2"]);
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("attitude.json")).unwrap()).unwrap();
    // three terrains, each a 7 x 7 model grid and a 3 x 3 plant grid
    let t = v.as_array().unwrap();
    assert_eq!(t.len(), 3);
    for terrain in t {
        assert_eq!(terrain["model"].as_array().unwrap().len(), 49, "{terrain}");
        assert_eq!(terrain["plant"].as_array().unwrap().len(), 9, "{terrain}");
    }
    assert!(out.join("attitude.png").is_file());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn envelope_runs_in_one_process() {
    let out = out_dir("envelope");
    experiment("envelope", &out, &["--in-process", "--duration", "5"]);
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("envelope.json")).unwrap()).unwrap();
    // the two slopes, the boulder, and the trench the plant cannot model
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 4);
    assert!(rows.iter().all(|r| r["outcome"].is_string()), "{v}");
    assert_eq!(rows[3]["outcome"], "not modelled");
    let _ = std::fs::remove_dir_all(&out);
}

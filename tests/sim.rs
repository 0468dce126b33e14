//! `hexmesh sim`: the mesh's services stepped in one process. Its recording has the payloads
//! of the lockstep mesh's, bit for bit (host clock fields and log lines aside), and a launch
//! file it cannot stand in for is refused with exit code 2.

mod common;

use common::*;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

fn compare(a: &Path, b: &Path) -> (bool, String) {
    let out = Command::new("python3")
        .arg(repo().join("tests/check_mcap.py"))
        .arg("--compare")
        .arg(a)
        .arg(b)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).to_string(),
    )
}

/// The same run through the mesh (eleven processes) and in one process: equal recordings.
fn same_payloads(name: &str, file: &str, port: u16, terrain: Option<&str>, seconds: &str) {
    same_payloads_of(name, file, port, terrain, seconds, |t| t);
}

fn same_payloads_of(
    name: &str,
    file: &str,
    port: u16,
    terrain: Option<&str>,
    seconds: &str,
    edit: impl Fn(String) -> String,
) -> TestMesh {
    let _one = exclusive();
    let m = TestMesh::from_file(name, file, port, edit);
    let mut args = vec!["--clock", "lockstep", "--duration", seconds, "--seed", "7"];
    let terrain = terrain.map(|t| repo().join("terrain").join(t));
    let terrain_arg = terrain.as_ref().map(|t| t.display().to_string());
    if let Some(t) = &terrain_arg {
        args.extend(["--terrain", t.as_str()]);
    }
    let mesh_rec = m.dir.join("mesh.mcap");
    let rec_arg = mesh_rec.display().to_string();
    let mut mesh_args = args.clone();
    mesh_args.extend(["--record", rec_arg.as_str()]);
    let t0 = Instant::now();
    assert_eq!(m.run(&mesh_args).status.code(), Some(0));
    let mesh_wall = t0.elapsed().as_secs_f64();

    let sim_rec = m.dir.join("sim.mcap");
    let sim_summary = m.dir.join("sim.json");
    let mut sim_args: Vec<String> = args[2..].iter().map(|s| s.to_string()).collect();
    sim_args.extend([
        "--record".into(),
        sim_rec.display().to_string(),
        "--summary-json".into(),
        sim_summary.display().to_string(),
    ]);
    let sim_args: Vec<&str> = sim_args.iter().map(|s| s.as_str()).collect();
    let t0 = Instant::now();
    assert_eq!(m.sim(&sim_args).status.code(), Some(0));
    let sim_wall = t0.elapsed().as_secs_f64();
    eprintln!("{name}: mesh {mesh_wall:.2} s, one process {sim_wall:.2} s (wall, with recording)");

    let (same, report) = compare(&mesh_rec, &sim_rec);
    assert!(same, "mesh and one process differ: {report}");
    // the mesh's summary and the one process's agree on what the robot did
    let (a, b) = (
        m.summary(),
        serde_json::from_slice::<serde_json::Value>(&std::fs::read(&sim_summary).unwrap()).unwrap(),
    );
    for k in [
        "cycles",
        "distance_m",
        "max_tilt_deg",
        "min_clearance_m",
        "force_rms",
        "held_leg_cycles",
    ] {
        assert_eq!(a[k], b[k], "{k}");
    }
    assert_eq!(a["plant"]["energy_j"], b["plant"]["energy_j"]);
    assert_eq!(
        b["steady_allocations"]["sensor-io"][1], 0,
        "the one-process loop allocates nothing"
    );
    m
}

#[test]
fn one_process_walk_equals_the_lockstep_mesh() {
    // obstacles seen and avoided, the stand-up and the walk
    same_payloads(
        "sim-walk",
        "launch.toml",
        42640,
        Some("obstacle-course.toml"),
        "8",
    );
}

/// At 2 kHz (`mesh.cycle_us = 500`) every process steps by the file's cycle as the libraries
/// do in one process: the recordings are equal, and the robot's clock advances 0.5 ms a cycle.
#[test]
fn at_2_khz_the_one_process_walk_equals_the_lockstep_mesh() {
    let m = same_payloads_of("sim-2khz", "launch.toml", 42760, None, "4", |t| {
        set(
            t,
            &[("mesh.cycle_us", "500"), ("sensor_io.deadline_us", "400")],
        )
    });
    let s = m.summary();
    assert_eq!(s["cycles"], 8000, "4 s at 2 kHz");
    let out = Command::new("python3")
        .arg("-c")
        .arg(
            "import sys; sys.path.insert(0, sys.argv[2])\n\
             from mcap.reader import make_reader\n\
             from mcap_decode import Decoder\n\
             dec = Decoder()\n\
             t = [dec(s, c, m)['header']['robot_time_ns'] for s, c, m in make_reader(open(sys.argv[1], 'rb')).iter_messages(topics=['/hexmesh/robot/state'])]\n\
             print(len(t), sorted(set(b - a for a, b in zip(t, t[1:]))))",
        )
        .arg(m.dir.join("mesh.mcap"))
        .arg(repo().join("tests"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(text.trim(), "8001 [500000]", "states and their spacing");
}

#[test]
fn one_process_rig_equals_the_lockstep_mesh() {
    same_payloads("sim-rig", "launch-single-leg.toml", 42650, None, "5");
}

#[test]
fn one_process_runs_are_reproducible() {
    let m = TestMesh::new("sim-repro", 42660, |t| t);
    let recs: Vec<_> = ["a", "b"]
        .iter()
        .map(|tag| {
            let p = m.dir.join(format!("{tag}.mcap"));
            let out = m.sim(&[
                "--duration",
                "3",
                "--seed",
                "11",
                "--record",
                p.to_str().unwrap(),
            ]);
            assert_eq!(out.status.code(), Some(0));
            p
        })
        .collect();
    let (same, report) = compare(&recs[0], &recs[1]);
    assert!(same, "{report}");
    let c = check_mcap(&recs[0]);
    assert_eq!(c["ok"], true, "{c}");
    // another seed is another run
    let p = m.dir.join("c.mcap");
    m.sim(&[
        "--duration",
        "3",
        "--seed",
        "12",
        "--record",
        p.to_str().unwrap(),
    ]);
    assert!(
        !compare(&recs[0], &p).0,
        "seed 12 recorded the same as seed 11"
    );
}

#[test]
fn launch_files_it_cannot_stand_in_for_are_refused() {
    type Edit = fn(String) -> String;
    let cases: [(&str, &str, Edit, &str); 3] = [
        ("sim-can", "launch-can.toml", |t| t, "CAN"),
        (
            "sim-endless",
            "launch.toml",
            |t| set(t, &[("mesh.duration_s", "0.0")]),
            "finite duration",
        ),
        ("sim-robot", "launch-robot.toml", |t| t, "[plant]"),
    ];
    for (i, (name, file, edit, says)) in cases.into_iter().enumerate() {
        let m = TestMesh::from_file(name, file, 42670 + 2 * i as u16, edit);
        let out = m.sim(&[]);
        assert_eq!(out.status.code(), Some(2), "{name}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{name}: {err}");
    }
}

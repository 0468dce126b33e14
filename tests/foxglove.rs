//! Recordings open in the real Foxglove app (the open-source Studio 1.48 bundle, headless, by
//! `../shared/tools/foxglove-app/foxglove-app-check`): no problem in its Problems panel and
//! every channel of the file in its topic list, for a lockstep and a realtime run with the
//! shipped layout. Skipped, saying so, where the tool is not installed beside the repository.

mod common;

use common::*;
use std::path::PathBuf;
use std::process::Command;

fn app_check() -> Option<PathBuf> {
    let p = std::env::var_os("HEXMESH_FOXGLOVE_APP_CHECK")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/tools/foxglove-app/foxglove-app-check"));
    p.is_file().then_some(p)
}

fn opens_in_the_app(clock: &str, port: u16) {
    let Some(check) = app_check() else {
        eprintln!("SKIPPED: no foxglove-app-check (set HEXMESH_FOXGLOVE_APP_CHECK)");
        return;
    };
    let _one = exclusive();
    let m = TestMesh::new(&format!("foxglove-{clock}"), port, |t| t);
    assert!(m
        .run(&["--clock", clock, "--duration", "4"])
        .status
        .success());
    let rec = recording(&m.summary());
    let channels = check_mcap(&rec)["topics"].as_object().unwrap().len();
    let out = m.dir.join("app");
    let o = Command::new(&check)
        .arg(&rec)
        .arg("--layout")
        .arg(repo().join("docs/foxglove-layout.json"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let last = stdout.lines().last().unwrap_or("");
    eprintln!("{last}");
    if o.status.code() == Some(3) {
        eprintln!(
            "SKIPPED: the app harness could not run here: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        return;
    }
    let problems = std::fs::read_to_string(out.join("problems.txt")).unwrap_or_default();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{clock}: the app reports:\n{problems}\n{last}"
    );
    let listed = std::fs::read_to_string(out.join("topics.txt")).unwrap();
    assert_eq!(
        listed.lines().count(),
        channels,
        "{clock}: every channel listed:\n{listed}"
    );
    if clock == "lockstep" {
        // robot time on the timeline: the 1 kHz topics read 1000 Hz
        let state = listed
            .lines()
            .find(|l| l.starts_with("/hexmesh/robot/state\t"))
            .unwrap();
        let hz: f64 = state
            .split('\t')
            .nth(3)
            .unwrap()
            .trim_end_matches(" Hz")
            .parse()
            .unwrap();
        assert!((hz - 1000.0).abs() < 5.0, "{state}");
    }
}

#[test]
fn a_lockstep_recording_opens_in_the_foxglove_app() {
    opens_in_the_app("lockstep", 42620);
}

#[test]
fn a_realtime_recording_opens_in_the_foxglove_app() {
    opens_in_the_app("realtime", 42630);
}

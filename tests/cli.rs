//! Every number on the command line is checked as the launch file's are: `inf`, `nan`, `1e300`,
//! a negative and (where it means nothing) zero are refused with exit code 2 naming the flag,
//! before anything starts.

mod common;

use common::*;
use std::process::Command;

#[test]
fn bad_command_line_numbers_exit_2_naming_the_flag() {
    let cases: &[(&[&str], &str, &[&str])] = &[
        (&["launch"], "--duration", &["inf", "nan", "1e300", "-1"]),
        (&["sim"], "--duration", &["inf", "nan", "1e300", "-1", "0"]),
        (
            &["bench"],
            "--duration",
            &["inf", "nan", "1e300", "-1", "0"],
        ),
        (
            &["experiment", "rig"],
            "--duration",
            &["inf", "nan", "-1", "0"],
        ),
        (
            &["record"],
            "--duration",
            &["inf", "nan", "1e300", "-1", "0"],
        ),
        (&["record"], "--rotate-s", &["inf", "nan", "-1"]),
        (&["record"], "--rotate-mb", &["nan", "-1"]),
        (&["record"], "--quiet-s", &["nan", "-1"]),
        (&["doctor"], "--seconds", &["inf", "nan", "-1", "0"]),
        (&["view"], "--rate-hz", &["inf", "nan", "-1", "0", "1e300"]),
        (&["view"], "--duration", &["nan", "0"]),
        (&["posture-train"], "--step", &["0", "nan", "-2", "inf"]),
        (&["posture-train"], "--pitch-range", &["nan", "-1", "1e300"]),
    ];
    for (cmd, flag, values) in cases {
        for v in *values {
            let out = Command::new(hexmesh())
                .args(*cmd)
                .arg(format!("{flag}={v}"))
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(
                out.status.code(),
                Some(2),
                "hexmesh {} {flag}={v}: {err}",
                cmd.join(" ")
            );
            assert!(
                err.contains(flag),
                "hexmesh {} {flag}={v}: {err}",
                cmd.join(" ")
            );
        }
    }
}

/// `hexmesh doctor` measures, judges and says so: its exit code is its verdict (0 fits, 1 does
/// not), every item is listed, a launch file that is not valid exits 2.
#[test]
fn the_doctor_gives_a_verdict_its_exit_code_agrees_with() {
    let json = std::env::temp_dir().join(format!("hexmesh-doctor-{}.json", std::process::id()));
    let out = Command::new(hexmesh())
        .current_dir(repo())
        .args(["doctor", "--seconds", "0.3", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("{text}");
    let fits = text.contains("verdict: fits, with");
    assert!(fits || text.contains("verdict: does not fit"), "{text}");
    assert_eq!(out.status.code(), Some(if fits { 0 } else { 1 }));
    for name in [
        "timer wake-ups",
        "preemption",
        "cpuidle",
        "clocksource",
        "/dev/shm",
        "swap",
    ] {
        assert!(text.contains(&format!("] {name}: ")), "{name}: {text}");
    }
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["verdict"]["fits"], fits);
    assert!(v["timing"]["plain"][0]["samples"].as_u64().unwrap() >= 300);
    let bad = std::env::temp_dir().join(format!("hexmesh-doctor-{}.toml", std::process::id()));
    std::fs::write(&bad, "[mesh]\ncycle_us = nan\n").unwrap();
    let out = Command::new(hexmesh())
        .arg("doctor")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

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

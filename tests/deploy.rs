//! The shipped service unit (deploy/systemd/hexmesh.service) as systemd reads it:
//! `systemd-analyze verify` on a copy whose paths point at the built binaries and the
//! repository's launch files. Any warning fails (systemd only warns about a bad value).
//! Skipped, saying so, where systemd-analyze is not installed.

mod common;

use common::*;
use std::process::Command;

#[test]
fn the_service_unit_verifies() {
    if Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_err()
    {
        eprintln!("SKIPPED: no systemd-analyze here");
        return;
    }
    let unit = std::fs::read_to_string(repo().join("deploy/systemd/hexmesh.service")).unwrap();
    let dir = std::env::temp_dir().join(format!("hexmesh-unit-{}", std::process::id()));
    let bin = dir.join("opt/hexmesh/bin");
    std::fs::create_dir_all(&bin).unwrap();
    let link = bin.join("hexmesh");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(hexmesh(), &link).unwrap();
    let copy = unit
        .replace(
            "/opt/hexmesh",
            &dir.join("opt/hexmesh").display().to_string(),
        )
        .replace("/etc/hexmesh", &repo().display().to_string());
    assert_ne!(copy, unit, "the unit names /opt/hexmesh and /etc/hexmesh");
    let file = dir.join("hexmesh.service");
    std::fs::write(&file, copy).unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&file)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && err.trim().is_empty(), "{err}");
    // and a unit it would refuse is refused: the check can fail
    let bad = dir.join("bad.service");
    std::fs::write(
        &bad,
        std::fs::read_to_string(&file)
            .unwrap()
            .replace("Restart=on-failure", "Restart=sometimes"),
    )
    .unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("sometimes"));
}

//! Placement: `mesh.cpus` and `[[process]] cpus` / `pin_instances` become each process's CPU
//! affinity before it runs (read back from /proc/PID/status), and a CPU the machine does not
//! offer, a CPU listed twice or a pin without a list is refused with exit code 2.

mod common;

use common::*;
use std::time::Duration;

fn allowed_list(pid: i32) -> Vec<usize> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = s
        .lines()
        .find(|l| l.starts_with("Cpus_allowed_list:"))
        .unwrap();
    let mut out = Vec::new();
    for part in line.split(':').nth(1).unwrap().trim().split(',') {
        match part.split_once('-') {
            Some((a, b)) => out.extend(a.parse::<usize>().unwrap()..=b.parse().unwrap()),
            None => out.push(part.parse().unwrap()),
        }
    }
    out
}

/// The launch text without its placement (`cpus` and `pin_instances` lines).
fn unplaced(text: &str) -> String {
    text.lines()
        .filter(|l| !l.starts_with("cpus = ") && !l.starts_with("pin_instances = "))
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

fn machine_cpus() -> Vec<usize> {
    allowed_list(std::process::id() as i32)
}

/// Puts `cpus = LIST` (and `pin_instances`) into the `[[process]]` table named `name`.
fn place(text: &str, name: &str, line: &str) -> String {
    let edits: Vec<(&str, &str)> = line
        .lines()
        .map(|l| l.split_once(" = ").expect("KEY = VALUE"))
        .collect();
    set_process(text.to_string(), name, &edits)
}

#[test]
fn every_process_runs_where_the_launch_file_places_it() {
    let _one = exclusive();
    let cpus = machine_cpus();
    let (first, last) = (cpus[0], *cpus.last().unwrap());
    let m = TestMesh::new("placement", 42690, |t| {
        let t = set(unplaced(&t), &[("mesh.cpus", &format!("[{first}]"))]);
        let t = place(&t, "plant", &format!("cpus = [{last}]"));
        place(
            &t,
            "leg-ctrl",
            &format!("cpus = [{first}, {last}]\npin_instances = true"),
        )
    });
    let mut child = m.spawn(&["--clock", "lockstep", "--duration", "0", "--no-record"]);
    // a failed assertion must not leave an endless mesh behind
    struct Stop(i32);
    impl Drop for Stop {
        fn drop(&mut self) {
            unsafe { libc::kill(self.0, libc::SIGINT) };
        }
    }
    let _stop = Stop(child.id() as i32);
    // launcher, estimator, planner, six leg workers, sensor-io, the plant
    let nodes = m.wait_mesh(Mesh::NoRecorder);
    for (name, pid, _) in &nodes {
        let got = allowed_list(*pid);
        let want = match name.as_str() {
            n if n.contains("launcher") => continue,
            n if n.starts_with("leg-ctrl-") => {
                let leg: usize = n["leg-ctrl-".len()..].parse().unwrap();
                vec![[first, last][leg % 2]]
            }
            "hexsim" => vec![last],
            _ => vec![first],
        };
        assert_eq!(got, want, "{name} (pid {pid})");
    }
    assert!(nodes.iter().any(|n| n.0 == "hexsim"), "the plant runs");
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    assert!(wait_exit(&mut child, Duration::from_secs(20)).is_some());
}

#[test]
fn placements_the_machine_cannot_take_are_refused() {
    let none = machine_cpus().last().unwrap() + 1;
    type Edit = Box<dyn Fn(String) -> String>;
    let cases: Vec<(&str, Edit, String)> = vec![
        (
            "cpus-absent",
            Box::new(move |t| place(&t, "planner", &format!("cpus = [{none}]"))),
            format!("cpu {none} is not available here"),
        ),
        (
            "cpus-twice",
            Box::new(|t| place(&t, "planner", "cpus = [0, 0]")),
            "cpu 0 listed twice".into(),
        ),
        (
            "cpus-huge",
            Box::new(|t| set(t, &[("mesh.cpus", "[4096]")])),
            "mesh.cpus".into(),
        ),
        (
            "pin-no-list",
            Box::new(|t| place(&t, "leg-ctrl", "pin_instances = true")),
            "needs a CPU list".into(),
        ),
    ];
    for (i, (name, edit, says)) in cases.into_iter().enumerate() {
        // the shipped placement taken out first
        let m = TestMesh::new(name, 42700 + 2 * i as u16, |t| edit(unplaced(&t)));
        let out = m.run(&["--check"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(&says), "{name}: {err}");
    }
}

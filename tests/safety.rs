//! The safety path under faults (realtime): a stalled or killed leg worker must not stretch the
//! cycle. The command frame of every cycle leaves at the gather deadline, the other legs stay
//! controlled, the absent leg is held at its last safe command and counted. A stopped planner
//! does not hold up the estimator, which takes each leg's contact from its force alone once
//! the plan is old.

mod common;

use common::*;
use std::time::{Duration, Instant};

use hexmesh_mesh::now_ns as mono_ns;

/// `check_mcap.py --window`: plant cycles, held rise per leg, clearance and tilt over [t0, t1].
fn window(rec: &std::path::Path, t0: u64, t1: u64) -> serde_json::Value {
    let out = std::process::Command::new("python3")
        .arg(repo().join("tests/check_mcap.py"))
        .arg("--window")
        .arg(rec)
        .arg(t0.to_string())
        .arg(t1.to_string())
        .output()
        .unwrap();
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|_| panic!("window report: {}", String::from_utf8_lossy(&out.stderr)))
}

fn pid_of(m: &TestMesh, name: &str) -> i32 {
    m.nodes()
        .iter()
        .find(|n| n.0 == name && n.2 == "alive")
        .unwrap_or_else(|| panic!("{name} runs"))
        .1
}

/// Stops the mesh's process `name` for `ms` (SIGSTOP, then SIGCONT): the window, monotonic ns.
fn stop_for(m: &TestMesh, name: &str, ms: u64) -> (u64, u64) {
    let victim = pid_of(m, name);
    let t0 = mono_ns();
    // SAFETY: signals to a process of our own test mesh.
    unsafe { libc::kill(victim, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(ms));
    let t1 = mono_ns();
    unsafe { libc::kill(victim, libc::SIGCONT) };
    (t0, t1)
}

/// Asserts the plant kept its cycle over a fault window; its plant cycles.
fn assert_plant_kept(w: &serde_json::Value, what: &str) -> f64 {
    let ms = w["wall_ms"].as_f64().unwrap();
    let cycles = w["plant_cycles"].as_u64().unwrap() as f64;
    // 1 kHz: one cycle per ms; 5 of 300 may go to scheduling noise (the bound), and
    // 3 more to the window's edges and a replacement process starting on two cores
    assert!(
        cycles >= ms * (295.0 / 300.0) - 3.0,
        "{what}: the plant advanced {cycles} cycles in {ms:.1} ms: {w}"
    );
    cycles
}

/// Asserts the cycle kept going over a fault window (`assert_plant_kept`), `leg` held nearly
/// every cycle, the others not.
fn assert_cycle_kept(w: &serde_json::Value, leg: usize, what: &str) {
    let cycles = assert_plant_kept(w, what);
    let rise: Vec<u64> = w["held_rise"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    // held counters from sensor-io's statistics inside the window (a cycle under way when
    // the fault came may still carry the leg's command)
    let io_cycles = w["io_cycles"].as_u64().unwrap() as f64;
    assert!(
        rise[leg] as f64 >= 0.9 * io_cycles - 2.0,
        "{what}: leg {leg} held {} of {io_cycles} cycles: {w}",
        rise[leg]
    );
    for (l, r) in rise.iter().enumerate().filter(|(l, _)| *l != leg) {
        assert!(
            (*r as f64) <= 0.05 * io_cycles + 3.0,
            "{what}: leg {l} held {r} of {cycles} cycles (it must stay controlled): {w}"
        );
    }
    assert!(
        w["min_clearance_m"].as_f64().unwrap() > 0.1 && w["max_tilt_deg"].as_f64().unwrap() < 5.0,
        "{what}: the robot must keep standing: {w}"
    );
}

#[test]
fn stalled_or_killed_leg_worker_does_not_stretch_the_cycle() {
    let _one = exclusive();
    realtime_retry(|| {
        // the shipped priorities: the deadline is a realtime promise of launch.toml
        let m = TestMesh::with_priorities("stall", 41700, |t| t);
        let mut child = m.spawn(&["--clock", "realtime", "--duration", "14"]);
        m.wait_mesh(Mesh::Full);
        // mid-walk: walking starts 6.5 s after the start
        std::thread::sleep(Duration::from_secs(7));
        let (t0, t1) = stop_for(&m, "leg-ctrl-2", 300);
        std::thread::sleep(Duration::from_secs(2));
        // a killed worker, until its replacement is up
        let victim = pid_of(&m, "leg-ctrl-4");
        let t2 = mono_ns();
        unsafe { libc::kill(victim, libc::SIGKILL) };
        let start = Instant::now();
        let t3 = loop {
            if m.nodes()
                .iter()
                .any(|n| n.0 == "leg-ctrl-4" && n.2 == "alive" && n.1 != victim)
            {
                break mono_ns();
            }
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "leg-ctrl-4 restarted"
            );
            std::thread::sleep(Duration::from_millis(5));
        };
        let status = wait_exit(&mut child, Duration::from_secs(120)).expect("run ends");
        assert_eq!(status.code(), Some(0));
        let s = m.summary();
        let rec = recording(&s);
        let stall = window(&rec, t0, t1);
        eprintln!("SIGSTOP of leg-ctrl-2: {stall}");
        assert_cycle_kept(&stall, 2, "leg-ctrl-2 stopped");
        // the deadline counts from the state frame's arrival in the kernel: the command frame
        // leaves within 100 us of it even while the recorder runs and a worker is stopped, or
        // (a busy host whose timer wakes later) within the gather's own wake-up lateness past
        // its deadline in the same run and 50 us; a deadline counted from when sensor-io read
        // the frame adds the read's delay to both
        let launch = hexmesh_config::Launch::load(&m.launch).unwrap();
        let deadline_us = launch.file.sensor_io.deadline_us as f64;
        let p99 = stall["collect_us"]["p99"].as_f64().unwrap();
        let timer_p99 = s["gather_late_us"]["p99_us"].as_f64().unwrap();
        let bound = deadline_us + 100f64.max(timer_p99 + 50.0);
        assert!(
            p99 <= bound,
            "arrival to command p99 {p99} us against {bound} (deadline {deadline_us} us, the \
             gather's wake-up lateness p99 {timer_p99} us): {stall}"
        );
        let kill = window(&rec, t2, t3);
        eprintln!("kill -9 of leg-ctrl-4 until its replacement: {kill}");
        assert_cycle_kept(&kill, 4, "leg-ctrl-4 restarting");
        // the summary tells each outage in cycles and in wall time
        let outages = s["outages"].as_array().expect("outages in the summary");
        let o = outages
            .iter()
            .filter(|o| o["leg"] == 2)
            .max_by_key(|o| o["cycles"].as_u64())
            .expect("an outage of leg 2");
        let (cycles, ms) = (
            o["cycles"].as_f64().unwrap(),
            o["wall_ms"].as_f64().unwrap(),
        );
        eprintln!("leg 2's outage: {o}");
        assert!(cycles >= 290.0, "{o}");
        assert!(
            (ms - cycles).abs() <= 0.05 * cycles + 2.0,
            "cycles of 1 ms: {o}"
        );
        assert!(outages.iter().any(|o| o["leg"] == 4), "{s}");
        let late = &s["gather_late_us"];
        eprintln!("gather deadline: {late}");
        assert!(late["count"].as_u64().unwrap() >= 290, "{late}");
        assert_eq!(s["cycles"], 14000);
        assert_eq!(s["stood_up"], true);
    });
}

#[test]
fn a_stopped_planner_does_not_hold_up_the_estimator() {
    let _one = exclusive();
    realtime_retry(|| {
        let m = TestMesh::with_priorities("planstop", 41720, |t| t);
        let mut child = m.spawn(&["--clock", "realtime", "--duration", "10"]);
        m.wait_mesh(Mesh::Full);
        // mid-walk: walking starts 6.5 s after the start
        std::thread::sleep(Duration::from_secs(7));
        let (t0, t1) = stop_for(&m, "planner", 300);
        let status = wait_exit(&mut child, Duration::from_secs(120)).expect("run ends");
        assert_eq!(status.code(), Some(0));
        let s = m.summary();
        let w = window(&recording(&s), t0, t1);
        eprintln!("SIGSTOP of the planner: {w}");
        // the estimator never waits for setpoints in realtime: one estimate per plant cycle
        let cycles = assert_plant_kept(&w, "planner stopped");
        let estimates = w["estimates"].as_u64().unwrap() as f64;
        assert!(estimates >= cycles - 3.0, "estimates kept coming: {w}");
        // the robot stands on its support feet meanwhile, and the estimator sees them
        assert_eq!(w["estimates_without_margin"], 0, "{w}");
        assert!(w["min_contact_feet"].as_u64().unwrap() >= 3, "{w}");
        assert!(
            w["min_clearance_m"].as_f64().unwrap() > safety_zone(),
            "the robot keeps standing: {w}"
        );
        assert_eq!(s["stood_up"], true);
    });
}

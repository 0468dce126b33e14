//! End-to-end: the whole mesh as real processes, real iceoryx2 shared memory, real UDP on
//! loopback and a real MCAP file read back by the Python `mcap` package. Lockstep unless the
//! test is about the wall clock.

mod common;

use common::*;
use std::time::{Duration, Instant};

const MESH_TOPICS: usize = 15;

#[test]
fn lockstep_walk_is_complete_and_reproducible() {
    let _one = exclusive();
    let runs: Vec<_> = ["a", "b"]
        .iter()
        .enumerate()
        .map(|(i, tag)| {
            let m = TestMesh::new(&format!("repro-{tag}"), 41100 + 10 * i as u16, |t| t);
            let t0 = Instant::now();
            let out = m.run(&["--clock", "lockstep", "--duration", "12", "--seed", "7"]);
            let wall = t0.elapsed().as_secs_f64();
            assert_eq!(out.status.code(), Some(0));
            let s = m.summary();
            eprintln!(
                "lockstep 12 s robot time took {wall:.1} s wall ({:.1}x real time)",
                12.0 / wall
            );
            assert_eq!(s["cycles"], 12000);
            assert_eq!(s["deadline_misses"], 0, "lockstep misses no cycle");
            assert_eq!(s["held_leg_cycles"], 0);
            assert_no_timed_out_wait(&s);
            assert_eq!(s["stood_up"], true);
            // it stands up and settles for the first 9 s or so, then walks
            assert!(
                s["distance_m"].as_f64().unwrap() > 0.3,
                "the robot walks forward: {s}"
            );
            assert!(
                s["min_clearance_m"].as_f64().unwrap() > safety_zone(),
                "the torso stays above the posture's safety zone: {s}"
            );
            assert_eq!(s["recorder_gaps"], 0);
            // sensor-io, the six leg workers and the estimator allocate nothing per cycle
            let steady = s["steady_allocations"].as_object().unwrap();
            assert_eq!(steady.len(), 8, "{steady:?}");
            for (name, v) in steady {
                assert!(
                    v[0].as_u64().unwrap() > 11_000,
                    "{name} counted its cycles: {v}"
                );
                assert_eq!(v[1], 0, "{name} allocated in its loop");
            }
            let rec = recording(&s);
            let report = check_mcap(&rec);
            let topics = report["topics"].as_object().unwrap();
            assert!(topics.len() > MESH_TOPICS);
            for (topic, n) in topics {
                if topic == "/hexmesh/robot/obstacles" {
                    assert_eq!(n.as_u64(), Some(120), "the vision module's 10 Hz");
                } else if topic == "/tf" || topic == "/scene" {
                    assert_eq!(n.as_u64(), Some(601), "the 3D view's 50 Hz: {topic}");
                } else if topic == "/log" {
                    assert!(n.as_u64().unwrap() >= 10, "every process says it runs");
                } else if topic == "/robot_description" {
                    assert_eq!(n.as_u64(), Some(1), "the URDF, once per file");
                } else if topic != "/hexmesh/recorder/stats" {
                    // the state frame of cycle 0 and one per cycle after it
                    assert_eq!(n.as_u64(), Some(12001), "{topic}");
                }
            }
            assert_eq!(report["compression"][0], "zstd");
            assert!(report["metadata"]["hexmesh.run"]
                .as_array()
                .unwrap()
                .iter()
                .any(|k| k == "launch"));
            (m, rec)
        })
        .collect();
    let out = std::process::Command::new("python3")
        .arg(repo().join("tests/check_mcap.py"))
        .arg("--compare")
        .arg(&runs[0].1)
        .arg(&runs[1].1)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "same seed, different payloads: {}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn sigint_stops_every_process_and_leaves_no_shared_memory() {
    let _one = exclusive();
    let m = TestMesh::new("sigint", 41200, |t| t);
    let mut child = m.spawn(&["--clock", "lockstep", "--duration", "0"]);
    let nodes = m.wait_mesh(Mesh::Full);
    let legs: Vec<i32> = nodes
        .iter()
        .filter(|n| n.0.starts_with("leg-ctrl-"))
        .map(|n| n.1)
        .collect();
    let mut distinct = legs.clone();
    distinct.sort();
    distinct.dedup();
    assert_eq!(
        distinct.len(),
        6,
        "six leg workers, six processes: {nodes:?}"
    );
    std::thread::sleep(Duration::from_secs(2));
    assert!(m.shm_files().len() > 10, "the mesh lives in shared memory");
    let t0 = Instant::now();
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let status = wait_exit(&mut child, Duration::from_secs(10)).expect("launcher exits");
    let took = t0.elapsed();
    assert_eq!(status.code(), Some(0));
    assert!(took < Duration::from_secs(3), "stopped in {took:?}");
    for (name, pid, _) in &nodes {
        assert!(!alive(*pid), "{name} ({pid}) still running");
    }
    assert_eq!(m.shm_files(), Vec::<String>::new());
    let s = m.summary();
    assert_eq!(s["reason"], "interrupted");
    check_mcap(&recording(&s));
}

/// A lagging estimator, stopped for 30 ms twenty times, falls four states behind the plant.
/// It then estimated them in one batch and told the planner only at the batch's end, while the
/// batch's last state waited for setpoints that the planner could only make from the first
/// estimate: the planner's wait ran its 1 s to the end, twenty times. Every estimate is now
/// told at once: no wait of the mesh runs to its limit.
#[test]
fn a_lagging_estimator_stalls_no_lockstep_wait() {
    let _one = exclusive();
    let m = TestMesh::new("lag-est", 41810, |t| t);
    let t0 = Instant::now();
    let mut child = m.spawn(&["--clock", "lockstep", "--duration", "8", "--no-record"]);
    let nodes = m.wait_mesh(Mesh::NoRecorder);
    let est = nodes
        .iter()
        .find(|n| n.0 == "estimator")
        .expect("estimator")
        .1;
    std::thread::sleep(Duration::from_millis(500));
    for _ in 0..20 {
        // SAFETY: signals to a process of our own test mesh.
        unsafe { libc::kill(est, libc::SIGSTOP) };
        std::thread::sleep(Duration::from_millis(30));
        unsafe { libc::kill(est, libc::SIGCONT) };
        std::thread::sleep(Duration::from_millis(70));
    }
    let status = wait_exit(&mut child, Duration::from_secs(120)).expect("run ends");
    assert_eq!(status.code(), Some(0));
    let s = m.summary();
    eprintln!(
        "8 s lockstep with 20 estimator stops: {:.1} s wall, waits {}",
        t0.elapsed().as_secs_f64(),
        s["waits"]
    );
    assert_eq!(s["cycles"], 8000);
    assert_eq!(s["deadline_misses"], 0);
    assert_no_timed_out_wait(&s);
}

/// Every lockstep input wait ended on its input, none on its limit, and every process of the
/// mesh reported its waits.
fn assert_no_timed_out_wait(s: &serde_json::Value) {
    let waits = s["waits"].as_object().expect("waits in the summary");
    for p in [
        "sensor-io",
        "estimator",
        "planner",
        "leg-ctrl-0",
        "leg-ctrl-5",
    ] {
        assert!(
            waits.keys().any(|k| k.starts_with(&format!("{p} "))),
            "{p} reported its waits: {waits:?}"
        );
    }
    assert_eq!(s["wait_timeouts"], 0, "no lockstep wait ran out: {waits:?}");
    assert_eq!(s["lost_wakeups"], 0, "no wake-up lost: {waits:?}");
    assert_eq!(s["receive_errors"], 0, "no receive failed: {waits:?}");
    eprintln!(
        "idle waits that ran out just before their notification (a race, not a loss): {}",
        s["late_notifications"]
    );
}

#[test]
fn killed_leg_worker_is_restarted_and_held_meanwhile() {
    let _one = exclusive();
    let m = TestMesh::new("kill-leg", 41300, |t| t);
    // realtime: the leg's 0.8 ms deadline passes many times while its replacement starts
    let mut child = m.spawn(&["--clock", "realtime", "--duration", "12"]);
    let before = m.wait_mesh(Mesh::Full);
    std::thread::sleep(Duration::from_secs(1));
    let victim = before
        .iter()
        .find(|n| n.0 == "leg-ctrl-2")
        .expect("leg-ctrl-2 runs")
        .1;
    // SAFETY: killing a process of our own test mesh.
    unsafe { libc::kill(victim, libc::SIGKILL) };
    // wait for the replacement
    let t0 = Instant::now();
    let replaced = loop {
        let now = m.nodes();
        if let Some(n) = now
            .iter()
            .find(|n| n.0 == "leg-ctrl-2" && n.2 == "alive" && n.1 != victim)
        {
            break n.1;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "leg-ctrl-2 not restarted: {now:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_ne!(replaced, victim);
    for (name, pid, _) in before.iter().filter(|n| n.0 != "leg-ctrl-2") {
        assert!(alive(*pid), "{name} stopped while a leg worker was killed");
    }
    let status = wait_exit(&mut child, Duration::from_secs(120)).expect("run ends");
    assert_eq!(status.code(), Some(0));
    let s = m.summary();
    assert_eq!(s["restarts"]["leg-ctrl-2"], 1, "{s}");
    assert_eq!(s["total_restarts"], 1);
    // over the cycles leg 2 was gone, sensor-io held it at its last safe command, every cycle
    let rec = recording(&s);
    let out = std::process::Command::new("python3")
        .arg(repo().join("tests/check_mcap.py"))
        .arg("--leg-gap")
        .arg(&rec)
        .arg("2")
        .output()
        .unwrap();
    let gap: serde_json::Value = serde_json::from_slice(&out.stdout).expect("leg-gap report");
    let missing = gap["longest_gap"].as_u64().unwrap();
    assert!(missing >= 1, "leg 2 was gone for some cycles: {gap}");
    assert!(
        gap["held_rise"].as_u64().unwrap() >= missing,
        "held every cycle it was gone: {gap}"
    );
    eprintln!("leg 2 gone for {missing} cycles: {gap}");
    assert_eq!(s["cycles"], 12000);
    check_mcap(&rec);
}

#[test]
fn datagram_burst_is_counted_and_the_loop_keeps_its_cycle() {
    let _one = exclusive();
    use hexmesh_protocol::*;
    let m = TestMesh::new("burst", 41400, |t| t);
    let mut child = m.spawn(&["--clock", "lockstep", "--duration", "10", "--no-record"]);
    m.wait_mesh(Mesh::NoRecorder);
    std::thread::sleep(Duration::from_millis(500));
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let target = format!("127.0.0.1:{}", m.port + 1);
    let mut good = [0u8; STATE_FRAME_LEN];
    encode_state(
        &StateFrame {
            seq: 1 << 40,
            ..Default::default()
        },
        &mut good,
    );
    let mut nan = StateFrame {
        seq: 1 << 41,
        ..Default::default()
    };
    nan.legs[3].force[2] = f32::NAN;
    let mut nan_bytes = [0u8; STATE_FRAME_LEN];
    encode_state(&nan, &mut nan_bytes);
    let mut x: u64 = 0x2545_F491_4F6C_DD1D;
    let mut rng = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let mut sent = 0u64;
    for i in 0..700 {
        let mut b = good.to_vec();
        match i % 7 {
            0 => b = (0..(rng() % 300) as usize).map(|_| rng() as u8).collect(), // random
            1 => b.truncate((rng() % 30) as usize),                              // short
            2 => b.extend_from_slice(&[0; 40]),                                  // long
            3 => b[(28 + rng() % 140) as usize] ^= 0x40,                         // corrupt -> CRC
            4 => b[4] = 9,                                                       // version
            5 => b = nan_bytes.to_vec(),                                         // NaN, valid CRC
            _ => {} // a stranger's valid frame
        }
        sock.send_to(&b, &target).unwrap();
        sent += 1;
        std::thread::sleep(Duration::from_micros(300));
    }
    let status = wait_exit(&mut child, Duration::from_secs(120)).expect("run ends");
    assert_eq!(status.code(), Some(0));
    let s = m.summary();
    let r = &s["rejected_datagrams"];
    let total: u64 = r
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(total, sent, "every datagram counted once: {r}");
    for reason in ["short", "long", "crc", "version", "non_finite", "peer"] {
        assert!(r[reason].as_u64().unwrap() > 0, "{reason}: {r}");
    }
    assert_eq!(s["cycles"], 10000);
    assert_eq!(s["deadline_misses"], 0, "the loop kept its cycle");
    assert_eq!(s["held_leg_cycles"], 0);
}

#[test]
fn broken_launch_files_are_refused_with_line_and_key() {
    let _one = exclusive();
    type Edit = fn(String) -> String;
    let cases: [(&str, Edit, &str); 5] = [
        (
            "unknown-key",
            |t| edited(t, &[("seed = 1", "seed = 1\nsede = 2")]),
            "sede",
        ),
        (
            "wrong-type",
            |t| edited(t, &[("substeps = 5", "substeps = \"ten\"")]),
            "substeps",
        ),
        (
            "missing-binary",
            |t| {
                edited(
                    t,
                    &[("binary = \"planner\"", "binary = \"no-such-planner\"")],
                )
            },
            "process.binary",
        ),
        (
            "duplicate",
            |t| t + "\n[[process]]\nname = \"planner\"\nbinary = \"planner\"\n",
            "process.name",
        ),
        (
            "capacity",
            |t| edited(t, &[("max_subscribers = 12", "max_subscribers = 100000")]),
            "max_subscribers",
        ),
    ];
    for (i, (name, edit, key)) in cases.into_iter().enumerate() {
        let m = TestMesh::new(&format!("bad-{name}"), 41500 + 2 * i as u16, edit);
        let text = std::fs::read_to_string(&m.launch).unwrap();
        let out = m.run(&[]);
        assert_eq!(out.status.code(), Some(2), "{name}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(key), "{name}: {err}");
        // the message names the line the key is on
        let line = err
            .split(&format!("{}:", m.launch.display()))
            .nth(1)
            .and_then(|r| r.split(':').next())
            .and_then(|l| l.parse::<usize>().ok());
        let line = line.unwrap_or_else(|| panic!("{name}: no line in {err}"));
        let on_line = text.lines().nth(line - 1).unwrap_or("");
        let leaf = key.rsplit('.').next().unwrap();
        assert!(
            on_line.contains(leaf) || (name == "duplicate" && on_line.contains("planner")),
            "{name}: line {line} is `{on_line}`"
        );
        assert!(m.nodes().is_empty(), "{name}: nothing may start");
        assert!(!m.dir.join("rec").exists(), "{name}: no recording");
    }
}

#[test]
fn real_host_example_passes_check() {
    let _one = exclusive();
    let out = std::process::Command::new(hexmesh())
        .args(["launch", "--check"])
        .arg(repo().join("launch-robot.toml"))
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The main job as shipped: `launch.toml` in realtime (what `cargo run --release` runs).
#[test]
fn default_launch_walks_in_realtime() {
    let _one = exclusive();
    let dir = std::env::temp_dir().join(format!("hexmesh-e2e-default-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let summary = dir.join("summary.json");
    let rec = dir.join("default.mcap");
    let out = std::process::Command::new(hexmesh())
        .current_dir(repo())
        .args(["launch", "launch.toml", "--record"])
        .arg(&rec)
        .arg("--summary-json")
        .arg(&summary)
        .output()
        .unwrap();
    eprintln!("{}", String::from_utf8_lossy(&out.stdout));
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value = serde_json::from_slice(&std::fs::read(&summary).unwrap()).unwrap();
    assert_eq!(s["clock"], "realtime", "{s}");
    assert_eq!(s["cycles"], 30000, "{s}");
    assert_eq!(s["stood_up"], true, "{s}");
    assert_eq!(
        s["recorder_gaps"], 0,
        "every published sample recorded: {s}"
    );
    assert!(s["distance_m"].as_f64().unwrap() > 2.0, "walked: {s}");
    assert!(
        s["min_clearance_m"].as_f64().unwrap() > safety_zone(),
        "torso above the posture's safety zone: {s}"
    );
    let report = check_mcap(&rec);
    let cycles = s["cycles"].as_u64().unwrap();
    for (topic, n) in report["topics"].as_object().unwrap() {
        let n = n.as_u64().unwrap();
        if topic == "/hexmesh/robot/state" || topic == "/hexmesh/io/stats" {
            assert_eq!(n, cycles + 1, "{topic}: one per state frame");
        } else if topic == "/hexmesh/robot/obstacles" {
            // the vision module's 10 Hz
            assert!(
                n + 2 >= cycles / 100 && n <= cycles / 100 + 1,
                "{topic}: {n}"
            );
        } else if topic == "/tf" || topic == "/scene" {
            // the 3D view's 50 Hz of robot time
            assert!(
                n <= cycles / 20 + 1 && n + 20 >= cycles / 20,
                "{topic}: {n}"
            );
        } else if topic == "/robot_description" {
            assert_eq!(n, 1, "the URDF, once per file");
        } else if topic != "/hexmesh/recorder/stats" && topic != "/log" {
            // a worker that wakes late skips to the newest state; each skip is a held leg-cycle
            // (how many is a figure of the machine's load, for the benchmarks: here a worker
            // that stopped is caught)
            assert!(
                n <= cycles + 1 && n as f64 >= 0.8 * cycles as f64,
                "{topic}: {n} of {cycles}; {s}"
            );
        }
    }
}

/// The plant ends the run; if it dies instead, everything stops and the exit code says so.
#[test]
fn a_dead_plant_ends_the_run_as_a_failure() {
    let _one = exclusive();
    let m = TestMesh::new("dead-plant", 41600, |t| t);
    let mut child = m.spawn(&["--clock", "lockstep", "--duration", "0", "--no-record"]);
    let nodes = m.wait_mesh(Mesh::NoRecorder);
    let t0 = Instant::now();
    let plant: i32 = loop {
        let out = std::process::Command::new("pgrep")
            .args(["-P", &child.id().to_string(), "-x", "hexsim"])
            .output()
            .unwrap();
        if let Ok(pid) = String::from_utf8_lossy(&out.stdout).trim().parse() {
            break pid;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the plant never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: killing a process of our own test mesh.
    unsafe { libc::kill(plant, libc::SIGKILL) };
    let status = wait_exit(&mut child, Duration::from_secs(10)).expect("launcher exits");
    assert_eq!(status.code(), Some(1));
    let s = m.summary();
    assert_eq!(s["reason"], "run ended by a failed process");
    // what happened up to the end, from sensor-io's side: 500 ms of lockstep walking (how many
    // cycles that is depends on the machine's load: 75 were seen beside other tests)
    let cycles = s["cycles"].as_u64().unwrap();
    assert!(cycles > 10, "{s}");
    let robot_s = s["robot_s"].as_f64().unwrap();
    assert!((robot_s - cycles as f64 * 1e-3).abs() < 0.01, "{s}");
    for (name, pid, _) in &nodes {
        assert!(!alive(*pid), "{name} ({pid}) still running");
    }
    assert_eq!(m.shm_files(), Vec::<String>::new());
}

/// `--set KEY=VALUE` is checked as the file's own value is (a bad key, a value out of range or
/// not finite: exit 2 naming the override), and reaches every process of the mesh; with
/// `--log-format json` every log line of hexmesh and of its processes is a JSON object.
#[test]
fn set_overrides_are_checked_like_the_file_and_reach_every_process() {
    let _one = exclusive();
    let m = TestMesh::new("set", 41590, |t| t);
    for (set, names) in [
        ("planner.step_tme_s=2.5", "step_tme_s"),
        ("planner.step_time_s=nan", "step_time_s"),
        ("planner.step_time_s=1e300", "step_time_s"),
        ("mesh.cycle_us=-1", "cycle_us"),
        ("process.99.nice=1", "process.99.nice"),
        ("planner.step_time_s", "KEY=VALUE"),
    ] {
        let out = m.run(&["--clock", "lockstep", "--set", set]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "--set {set}: {err}");
        assert!(err.contains(names), "--set {set} is named: {err}");
        assert!(m.nodes().is_empty(), "--set {set}: nothing may start");
    }
    let out = m.run(&[
        "--clock",
        "lockstep",
        "--duration",
        "1",
        "--no-record",
        "--set",
        "leg_ctrl.method=af",
        "--set",
        "planner.step_time_s=2.5",
        "--log-format",
        "json",
    ]);
    assert_eq!(out.status.code(), Some(0));
    let err = String::from_utf8_lossy(&out.stderr);
    let logs: Vec<serde_json::Value> = err
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not a JSON line ({e}): {l}")))
        .collect();
    let workers: Vec<&serde_json::Value> = logs
        .iter()
        .filter(|l| l["fields"]["message"] == "leg worker running")
        .collect();
    assert_eq!(workers.len(), 6, "six leg workers logged: {err}");
    for w in workers {
        assert_eq!(
            w["fields"]["method"], "Af",
            "the override reached the worker: {w}"
        );
        assert!(w["level"].is_string() && w["timestamp"].is_string());
    }
}

//! The robot's legs on CAN: the whole mesh over SLCAN links (socat pty pairs), and an
//! independent CAN tool (Python cantools + python-can's slcan) between plant and sensor-io.

mod common;

use common::*;
use serde_json::Value;

fn counters(s: &Value) -> std::collections::BTreeMap<String, u64> {
    s["can_rejected"]
        .as_object()
        .expect("can_rejected in the summary")
        .iter()
        .map(|(k, v)| (k.clone(), v.as_u64().unwrap()))
        .collect()
}

/// All six legs' sensors and valves on three SLCAN buses: the walk completes in lockstep
/// with no missed cycle and no CAN problem, every cycle's frames taken in their cycle.
#[test]
fn the_mesh_walks_with_its_legs_on_can() {
    let _one = exclusive();
    let prefix = format!("/tmp/hexmesh-e2e-{}-can", std::process::id());
    let m = TestMesh::from_file("can-walk", "launch-can.toml", 42000, |t| {
        // the file's own dbc is made absolute with its other paths (common::for_test)
        rewrite_strings(t, "/tmp/hexmesh-can", &prefix)
    });
    let out = m.run(&["--duration", "12", "--no-record"]);
    assert_eq!(out.status.code(), Some(0));
    let s = m.summary();
    assert_eq!(s["clock"], "lockstep");
    assert_eq!(s["cycles"], 12000);
    assert_eq!(s["deadline_misses"], 0, "{s}");
    assert_eq!(s["held_leg_cycles"], 0, "{s}");
    assert_eq!(s["stood_up"], true);
    assert!(s["distance_m"].as_f64().unwrap() > 0.3, "{s}");
    // two sensor frames per leg per cycle, cycle 0 included
    assert_eq!(s["can_frames"], 12 * 12001, "{s}");
    assert!(counters(&s).values().all(|v| *v == 0), "{s}");
    let c = &s["plant"]["can"];
    assert_eq!(c["commands_taken"], 6 * 12000, "{c}");
    assert_eq!(c["missed_commands"], 0);
    assert_eq!(c["clamped"], 0);
    assert_eq!(
        s["steady_allocations"]["sensor-io"][1], 0,
        "sensor-io allocated"
    );
    for i in 0..3 {
        let p = format!("{prefix}{i}-host");
        assert!(
            !std::path::Path::new(&p).exists(),
            "socat removes its links: {p}"
        );
    }
}

/// LF and RF on one bus, with the independent tool in the middle: sensor-io decodes frames
/// cantools encoded, cantools decodes sensor-io's valve commands to what the leg workers
/// commanded, and injected faults are counted by reason while the loop keeps its cycle.
#[test]
fn an_independent_can_tool_agrees_and_faults_are_counted() {
    let _one = exclusive();
    let p = format!("/tmp/hexmesh-e2e-{}-bridge", std::process::id());
    let dbc = repo().join("robot.dbc");
    let script = repo().join("tests/can_bridge.py");
    let log = format!("{p}-log.json");
    let _ = std::fs::remove_file(&log);
    let section = format!(
        r#"[can]
dbc = "{dbc}"
[[can.bus]]
name = "can0"
host = "slcan:{p}-host"
robot = "slcan:{p}-robot"
legs = ["LF", "RF"]

[[process]]
name = "plant-line"
binary = "socat"
args = ["PTY,raw,echo=0,link={p}-robot", "PTY,raw,echo=0,link={p}-tool-r"]
ready_paths = ["{p}-robot", "{p}-tool-r"]

[[process]]
name = "host-line"
binary = "socat"
args = ["PTY,raw,echo=0,link={p}-tool-h", "PTY,raw,echo=0,link={p}-host"]
ready_paths = ["{p}-tool-h", "{p}-host"]

[[process]]
name = "can-tool"
binary = "python3"
args = ["{script}", "{dbc}", "{p}-tool-r", "{p}-tool-h", "{log}", "{p}-ready", "--silence", "LF", "3000", "3300"]
ready_paths = ["{p}-ready"]

"#,
        dbc = dbc.display(),
        script = script.display(),
    );
    // before the first [[process]]: the lines and the tool start before the plant and
    // sensor-io, which open their ends
    let m = TestMesh::new("can-bridge", 42010, |t| {
        edited(t, &[("[[process]]", &format!("{section}[[process]]"))])
    });
    let out = m.run(&["--clock", "lockstep", "--duration", "4"]);
    assert_eq!(out.status.code(), Some(0));
    let s = m.summary();
    assert_eq!(s["cycles"], 4000);
    assert_eq!(s["deadline_misses"], 0, "the loop keeps its cycle: {s}");
    let r = counters(&s);
    for (k, n) in [
        ("garbage", 1),
        ("unknown_id", 1),
        ("wrong_dlc", 1),
        ("out_of_range", 1),
        ("silent_node", 1),
        ("node_fault", 0),
        ("bus_off", 0),
    ] {
        assert_eq!(r[k], n, "{k}: {r:?}");
    }
    // LF silent for 300 cycles (and the cycle it comes back late), RF one out-of-range cycle
    let held: Vec<u64> = s["held_per_leg"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert!((300..=302).contains(&held[0]), "{held:?}");
    assert_eq!(&held[1..], &[0, 0, 1, 0, 0], "{held:?}");
    let tool: Value =
        serde_json::from_slice(&std::fs::read(&log).expect("the tool's log")).unwrap();
    assert_eq!(tool["dropped"], 600, "LF's two frames for 300 cycles");
    let rec = recording(&s);
    check_mcap(&rec);
    let out = std::process::Command::new("python3")
        .arg(repo().join("tests/can_check.py"))
        .arg(&log)
        .arg(&rec)
        .args(["LF", "RF"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{report}");
    for leg in ["LF", "RF"] {
        let e = &report["legs"][leg];
        let g = |k: &str| e[k].as_f64().unwrap();
        assert_eq!(e["counter_mismatches"], 0, "{e}");
        assert!(g("sensor_cycles") >= 3600.0, "{e}");
        assert!(
            g("max_err_x") <= 0.51e-5 + 1e-7,
            "cylinder to the DBC's 10 um: {e}"
        );
        assert!(g("max_err_f") <= 0.51, "force to the DBC's 1 N: {e}");
        assert!(g("command_cycles") >= 3000.0, "{e}");
        assert!(
            g("max_err_q") <= 0.51e-4 + 1e-6,
            "joint targets to the DBC's 1e-4 rad: {e}"
        );
    }
    let _ = std::fs::remove_file(&log);
}

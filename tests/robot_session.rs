//! The robot link as a session (docs/protocol.md, "Sessions"), against a robot controller that
//! is not the plant: `tests/robot_standin.py`, written from the protocol document alone. The
//! mesh runs `launch-robot.toml` on loopback, realtime, until stopped.

mod common;

use common::*;
use serde_json::Value;
use std::process::Command;

/// The launch file of a real robot, on loopback ports `port` (robot) and `port + 1` (host).
fn robot_mesh(name: &str, port: u16) -> TestMesh {
    TestMesh::from_file(name, "launch-robot.toml", port, |t| {
        robot_hosts(t, "127.0.0.1", "127.0.0.1")
    })
}

/// Runs the stand-in against a started mesh, stops the mesh, returns (stand-in report, summary).
fn session(m: &TestMesh, args: &[&str]) -> (Value, Value) {
    let mut child = m.spawn(&["--record", m.dir.join("run.mcap").to_str().unwrap()]);
    m.wait_mesh(Mesh::NoPlant);
    let out = Command::new("python3")
        .arg(repo().join("tests/robot_standin.py"))
        .args(["--bind", &format!("127.0.0.1:{}", m.port)])
        .args(["--host", &format!("127.0.0.1:{}", m.port + 1)])
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "stand-in: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("stand-in {args:?}: {report}");
    let status = interrupt(&mut child);
    assert_eq!(
        status.code(),
        Some(0),
        "an interrupted robot run ends cleanly"
    );
    let s = m.summary();
    eprintln!("robot link: {}", s["robot_link"]);
    (report, s)
}

fn n(v: &Value, path: &[&str]) -> u64 {
    path.iter()
        .fold(v, |v, k| &v[*k])
        .as_u64()
        .unwrap_or_else(|| panic!("{path:?} in {v}"))
}

/// Most frames are answered, on 2 cores with a Python robot: at least 90 % of `sent`.
fn mostly(answered: u64, sent: u64) -> bool {
    answered * 10 >= sent * 9
}

#[test]
fn a_robot_up_for_hours_starts_the_mesh_timeline_at_its_first_frame() {
    let _one = exclusive();
    realtime_retry(|| {
        let m = robot_mesh("robot-hours", 41800);
        let (r, s) = session(&m, &["--frames", "2500", "--start-seq", "3600000"]);
        assert!(mostly(n(&r, &["answered", "before"]), 2500), "{r}");
        assert_eq!(n(&s, &["robot_link", "sessions"]), 1);
        assert_eq!(n(&s, &["robot_link", "last_robot_seq"]), 3_602_499);
        // the summary of a run without a plant counts what was answered
        assert_eq!(
            n(&s, &["cycles"]),
            n(&s, &["robot_link", "frames_answered"])
        );
        assert!(n(&s, &["cycles"]) >= 2400, "{s}");
        // the recording: the mesh's cycles start at 0, the planner is standing up (no support phase)
        let out = Command::new("python3")
            .arg("-c")
            .arg(
                r#"
import json, sys
from mcap.reader import make_reader
from mcap_decode import Decoder
first, phases = None, set()
decode = Decoder()
with open(sys.argv[1], "rb") as f:
    for schema, ch, msg in make_reader(f).iter_messages(log_time_order=False):
        b = decode(schema, ch, msg)
        if ch.topic == "/hexmesh/robot/state" and (first is None or b["header"]["seq"] < first[0]):
            first = (b["header"]["seq"], b["robot_seq"])
        if ch.topic.startswith("/hexmesh/plan/leg/"):
            phases.add(b["phase"])
print(json.dumps({"first": first, "phases": sorted(phases)}))
"#,
            )
            .arg(m.dir.join("run.mcap"))
            .env("PYTHONPATH", repo().join("tests"))
            .output()
            .unwrap();
        let v: Value = serde_json::from_slice(&out.stdout)
            .unwrap_or_else(|_| panic!("{}", String::from_utf8_lossy(&out.stderr)));
        eprintln!("recording: {v}");
        assert_eq!(v["first"], serde_json::json!([0, 3_600_000]));
        let walking = [ipc_types::phase::SUPPORT, ipc_types::phase::TRANSITION].map(u64::from);
        assert!(
            v["phases"]
                .as_array()
                .unwrap()
                .iter()
                .all(|p| !walking.contains(&p.as_u64().unwrap())),
            "2.5 s after its start the mesh stands up; it never walks: {v}"
        );
    });
}

#[test]
fn a_robot_restart_is_taken_within_50_frames_and_the_robot_stands() {
    let _one = exclusive();
    realtime_retry(|| {
        let m = robot_mesh("robot-restart", 41820);
        let (r, s) = session(&m, &["--frames", "3000", "--restart-at", "1500"]);
        assert!(mostly(n(&r, &["answered", "before"]), 1500), "{r}");
        assert!(mostly(n(&r, &["answered", "after"]), 1500), "{r}");
        let first = n(&r, &["first_answer_after"]);
        assert!(first <= 50, "a restart is taken within 50 frames: {r}");
        // after it every leg is held where it stands
        assert_eq!(
            n(&r, &["held_all", "after"]),
            n(&r, &["answered", "after"]),
            "{r}"
        );
        assert_eq!(r["held_targets_match"], true, "{r}");
        assert_eq!(n(&s, &["robot_link", "sessions"]), 2);
        assert!(n(&s, &["robot_link", "session_hold_cycles"]) >= 1400, "{s}");
    });
}

#[test]
fn a_forged_far_future_frame_does_not_lock_out_the_robot() {
    let _one = exclusive();
    realtime_retry(|| {
        let m = robot_mesh("robot-forged", 41840);
        let (r, s) = session(&m, &["--frames", "2500", "--forge-at", "1000"]);
        assert!(mostly(n(&r, &["answered", "after"]), 1500), "{r}");
        // nothing changed: no session, no standing hold (a cycle whose six workers all came
        // late on this 2-core machine is held too, rarely)
        assert_eq!(n(&s, &["robot_link", "session_hold_cycles"]), 0);
        assert!(n(&r, &["held_all", "after"]) <= 15, "{r}");
        assert_eq!(n(&s, &["rejected_datagrams", "jump"]), 1);
        assert_eq!(n(&s, &["robot_link", "sessions"]), 1);
    });
}

#[test]
fn a_forward_jump_of_1000_frames_starts_a_new_session() {
    let _one = exclusive();
    realtime_retry(|| {
        let m = robot_mesh("robot-jump", 41860);
        let (r, s) = session(
            &m,
            &["--frames", "2500", "--jump-at", "1000", "--jump", "1000"],
        );
        let confirm = 8;
        assert!(n(&r, &["first_answer_after"]) <= 50, "{r}");
        assert_eq!(n(&s, &["rejected_datagrams", "jump"]), confirm - 1);
        assert_eq!(n(&s, &["robot_link", "sessions"]), 2);
        assert_eq!(
            n(&s, &["robot_link", "seq_gaps"]),
            0,
            "a session, not lost frames"
        );
        assert!(mostly(n(&r, &["held_all", "after"]), 1500), "{r}");
    });
}

/// `after_link_gap = "resume"`: the same 1000-frame jump of a robot that kept running and
/// stands as it stood is a new session whose commands go on (not held); one whose thigh joints
/// moved 0.05 rad during the gap is held where it stands, as the default rule holds every gap.
#[test]
fn after_a_link_gap_a_robot_as_it_stood_walks_on_and_a_moved_one_is_held() {
    let _one = exclusive();
    for (moves, resumed) in [("0", true), ("0.05", false)] {
        realtime_retry(|| {
            let m = TestMesh::from_file("robot-resume", "launch-robot.toml", 41870, |t| {
                let t = robot_hosts(t, "127.0.0.1", "127.0.0.1");
                set(t, &[("sensor_io.after_link_gap", "\"resume\"")])
            });
            assert!(std::fs::read_to_string(&m.launch)
                .unwrap()
                .contains("after_link_gap = \"resume\""));
            let (r, s) = session(
                &m,
                &[
                    "--frames",
                    "2500",
                    "--jump-at",
                    "1000",
                    "--jump",
                    "1000",
                    "--jump-moves",
                    moves,
                ],
            );
            assert_eq!(n(&s, &["robot_link", "sessions"]), 2, "moves {moves}");
            let held_after = n(&r, &["held_all", "after"]);
            if resumed {
                // the walk goes on: at most the confirming frames' cycles held by lateness
                assert!(held_after <= 15, "moves {moves}: {r}");
                assert!(mostly(n(&r, &["answered", "after"]), 1500), "{r}");
                assert_eq!(n(&s, &["robot_link", "session_hold_cycles"]), 0, "{s}");
            } else {
                assert!(mostly(held_after, 1500), "moves {moves}: {r}");
                assert!(n(&s, &["robot_link", "session_hold_cycles"]) > 1000, "{s}");
            }
        });
    }
}

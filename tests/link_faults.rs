//! The robot link on a faulty network: the robot stand-in (`tests/robot_standin.py`, written
//! from docs/protocol.md alone) in a network namespace behind a veth pair (198.18.0.0/15), the
//! mesh (`launch-robot.toml`, realtime) in the host's, and between them, on the robot's side, a
//! relay that damages the state frames as a bad link would (`tests/link_faults.py`: delay with
//! jitter, 1 % loss, 0.1 % duplication, reordering, a 100 ms and a 2 s outage; seeded, so each
//! run's faults are counted by the relay itself). This kernel has no `tc netem`
//! (CONFIG_NET_SCH_NETEM is not set), hence the relay. One mesh per fault. Each run checks the
//! accounting (every fault counted by sensor-io as the relay counted it, no command sent twice
//! for one frame, no duplicate or late state applied) and the session rules, and prints its
//! figures. Where namespaces cannot be made, both sides run on loopback, saying so.

mod common;

use common::*;
use serde_json::Value;
use std::process::Command;
use std::time::Duration;

/// A namespace for the robot joined to this one by a veth pair.
struct RobotNet {
    ns: String,
    host_if: String,
    robot_if: String,
    host_addr: String,
    robot_addr: String,
}

impl RobotNet {
    fn new() -> Option<RobotNet> {
        let pid = std::process::id();
        let (a, b) = ((pid >> 6) & 0xff, (pid & 0x3f) * 4);
        let n = RobotNet {
            ns: format!("hx-robot-{pid}"),
            host_if: format!("hxh{pid}"),
            robot_if: format!("hxr{pid}"),
            // 198.19.x.y: the other half of the test range, away from tests/tunnel.rs
            host_addr: format!("198.19.{a}.{}", b + 1),
            robot_addr: format!("198.19.{a}.{}", b + 2),
        };
        let (h, r) = (
            format!("{}/30", n.host_addr),
            format!("{}/30", n.robot_addr),
        );
        let steps: [&[&str]; 7] = [
            &["netns", "add", &n.ns],
            &[
                "link",
                "add",
                &n.host_if,
                "type",
                "veth",
                "peer",
                "name",
                &n.robot_if,
                "netns",
                &n.ns,
            ],
            &["addr", "add", &h, "dev", &n.host_if],
            &["-n", &n.ns, "addr", "add", &r, "dev", &n.robot_if],
            &["link", "set", &n.host_if, "up"],
            &["-n", &n.ns, "link", "set", &n.robot_if, "up"],
            &["-n", &n.ns, "link", "set", "lo", "up"],
        ];
        for s in steps {
            let ok = Command::new("ip")
                .args(s)
                .output()
                .map(|o| o.status.success());
            if ok.as_ref().is_ok_and(|ok| *ok) {
                continue;
            }
            eprintln!(
                "network namespaces cannot be made here (`ip {}`: {ok:?}): both sides on loopback",
                s.join(" ")
            );
            return None;
        }
        Some(n)
    }

    /// `program` in the robot's namespace.
    fn command(&self, program: &str) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.ns, program]);
        c
    }
}

impl Drop for RobotNet {
    fn drop(&mut self) {
        let _ = Command::new("ip")
            .args(["link", "del", &self.host_if])
            .status();
        let _ = Command::new("ip").args(["netns", "del", &self.ns]).status();
    }
}

fn n(v: &Value, path: &[&str]) -> u64 {
    path.iter()
        .fold(v, |v, k| &v[*k])
        .as_u64()
        .unwrap_or_else(|| panic!("{path:?} in {v}"))
}

/// Where the robot's side runs: a namespace, or (fallback) this host's loopback.
struct Robot {
    net: Option<RobotNet>,
}

impl Robot {
    fn host_addr(&self) -> &str {
        self.net.as_ref().map_or("127.0.0.1", |n| &n.host_addr)
    }
    fn robot_addr(&self) -> &str {
        self.net.as_ref().map_or("127.0.0.1", |n| &n.robot_addr)
    }
    fn command(&self, program: &str) -> Command {
        match &self.net {
            Some(n) => n.command(program),
            None => Command::new(program),
        }
    }
}

/// One run: a fresh mesh, the relay with `faults`, the stand-in for `frames` frames (the
/// "after" phase from frame `mark`); the stand-in's report (with the relay's as `relay`) and
/// the summary.
fn run(
    robot: &Robot,
    name: &str,
    port: u16,
    rule: &str,
    frames: u32,
    faults: &[&str],
    mark: u32,
) -> (Value, Value) {
    let m = TestMesh::from_file(name, "launch-robot.toml", port, |t| {
        let t = robot_hosts(t, robot.host_addr(), robot.robot_addr());
        set(t, &[("sensor_io.after_link_gap", &format!("\"{rule}\""))])
    });
    let mut mesh = Launched(m.spawn(&["--no-record"]));
    m.wait_mesh(Mesh::Bare);
    // the relay on the robot's side: port + 2 from the stand-in, port to the host
    let mut relay = robot.command("python3");
    relay
        .arg(repo().join("tests/link_faults.py"))
        .arg("--robot-side")
        .arg(format!("{}:{port}", robot.robot_addr()))
        .arg("--host")
        .arg(format!("{}:{}", robot.host_addr(), port + 1))
        .arg("--standin-side")
        .arg(format!("127.0.0.1:{}", port + 2));
    for f in faults {
        relay.arg("--fault").arg(f);
    }
    let relay = relay.stdout(std::process::Stdio::piped()).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let out = robot
        .command("python3")
        .arg(repo().join("tests/robot_standin.py"))
        .arg("--bind")
        .arg(format!("127.0.0.1:{}", port + 3))
        .arg("--host")
        .arg(format!("127.0.0.1:{}", port + 2))
        .args([
            "--frames",
            &frames.to_string(),
            "--mark-at",
            &mark.to_string(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "stand-in: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut r: Value = serde_json::from_slice(&out.stdout).unwrap();
    // SAFETY: our own children.
    unsafe { libc::kill(relay.id() as i32, libc::SIGTERM) };
    let rel = relay.wait_with_output().unwrap();
    r["relay"] = serde_json::from_slice(&rel.stdout).expect("the relay's report");
    let st = interrupt(&mut mesh.0);
    assert_eq!(
        st.code(),
        Some(0),
        "{name}: an interrupted robot run ends cleanly"
    );
    let s = m.summary();
    let rl = &s["robot_link"];
    eprintln!(
        "FIGURES {name}: relay {} | stand-in sent {} answered {} stray {} | sensor-io answered {} seq_gaps {} stale {} jump {} sessions {} session_hold_cycles {} held_leg_cycles {} deadline_overruns {} answer p50 {} p99 {} us | after: held_all {} first_answer_after {} first_unheld_after {}",
        r["relay"],
        n(&r, &["frames", "before"]) + n(&r, &["frames", "after"]),
        n(&r, &["answered", "before"]) + n(&r, &["answered", "after"]),
        r["stray_datagrams"],
        rl["frames_answered"],
        rl["seq_gaps"],
        s["rejected_datagrams"]["stale"],
        s["rejected_datagrams"]["jump"],
        rl["sessions"],
        rl["session_hold_cycles"],
        s["held_leg_cycles"],
        rl["deadline_overruns"],
        rl["answer_us"]["p50_us"],
        rl["answer_us"]["p99_us"],
        r["held_all"]["after"],
        r["first_answer_after"],
        r["first_unheld_after"],
    );
    (r, s)
}

/// A launcher killed if the test fails before it is stopped (its mesh follows it: each
/// process gets SIGTERM when the launcher dies).
struct Launched(std::process::Child);

impl Drop for Launched {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Frames the stand-in sent, and commands that answered them.
fn totals(r: &Value) -> (u64, u64) {
    (
        n(r, &["frames", "before"]) + n(r, &["frames", "after"]),
        n(r, &["answered", "before"]) + n(r, &["answered", "after"]),
    )
}

#[test]
fn the_robot_link_counts_every_network_fault_and_keeps_its_session_rules() {
    let _one = exclusive();
    let robot = Robot {
        net: RobotNet::new(),
    };
    let port = 41880;
    let stale = |s: &Value| s["rejected_datagrams"]["stale"].as_u64().unwrap_or(0);
    let relay = |r: &Value, k: &str| n(r, &["relay", k]);
    let gaps = |s: &Value| n(s, &["robot_link", "seq_gaps"]);

    // delay 0.2 ms +- 0.1: nothing lost; frames the robot sent back to back (a late Python
    // robot catches up) may swap places in the jitter, and each such late frame leaves a hole
    // (a gap) and is refused as stale; every other frame answered once
    let (r, s) = run(
        &robot,
        "faults-delay",
        port,
        "hold",
        2500,
        &["500:delay:0.2:0.1"],
        500,
    );
    let (sent, answered) = totals(&r);
    assert_eq!(r["stray_datagrams"], 0, "one command per frame: {r}");
    assert_eq!(stale(&s), gaps(&s), "a hole per late frame: {s}");
    assert_eq!(n(&s, &["robot_link", "sessions"]), 1);
    assert!(answered * 10 >= sent * 9, "{r}");

    // 1 % loss: each lost frame a counted gap, nothing else
    let (r, s) = run(
        &robot,
        "faults-loss",
        port,
        "hold",
        2500,
        &["500:loss:0.01"],
        500,
    );
    assert!(relay(&r, "lost") > 5, "{r}");
    assert_eq!(gaps(&s), relay(&r, "lost"), "every lost frame counted");
    assert_eq!(stale(&s), 0);
    assert_eq!(r["stray_datagrams"], 0);

    // 0.1 % duplication: every duplicate refused as stale, none answered
    let (r, s) = run(
        &robot,
        "faults-duplicate",
        port,
        "hold",
        5000,
        &["500:duplicate:0.001"],
        500,
    );
    assert!(relay(&r, "duplicated") > 0, "{r}");
    assert_eq!(
        stale(&s),
        relay(&r, "duplicated"),
        "every duplicate refused"
    );
    assert_eq!(gaps(&s), 0);
    assert_eq!(
        r["stray_datagrams"], 0,
        "a duplicated state answered twice: {r}"
    );

    // reordering (2 % of the frames sent after the next): each late frame leaves a hole
    // counted as a gap, then is refused as stale; never applied, never answered twice
    let (r, s) = run(
        &robot,
        "faults-reorder",
        port,
        "hold",
        2500,
        &["500:reorder:0.02"],
        500,
    );
    assert!(relay(&r, "reordered") > 10, "{r}");
    assert_eq!(
        stale(&s),
        relay(&r, "reordered"),
        "every late frame refused"
    );
    assert_eq!(gaps(&s), relay(&r, "reordered"), "a hole per late frame");
    assert_eq!(r["stray_datagrams"], 0);

    // a 100 ms outage (100 frames, past the 50-frame window): a new session after 8 frames,
    // then every leg held where it stands (the default rule)
    let (r, s) = run(
        &robot,
        "faults-outage-100ms",
        port,
        "hold",
        2500,
        &["1000:outage:100"],
        1100,
    );
    assert_eq!(relay(&r, "outage_lost"), 100);
    assert_eq!(n(&s, &["robot_link", "sessions"]), 2, "{s}");
    assert!(n(&r, &["first_answer_after"]) <= 50, "{r}");
    assert!(
        n(&r, &["held_all", "after"]) * 10 >= 1400 * 9,
        "held after: {r}"
    );
    assert!(r["first_unheld_after"].is_null(), "never walks on: {r}");

    // a 2 s outage under `resume`: the robot stood as it stood, the walk goes on
    let (r, s) = run(
        &robot,
        "faults-outage-2s-resume",
        port,
        "resume",
        4500,
        &["1000:outage:2000"],
        3000,
    );
    assert_eq!(relay(&r, "outage_lost"), 2000);
    assert_eq!(n(&s, &["robot_link", "sessions"]), 2, "{s}");
    assert_eq!(n(&s, &["robot_link", "session_hold_cycles"]), 0, "{s}");
    assert!(
        n(&r, &["first_unheld_after"]) <= 50,
        "walks on within 50 frames: {r}"
    );
}

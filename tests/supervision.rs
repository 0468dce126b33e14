//! The launcher as a supervisor under faults: a killed launcher takes its mesh with it, one
//! mesh per domain, restarts back off within a window, numbers a run would choke on are
//! refused before anything starts.

mod common;

use common::*;
use serde_json::Value;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A test's launch file pointed at its own robot and terrain files (`rp`, `tp`).
fn own_files(launch: &str, rp: &std::path::Path, tp: &std::path::Path) -> String {
    let mut e = hexmesh_config::overrides::LaunchEdit::parse(launch).unwrap();
    e.replace("mesh.robot", rp.display().to_string()).unwrap();
    e.replace("plant.terrain", tp.display().to_string())
        .unwrap();
    e.to_string()
}

/// Running: not gone and not a zombie (an orphan's exit is reaped by init, whenever it does).
fn running(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            s.rsplit(')')
                .next()
                .map(|r| !r.trim_start().starts_with('Z'))
        })
        .unwrap_or(false)
}

#[test]
fn a_killed_launcher_leaves_no_process_and_the_next_launch_starts_cleanly() {
    let _one = exclusive();
    let m = TestMesh::new("kill-launcher", 42300, |t| t);
    let mut child = m.spawn(&["--clock", "realtime", "--duration", "30"]);
    let nodes = m.wait_mesh(Mesh::Full);
    // mid-walk
    std::thread::sleep(Duration::from_secs(7));
    let launcher = child.id() as i32;
    let pids: Vec<(String, i32)> = nodes
        .iter()
        .filter(|n| n.1 != launcher)
        .map(|n| (n.0.clone(), n.1))
        .collect();
    assert!(pids.len() >= 10, "{nodes:?}");
    // SAFETY: our own launcher.
    unsafe { libc::kill(launcher, libc::SIGKILL) };
    let _ = child.wait();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(2) && pids.iter().any(|p| running(p.1)) {
        std::thread::sleep(Duration::from_millis(5));
    }
    let left: Vec<_> = pids.iter().filter(|p| running(p.1)).collect();
    eprintln!(
        "{} processes stopped {:.0} ms after the launcher was killed",
        pids.len(),
        t0.elapsed().as_secs_f64() * 1e3
    );
    assert!(left.is_empty(), "still running 2 s after: {left:?}");
    assert!(
        t0.elapsed() < Duration::from_secs(1),
        "every child stops within 1 s"
    );
    // the next launch on the domain: clean start, complete run
    let out = m.run(&["--clock", "lockstep", "--duration", "3"]);
    assert_eq!(out.status.code(), Some(0));
    let s = m.summary();
    assert_eq!(s["cycles"], 3000);
    assert_eq!(s["recorder_gaps"], 0);
    assert_eq!(m.shm_files(), Vec::<String>::new());
}

#[test]
fn a_second_mesh_on_a_running_domain_is_refused_and_the_first_loses_nothing() {
    let _one = exclusive();
    let m = TestMesh::new("one-per-domain", 42320, |t| t);
    let mut first = m.spawn(&["--clock", "lockstep", "--duration", "20"]);
    m.wait_mesh(Mesh::Full);
    // the same launch file (so the same domain), other ports for its plant and sensor-io
    let mut e =
        hexmesh_config::overrides::LaunchEdit::parse(&std::fs::read_to_string(&m.launch).unwrap())
            .unwrap();
    move_ports(&mut e, 42320, 42330);
    let text = e.to_string();
    let second = m.dir.join("second.toml");
    std::fs::write(&second, text).unwrap();
    let t0 = Instant::now();
    let out = Command::new(hexmesh())
        .args(["launch", "--no-record"])
        .arg(&second)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("second launch ({:.2} s): {err}", t0.elapsed().as_secs_f64());
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("pid {}", first.id())),
        "names the running launcher: {err}"
    );
    // a tap still attaches
    let nodes = Command::new(hexmesh())
        .args(["nodes", "--domain", &m.domain])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&nodes.stdout).contains("sensor-io"));
    let status = wait_exit(&mut first, Duration::from_secs(120)).expect("the first run ends");
    assert_eq!(status.code(), Some(0));
    let s = m.summary();
    assert_eq!(s["cycles"], 20000);
    assert_eq!(s["recorder_gaps"], 0, "nothing lost: {}", s["messages"]);
    // nothing injected: one terrain estimate and one state per cycle
    for topic in [
        "/hexmesh/est/terrain",
        "/hexmesh/robot/state",
        "/hexmesh/plan/leg/0",
    ] {
        assert_eq!(s["messages"][topic], 20001, "{topic}: {}", s["messages"]);
    }
}

/// Two processes that fail: `crashy` every 0.2 s (its window is 60 s: it backs off and gives
/// up after `max_restarts`), `flaky` after 0.3 s each time (its window is 0.25 s: each run
/// counts as healthy, so it is restarted at the first delay, forever). Under systemd (its
/// notification socket stood in for) the launcher pets the watchdog while every process runs
/// and stops once crashy has given up, so that systemd restarts the service.
#[test]
fn restarts_back_off_and_stop_within_their_window() {
    let _one = exclusive();
    let m = TestMesh::new("backoff", 42340, |t| {
        t + r#"
[[process]]
name = "crashy"
binary = "sh"
args = ["-c", "sleep 0.2; exit 4"]
ready_paths = ["/"]
restart = "on-failure"
max_restarts = 4
restart_backoff_s = 0.1
restart_backoff_max_s = 0.5

[[process]]
name = "flaky"
binary = "sh"
args = ["-c", "sleep 0.3; kill -9 $$"]
ready_paths = ["/"]
restart = "on-failure"
max_restarts = 2
restart_backoff_s = 0.05
restart_window_s = 0.25
"#
    });
    // systemd's notification socket, stood in for by the test
    let notify = m.dir.join("notify");
    let _ = std::fs::remove_file(&notify);
    let systemd = std::os::unix::net::UnixDatagram::bind(&notify).unwrap();
    systemd
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let heard = std::thread::spawn(move || {
        let (mut got, mut buf, t0) = (Vec::new(), [0u8; 512], Instant::now());
        while t0.elapsed() < Duration::from_secs(60) {
            if let Ok(n) = systemd.recv(&mut buf) {
                let msg = String::from_utf8_lossy(&buf[..n]).into_owned();
                let last = msg.starts_with("STOPPING=1");
                got.push((t0.elapsed().as_secs_f64(), msg));
                if last {
                    break;
                }
            }
        }
        got
    });
    let out = m
        .command(&["--clock", "realtime", "--duration", "6", "--no-record"])
        .env("NOTIFY_SOCKET", &notify)
        .env("WATCHDOG_USEC", "200000")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    let heard = heard.join().unwrap();
    let s = m.summary();
    let log: Vec<&Value> = s["restart_log"].as_array().unwrap().iter().collect();
    // READY once every process is ready, pets every 100 ms while all run, none once crashy
    // has given up (about 2.2 s in: the mesh is broken for good), STOPPING at the end
    assert!(heard[0].1.starts_with("READY=1\n"), "{heard:?}");
    let stopping = heard.last().unwrap();
    assert!(stopping.1.starts_with("STOPPING=1\n"), "{heard:?}");
    let pets: Vec<f64> = heard
        .iter()
        .filter(|h| h.1 == "WATCHDOG=1")
        .map(|h| h.0)
        .collect();
    eprintln!("pets at {pets:?}, stopping at {:.2} s", stopping.0);
    assert!(pets.len() >= 3, "petted while healthy: {heard:?}");
    assert!(
        stopping.0 - pets.last().unwrap() > 2.0,
        "no pet after crashy gave up: {heard:?}"
    );
    let of =
        |p: &str| -> Vec<&Value> { log.iter().copied().filter(|r| r["process"] == p).collect() };
    let crashy = of("crashy");
    let delays: Vec<f64> = crashy
        .iter()
        .map(|r| r["delay_s"].as_f64().unwrap())
        .collect();
    eprintln!("crashy: {crashy:?}");
    assert_eq!(
        delays,
        [0.1, 0.2, 0.4, 0.5],
        "doubling up to the ceiling, then given up"
    );
    assert!(crashy.iter().all(|r| r["cause"] == "exit code 4"));
    // each restart came its delay after the one before (0.2 s of running between)
    for w in crashy.windows(2) {
        let gap = w[1]["at_s"].as_f64().unwrap() - w[0]["at_s"].as_f64().unwrap();
        let want = w[0]["delay_s"].as_f64().unwrap() + 0.2;
        assert!(
            (gap - want).abs() < 0.15,
            "{gap} s between restarts, want {want}: {w:?}"
        );
    }
    let flaky = of("flaky");
    eprintln!("flaky: {} restarts, first {:?}", flaky.len(), flaky.first());
    assert!(flaky.len() > 5, "a healthy run resets the count: {flaky:?}");
    assert!(flaky
        .iter()
        .all(|r| r["delay_s"] == 0.05 && r["cause"] == "signal 9 SIGKILL"));
    assert_eq!(s["restarts"]["crashy"], 4);
}

#[test]
fn numbers_a_run_would_choke_on_are_refused_before_anything_starts() {
    let _one = exclusive();
    type Edit = fn(String) -> String;
    let files: [(&str, Edit, &str); 5] = [
        (
            "stop-inf",
            |t| edited(t, &[("stop_timeout_s = 1.0", "stop_timeout_s = inf")]),
            "stop_timeout_s",
        ),
        (
            "stop-huge",
            |t| edited(t, &[("stop_timeout_s = 1.0", "stop_timeout_s = 1e300")]),
            "stop_timeout_s",
        ),
        (
            "ready-negative",
            |t| {
                edited(
                    t,
                    &[(
                        "binary = \"planner\"",
                        "binary = \"planner\"\nready_timeout_s = -1.0",
                    )],
                )
            },
            "ready_timeout_s",
        ),
        (
            "duration-nan",
            |t| edited(t, &[("duration_s = 30.0", "duration_s = nan")]),
            "duration_s",
        ),
        (
            "backoff-nan",
            |t| {
                edited(
                    t,
                    &[(
                        "binary = \"planner\"",
                        "binary = \"planner\"\nrestart_backoff_s = nan",
                    )],
                )
            },
            "restart_backoff_s",
        ),
    ];
    for (i, (name, edit, key)) in files.into_iter().enumerate() {
        let m = TestMesh::new(&format!("num-{name}"), 42360 + 2 * i as u16, edit);
        for check in [true, false] {
            let out = m.run(if check { &["--check"][..] } else { &[][..] });
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{name} (check {check}): {err}");
            assert!(err.contains(key), "{name}: {err}");
        }
        assert!(m.nodes().is_empty(), "{name}: nothing may start");
    }
    let m = TestMesh::new("num-cli", 42380, |t| t);
    for d in ["inf", "1e300", "nan", "-1"] {
        let t0 = Instant::now();
        let out = m
            .command(&[&format!("--duration={d}")])
            .stdout(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "--duration {d}: {err}");
        assert!(err.contains("--duration"), "{err}");
        assert!(t0.elapsed() < Duration::from_secs(10));
    }
}

/// Two simulated meshes from one launch file on two domains, started at the same instant:
/// the launcher takes the robot link's ports by binding them (not by a probe), so one runs on
/// the configured ports and the other finds them taken and runs on two free ones; both
/// complete, nothing lost. A real robot's address is never moved: sensor-io's port in use is
/// refused with exit code 2.
#[test]
fn two_meshes_on_two_domains_run_at_once_and_a_taken_robot_port_is_refused() {
    let _one = exclusive();
    let m = TestMesh::new("two-meshes", 42440, |t| t);
    let run = |d: &str| {
        Command::new(hexmesh())
            .arg("launch")
            .arg(&m.launch)
            .args(["--clock", "lockstep", "--duration", "8", "--domain", d])
            .arg("--summary-json")
            .arg(m.dir.join(format!("{d}.json")))
            .arg("--record")
            .arg(m.dir.join(format!("{d}.mcap")))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let domain_a = format!("{}_a", m.domain);
    let domain_b = format!("{}_b", m.domain);
    let (a, b) = (run(&domain_a), run(&domain_b));
    let mut moved = 0;
    for (name, c) in [("a", a), ("b", b)] {
        let out = c.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "mesh {name}: {err}");
        moved += err.contains("this run uses others") as u32;
    }
    assert_eq!(moved, 1, "one of the two ran on other ports");
    for d in [&domain_a, &domain_b] {
        let s: Value =
            serde_json::from_slice(&std::fs::read(m.dir.join(format!("{d}.json"))).unwrap())
                .unwrap();
        assert_eq!(s["cycles"], 8000, "{d}");
        assert_eq!(s["recorder_gaps"], 0, "{d}");
        assert_eq!(s["messages"]["/hexmesh/robot/state"], 8001, "{d}");
    }
    // a real robot's configuration: sensor-io's address taken
    let robot = TestMesh::from_file("taken-port", "launch-robot.toml", 42450, |t| {
        robot_hosts(t, "127.0.0.1", "127.0.0.1")
    });
    let _holder = std::net::UdpSocket::bind("127.0.0.1:42451").unwrap();
    let out = robot.run(&["--no-record"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("sensor_io.bind") && err.contains("42451"),
        "{err}"
    );
    assert!(robot.nodes().is_empty(), "nothing started");
}

/// NaN or infinity in the robot or terrain file, and a file that is not UTF-8, are refused by
/// `--check` and by a launch with `file:line: key` (or the byte offset), exit code 2.
#[test]
fn robot_and_terrain_files_with_nan_inf_or_bad_bytes_are_refused() {
    let _one = exclusive();
    let robot = std::fs::read_to_string(repo().join("robot.toml")).unwrap();
    let terrain = std::fs::read_to_string(repo().join("terrain/flat-hard.toml")).unwrap();
    let cases: [(&str, Vec<u8>, Vec<u8>, &str); 4] = [
        (
            "robot-nan",
            edited(robot.clone(), &[("yaw_deg = 45.0", "yaw_deg = nan")]).into(),
            terrain.clone().into(),
            "yaw_deg",
        ),
        (
            "robot-inf",
            edited(robot.clone(), &[("yaw_deg = 90.0", "yaw_deg = -inf")]).into(),
            terrain.clone().into(),
            "yaw_deg",
        ),
        (
            "terrain-inf",
            robot.clone().into(),
            edited(
                terrain.clone(),
                &[(
                    "material = \"hard\"",
                    "material = \"hard\"\nslope_deg = inf",
                )],
            )
            .into(),
            "slope_deg",
        ),
        (
            "robot-latin1",
            edited(
                robot.clone(),
                &[("yaw_deg = 45.0", "yaw_deg = 45.0 # \u{e9}")],
            )
            .replace('\u{e9}', "\u{1}")
            .into_bytes()
            .into_iter()
            .map(|b| if b == 1 { 0xe9 } else { b })
            .collect(),
            terrain.clone().into(),
            "offset",
        ),
    ];
    for (i, (name, r, t, key)) in cases.into_iter().enumerate() {
        let m = TestMesh::new(&format!("file-{name}"), 42460 + 2 * i as u16, |x| x);
        let (rp, tp) = (m.dir.join("robot.toml"), m.dir.join("terrain.toml"));
        std::fs::write(&rp, r).unwrap();
        std::fs::write(&tp, t).unwrap();
        let text = own_files(&std::fs::read_to_string(&m.launch).unwrap(), &rp, &tp);
        std::fs::write(&m.launch, text).unwrap();
        for check in [true, false] {
            let out = m.run(if check { &["--check"][..] } else { &[][..] });
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{name} (check {check}): {err}");
            assert!(err.contains(key), "{name}: {err}");
            assert!(
                err.contains("finite") || err.contains("UTF-8"),
                "{name}: {err}"
            );
        }
        assert!(m.nodes().is_empty(), "{name}: nothing may start");
    }
}

/// A bad key is reported at its own line, not at the line of a key of the same name in another
/// table (`[plant] bind` comes before `[sensor_io] bind`).
#[test]
fn a_bad_key_is_located_in_its_own_table() {
    let _one = exclusive();
    let m = TestMesh::new("key-line", 42490, |t| {
        edited(
            t,
            &[(
                "[sensor_io]\nbind = \"127.0.0.1:42491\"",
                "[sensor_io]\nbind = \"not-an-address\"",
            )],
        )
    });
    let text = std::fs::read_to_string(&m.launch).unwrap();
    assert!(text.contains("not-an-address"), "the edit applies");
    let out = m.run(&["--check"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    let line: usize = err
        .split(&format!("{}:", m.launch.display()))
        .nth(1)
        .and_then(|r| r.split(':').next())
        .and_then(|l| l.parse().ok())
        .unwrap_or_else(|| panic!("no line in {err}"));
    let on_line = text.lines().nth(line - 1).unwrap_or("");
    assert!(
        on_line.contains("not-an-address"),
        "line {line} is `{on_line}`: {err}"
    );
}

/// A few hundred mutated launch, robot and terrain files (fixed seed): `hexmesh launch
/// --check` never panics or hangs; it accepts (0) or refuses (2) with the file named and, for
/// a refusal of a value, its `file:line`.
#[test]
#[allow(clippy::too_many_lines)] // a test's script, read top to bottom
fn mutated_files_never_crash_the_check() {
    let _one = exclusive();
    let m = TestMesh::new("fuzz-files", 42500, |t| t);
    let launch = std::fs::read_to_string(&m.launch).unwrap();
    let robot = std::fs::read_to_string(repo().join("robot.toml")).unwrap();
    let terrain = std::fs::read_to_string(repo().join("terrain/hillside-soil-10.toml")).unwrap();
    let (rp, tp) = (m.dir.join("robot.toml"), m.dir.join("terrain.toml"));
    let launch = own_files(&launch, &rp, &tp);
    let mut x: u64 = 0x2545_f491_4f6c_dd1d;
    let mut next = move || {
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        x.wrapping_mul(0x9e37_79b9_7f4a_7c15)
    };
    const VALUES: [&str; 12] = [
        "nan", "inf", "-inf", "1e308", "-1e308", "0", "-1", "1e-308", "1e20", "\"x\"", "3.5", "[]",
    ];
    let mutate = |text: &str, next: &mut dyn FnMut() -> u64| -> String {
        let lines: Vec<&str> = text.lines().collect();
        let i = (next() % lines.len() as u64) as usize;
        let mut out: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        match next() % 5 {
            0 | 1 => {
                // a value replaced
                if let Some((k, _)) = lines[i].split_once('=') {
                    let v = VALUES[(next() % VALUES.len() as u64) as usize];
                    out[i] = format!("{k}= {v}");
                }
            }
            2 => {
                out.remove(i);
            }
            3 => {
                // an array one longer
                if let Some(p) = lines[i].find(']') {
                    if lines[i].contains('[') && lines[i].contains('=') {
                        out[i] = format!("{}, 1.0{}", &lines[i][..p], &lines[i][p..]);
                    }
                }
            }
            _ => out.truncate(i),
        }
        out.join("\n") + "\n"
    };
    let mut codes = std::collections::BTreeMap::new();
    let mut plant_bad: Vec<String> = Vec::new();
    let (robot_text, terrain_text) = (robot.clone(), terrain.clone());
    let diff = |a: &str, b: &str| -> String {
        a.lines()
            .zip(b.lines())
            .filter(|(x, y)| x != y)
            .map(|(x, y)| format!("  - {x}\n  + {y}"))
            .next()
            .unwrap_or_else(|| "  (a line removed or the file cut)".into())
    };
    for i in 0..300 {
        let which = i % 3;
        let (l, r, t) = match which {
            0 => (mutate(&launch, &mut next), robot.clone(), terrain.clone()),
            1 => (launch.clone(), mutate(&robot, &mut next), terrain.clone()),
            _ => (launch.clone(), robot.clone(), mutate(&terrain, &mut next)),
        };
        std::fs::write(&m.launch, &l).unwrap();
        std::fs::write(&rp, &r).unwrap();
        std::fs::write(&tp, &t).unwrap();
        let t0 = Instant::now();
        // a mutated binary name must not start `cargo build` (hexmesh does so under cargo)
        let out = Command::new(hexmesh())
            .args(["launch", "--check"])
            .arg(&m.launch)
            .env_remove("CARGO")
            .output()
            .unwrap();
        assert!(t0.elapsed() < Duration::from_secs(10), "variant {i} hung");
        let err = String::from_utf8_lossy(&out.stderr);
        let code = out.status.code();
        let file = [&m.launch, &rp, &tp][which].display().to_string();
        assert!(
            matches!(code, Some(0) | Some(2)),
            "variant {i} of {file}: {:?}\n{err}",
            out.status
        );
        if code == Some(2) {
            // `file:line:` of the file that was changed
            let located = err.split(&format!("{file}:")).skip(1).any(|r| {
                r.split(':')
                    .next()
                    .is_some_and(|l| !l.is_empty() && l.chars().all(|c| c.is_ascii_digit()))
            });
            assert!(located, "variant {i}: no {file}:line in {err}");
        }
        *codes.entry((which, code)).or_insert(0) += 1;
        if code == Some(0) && which > 0 {
            // what --check accepts, the plant must run with: 200 cycles in process
            let launch = hexmesh_config::Launch::load(&m.launch).unwrap();
            let robot = hexmesh_robot::RobotModel::load(&rp).unwrap();
            let terrain = hexsim::terrain::Terrain::load(&tp).unwrap();
            let cfg = launch.file.plant.clone().unwrap();
            let run = std::panic::catch_unwind(move || {
                let mut p = hexsim::Plant::new(cfg, launch.file.mesh.cycle(), robot, terrain, 1);
                let mut f = p.sense();
                for _ in 0..200 {
                    f = p.step();
                }
                f
            });
            match run {
                Ok(f) => {
                    let finite = f
                        .legs
                        .iter()
                        .all(|l| l.q.iter().chain(&l.force).all(|v| v.is_finite()))
                        && f.imu.iter().all(|v| v.is_finite());
                    if !finite {
                        plant_bad.push(format!(
                            "variant {i}: non-finite state\n{}",
                            diff([&robot_text, &terrain_text][which - 1], [&r, &t][which - 1])
                        ));
                    }
                }
                Err(_) => plant_bad.push(format!(
                    "variant {i}: the plant panicked\n{}",
                    diff([&robot_text, &terrain_text][which - 1], [&r, &t][which - 1])
                )),
            }
        }
    }
    eprintln!("(file: 0 launch, 1 robot, 2 terrain; exit code): {codes:?}");
    assert!(
        plant_bad.is_empty(),
        "accepted by --check, but the plant fails:\n{}",
        plant_bad.join("\n")
    );
}

/// iceoryx2 creates a domain's global management segment world-writable; the launcher makes
/// it owner-only, so another local user cannot write into it (and break every later node
/// creation). Needs root to create that user; skipped with the reason otherwise.
#[test]
fn another_local_user_cannot_write_the_domains_management_segment() {
    let _one = exclusive();
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: not root, cannot create a second user");
        return;
    }
    let user = "hexmesh-e2e-other";
    let made = Command::new("useradd")
        .args(["-M", "-r", "-s", "/usr/sbin/nologin", user])
        .status()
        .is_ok_and(|s| s.success() || s.code() == Some(9)); // 9: exists
    if !made {
        eprintln!("skipped: useradd is not available");
        return;
    }
    let m = TestMesh::new("shm-perm", 42520, |t| t);
    let mut child = m.spawn(&["--clock", "lockstep", "--duration", "6", "--no-record"]);
    m.wait_mesh(Mesh::NoRecorder);
    let prefix = format!("iox2_{}_", m.domain);
    let mgmt: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            n.starts_with(&prefix) && n.ends_with(".global_mgmt")
        })
        .collect();
    assert_eq!(mgmt.len(), 1, "{mgmt:?}");
    let out = Command::new("runuser")
        .args([
            "-u",
            user,
            "--",
            "/bin/sh",
            "-c",
            "printf 'xxxxxxxxxxxxxxxx' 1<> \"$1\"",
            "sh",
        ])
        .arg(&mgmt[0])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("write as {user}: {:?} {err}", out.status);
    assert!(
        !out.status.success() && err.contains("Permission denied"),
        "{err}"
    );
    let st = wait_exit(&mut child, Duration::from_secs(60)).expect("the run ends");
    assert_eq!(st.code(), Some(0));
}

//! Recordings open in the real Foxglove app (the open-source Studio 1.48 bundle, headless, by
//! `../shared/tools/foxglove-app/foxglove-app-check`): no problem in its Problems panel and
//! every channel of the file in its topic list, for a lockstep and a realtime run with the
//! shipped layout. Skipped, saying so, where the tool is not installed beside the repository.

mod common;

use common::*;
use std::path::PathBuf;
use std::process::Command;

fn app_check() -> Option<PathBuf> {
    let p = std::env::var_os("HEXMESH_FOXGLOVE_APP_CHECK")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/tools/foxglove-app/foxglove-app-check"));
    p.is_file().then_some(p)
}

/// The app opened on `source` (a file or `ws://...`) with the shipped layout: `None` where the
/// harness cannot run on this machine (said so), else (exit code, Problems panel, topic list).
fn open_in_app(
    check: &PathBuf,
    source: &str,
    out: &std::path::Path,
) -> Option<(Option<i32>, String, String)> {
    let mut app = Command::new(check);
    app.arg(source);
    if source.starts_with("ws://") {
        // beside a realtime mesh on 2 vCPUs the headless app (software WebGL) takes 40 s and
        // more to list a live source's topics; the harness's default limit for ws is 30 s
        app.args(["--timeout", "150"]);
    }
    let o = app
        .arg("--layout")
        .arg(repo().join("docs/foxglove-layout.json"))
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    eprintln!("{}", stdout.lines().last().unwrap_or(""));
    if o.status.code() == Some(3) {
        eprintln!(
            "SKIPPED: the app harness could not run here: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        return None;
    }
    let read = |f: &str| std::fs::read_to_string(out.join(f)).unwrap_or_default();
    Some((o.status.code(), read("problems.txt"), read("topics.txt")))
}

fn opens_in_the_app(clock: &str, port: u16) {
    let Some(check) = app_check() else {
        eprintln!("SKIPPED: no foxglove-app-check (set HEXMESH_FOXGLOVE_APP_CHECK)");
        return;
    };
    let _one = exclusive();
    let m = TestMesh::new(&format!("foxglove-{clock}"), port, |t| t);
    assert!(m
        .run(&["--clock", clock, "--duration", "4"])
        .status
        .success());
    let rec = recording(&m.summary());
    let channels = check_mcap(&rec)["topics"].as_object().unwrap().len();
    let Some((code, problems, listed)) =
        open_in_app(&check, &rec.display().to_string(), &m.dir.join("app"))
    else {
        return;
    };
    assert_eq!(code, Some(0), "{clock}: the app reports:\n{problems}");
    assert_eq!(
        listed.lines().count(),
        channels,
        "{clock}: every channel listed:\n{listed}"
    );
    // the robot's URDF, for the layout's 3D panel, once per file
    assert!(
        listed
            .lines()
            .any(|l| l.starts_with("/robot_description\tstd_msgs/String\t1\t")),
        "{clock}: the URDF listed:\n{listed}"
    );
    if clock == "lockstep" {
        // robot time on the timeline: the 1 kHz topics read 1000 Hz
        let state = listed
            .lines()
            .find(|l| l.starts_with("/hexmesh/robot/state\t"))
            .unwrap();
        let hz: f64 = state
            .split('\t')
            .nth(3)
            .unwrap()
            .trim_end_matches(" Hz")
            .parse()
            .unwrap();
        assert!((hz - 1000.0).abs() < 5.0, "{state}");
    }
}

#[test]
fn a_lockstep_recording_opens_in_the_foxglove_app() {
    opens_in_the_app("lockstep", 42620);
}

#[test]
fn a_realtime_recording_opens_in_the_foxglove_app() {
    opens_in_the_app("realtime", 42630);
}

/// `hexmesh view` attached to the mesh of `m`, its stdout piped; returns once it serves.
fn start_view(m: &TestMesh, bind: &str) -> std::process::Child {
    use std::io::BufRead;
    let mut view = Command::new(hexmesh())
        .args([
            "view",
            "--domain",
            &m.domain,
            "--bind",
            bind,
            "--quiet-s",
            "0",
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = std::io::BufReader::new(view.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert!(line.starts_with("hexmesh:view ws://"), "{line}");
    // the counters come on stdout at the end
    let bind = bind.to_string();
    std::thread::spawn(move || {
        let mut rest = String::new();
        let _ = std::io::Read::read_to_string(&mut out, &mut rest);
        let _ = std::fs::write(std::env::temp_dir().join(format!("view-{bind}.json")), rest);
    });
    view
}

/// Stops the view with SIGINT; its counters (what reached it from the mesh).
fn stop_view(mut view: std::process::Child, bind: &str) -> serde_json::Value {
    unsafe { libc::kill(view.id() as i32, libc::SIGINT) };
    let status = wait_exit(&mut view, std::time::Duration::from_secs(10)).expect("the view stops");
    assert!(status.success(), "{status:?}");
    std::thread::sleep(std::time::Duration::from_millis(200));
    let text =
        std::fs::read_to_string(std::env::temp_dir().join(format!("view-{bind}.json"))).unwrap();
    serde_json::from_str(text.lines().last().unwrap()).unwrap()
}

/// `tests/ws_stall.py` on 127.0.0.1:`port`: subscribes to every channel, then reads nothing for
/// `seconds`; what it says.
fn stalled_client(port: u16, seconds: f64) -> serde_json::Value {
    let o = Command::new("python3")
        .arg(repo().join("tests/ws_stall.py"))
        .args(["127.0.0.1", &port.to_string(), &seconds.to_string()])
        .output()
        .unwrap();
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|_| panic!("{}", String::from_utf8_lossy(&o.stderr)))
}

/// An endless realtime mesh, stopped by SIGINT when dropped.
struct Endless(std::process::Child);
impl Drop for Endless {
    fn drop(&mut self) {
        unsafe { libc::kill(self.0.id() as i32, libc::SIGINT) };
        let _ = wait_exit(&mut self.0, std::time::Duration::from_secs(20));
    }
}

fn walking(m: &TestMesh) -> Endless {
    let mesh = Endless(m.spawn(&["--duration", "0", "--no-record"]));
    m.wait_mesh(Mesh::NoRecorder);
    mesh
}

/// The live view of a walking mesh opens in the app: no problem, every channel (the mesh's 18
/// and the recorder's three) listed.
#[test]
fn the_live_view_of_a_walking_mesh_opens_in_the_foxglove_app() {
    let Some(check) = app_check() else {
        eprintln!("SKIPPED: no foxglove-app-check (set HEXMESH_FOXGLOVE_APP_CHECK)");
        return;
    };
    let _one = exclusive();
    let m = TestMesh::new("foxglove-live", 42720, |t| t);
    let _mesh = walking(&m);
    let bind = "127.0.0.1:42722";
    let view = start_view(&m, bind);
    let opened = open_in_app(&check, &format!("ws://{bind}"), &m.dir.join("app-live"));
    let stats = stop_view(view, bind);
    let Some((code, problems, listed)) = opened else {
        return;
    };
    assert_eq!(code, Some(0), "the app reports:\n{problems}");
    assert_eq!(
        listed.lines().count(),
        22,
        "every channel listed:\n{listed}"
    );
    for (topic, t) in stats["topics"].as_object().unwrap() {
        assert!(
            t["messages"].as_u64().unwrap() > 0,
            "{topic} reached the view"
        );
    }
}

/// A client that subscribes to everything and stops reading never holds up the view: the
/// server drops what that client cannot take, and the view keeps taking every sample off its
/// subscribers (no gap in any publisher's count) while the client stalls.
#[test]
fn a_stalled_client_does_not_hold_up_the_live_view() {
    let _one = exclusive();
    let m = TestMesh::new("foxglove-stall", 42730, |t| t);
    let _mesh = walking(&m);
    let bind = "127.0.0.1:42732";
    let view = start_view(&m, bind);
    let said = stalled_client(42732, 12.0);
    // the mesh's 17 services, the recorder's counters, /tf, /scene and /robot_description
    assert_eq!(said["subscribed"], 22, "{said}");
    let stats = stop_view(view, bind);
    let topics = stats["topics"].as_object().unwrap();
    let state = &topics["/hexmesh/robot/state"];
    // the view kept taking samples through 12 s of stall at 1 kHz (no gap below); the robot's
    // clock falls behind the wall's when the machine is loaded (a CI run: 11,831 in 12 s)
    assert!(state["messages"].as_u64().unwrap() > 10_000, "{state}");
    for (topic, t) in topics {
        assert_eq!(t["gaps"], 0, "{topic}: {t}");
    }
}

/// `hexmesh launch --foxglove ADDR:PORT` serves the mesh while it runs, as one of its
/// processes, with no allocation in any 1 kHz loop; an address that is none is refused before
/// anything starts (exit code 2).
#[test]
fn launch_with_foxglove_serves_the_mesh_while_it_runs() {
    let _one = exclusive();
    let m = TestMesh::new("foxglove-launch", 42740, |t| t);
    let bad = m.run(&["--check", "--foxglove", "no-port-here"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("expected ADDR:PORT"));
    let mut child = m.spawn(&[
        "--clock",
        "lockstep",
        "--duration",
        "40",
        "--no-record",
        "--foxglove",
        "127.0.0.1:42742",
    ]);
    let mut names = mesh_nodes(Mesh::NoRecorder);
    names.push("view".into());
    let up = m.wait_named(&names, std::time::Duration::from_secs(30));
    assert!(up.iter().any(|n| n.0 == "view"), "{up:?}");
    let said = stalled_client(42742, 0.5);
    assert_eq!(said["channels"], 22, "{said}");
    let status = wait_exit(&mut child, std::time::Duration::from_secs(120)).expect("run ends");
    assert!(status.success(), "{status:?}");
    let s = m.summary();
    assert!(s["cpu_s"].get("view").is_some(), "{}", s["cpu_s"]);
    // the view subscribed before the loops started: no connection is made inside one of them
    for (name, v) in s["steady_allocations"].as_object().unwrap() {
        assert_eq!(v[1], 0, "{name} allocated in its loop: {v}");
    }
}

//! Harness for the end-to-end tests: each test gets its own launch file (own UDP ports, own
//! iceoryx2 domain, own recording directory) derived from the repository's `launch.toml`, and
//! runs the real binaries from the same target directory as `hexmesh`.
#![allow(dead_code)]

use hexmesh_config::overrides::LaunchEdit;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

pub const MESH_BINARIES: [&str; 6] = [
    "hexsim",
    "sensor-io",
    "leg-ctrl",
    "estimator",
    "planner",
    "recorder",
];

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The safety zone launch.toml's posture keeps the torso above (eq. 7-10), m.
pub fn safety_zone() -> f64 {
    let launch = hexmesh_config::Launch::load(&repo().join("launch.toml")).unwrap();
    launch.file.planner.posture.unwrap().min_clearance_m
}

pub fn hexmesh() -> PathBuf {
    // cargo test's CARGO variables would make every hexmesh the tests start build the mesh's
    // binaries first, as under `cargo run`: the tests run the ones built
    std::env::remove_var("CARGO");
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_hexmesh"));
    let dir = exe.parent().unwrap();
    for b in MESH_BINARIES {
        assert!(
            dir.join(b).is_file(),
            "{} is missing: build the whole workspace first (cargo build --release --workspace)",
            dir.join(b).display()
        );
    }
    exe
}

/// The end-to-end tests run one mesh at a time: eleven processes per mesh on a two-core
/// machine are enough; several at once would test the scheduler, not the mesh.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Held by an end-to-end test while it runs its mesh; on drop it appends the test's name and
/// its seconds (after the wait for its turn) to [`times_file`], which `.ci/run` prints sorted.
pub struct Exclusive {
    _turn: std::sync::MutexGuard<'static, ()>,
    t0: Instant,
}

pub fn exclusive() -> Exclusive {
    Exclusive {
        _turn: ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner()),
        t0: Instant::now(),
    }
}

/// `target/tmp/e2e-times.tsv`: one line per end-to-end test run, `binary::test<TAB>seconds`.
pub fn times_file() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("e2e-times.tsv")
}

impl Drop for Exclusive {
    fn drop(&mut self) {
        use std::io::Write;
        let name = std::thread::current().name().unwrap_or("?").to_string();
        let line = format!(
            "{}::{name}\t{:.1}{}\n",
            env!("CARGO_CRATE_NAME"),
            self.t0.elapsed().as_secs_f64(),
            if std::thread::panicking() {
                "\tfailed"
            } else {
                ""
            }
        );
        if let Ok(mut f) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(times_file())
        {
            let _ = f.write_all(line.as_bytes());
        }
    }
}

/// Runs a realtime test, and once more if it fails: these 2-core hosts are shared, and a
/// burst of another job's load makes a realtime run miss what it tests (answers past their
/// deadline). A failure that repeats fails the test; the first one's report stays in the log.
pub fn realtime_retry(body: impl Fn()) {
    if std::panic::catch_unwind(std::panic::AssertUnwindSafe(&body)).is_err() {
        eprintln!("realtime run failed (above); once more on a host that may have been busy");
        body();
    }
}

pub struct TestMesh {
    pub dir: PathBuf,
    pub launch: PathBuf,
    pub domain: String,
    pub port: u16,
}

impl TestMesh {
    /// A launch file for this test: ports `port` (plant) and `port + 1` (sensor-io).
    pub fn new(name: &str, port: u16, edit: impl Fn(String) -> String) -> Self {
        Self::from_file(name, "launch.toml", port, edit)
    }

    /// As [`TestMesh::new`], keeping the launch file's SCHED_FIFO priorities (where the test
    /// runs as root): for a test of a realtime promise, run alone.
    pub fn with_priorities(name: &str, port: u16, edit: impl Fn(String) -> String) -> Self {
        Self::build(name, "launch.toml", port, true, edit)
    }

    /// As [`TestMesh::new`], from another launch file of the repository.
    pub fn from_file(name: &str, file: &str, port: u16, edit: impl Fn(String) -> String) -> Self {
        Self::build(name, file, port, false, edit)
    }

    fn build(
        name: &str,
        file: &str,
        port: u16,
        priorities: bool,
        edit: impl Fn(String) -> String,
    ) -> Self {
        let dir = std::env::temp_dir().join(format!("hexmesh-e2e-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let domain = format!("e2e_{}_{}", name.replace('-', "_"), std::process::id());
        let text = std::fs::read_to_string(repo().join(file)).unwrap();
        let text = for_test(&text, port, &domain, &dir, priorities);
        let text = edit(text);
        let launch = dir.join("launch.toml");
        std::fs::write(&launch, text).unwrap();
        TestMesh {
            dir,
            launch,
            domain,
            port,
        }
    }

    pub fn summary_path(&self) -> PathBuf {
        self.dir.join("summary.json")
    }

    pub fn command(&self, extra: &[&str]) -> Command {
        let mut c = Command::new(hexmesh());
        c.arg("launch")
            .arg(&self.launch)
            .arg("--summary-json")
            .arg(self.summary_path())
            .args(extra);
        c
    }

    pub fn run(&self, extra: &[&str]) -> Output {
        let out = self
            .command(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        // both shown when the test fails (cargo keeps a passing test's output)
        eprintln!("--- stdout\n{}", String::from_utf8_lossy(&out.stdout));
        eprintln!("--- stderr\n{}", String::from_utf8_lossy(&out.stderr));
        out
    }

    /// `hexmesh sim` of this launch file (the same run in one process), its output printed.
    pub fn sim(&self, extra: &[&str]) -> Output {
        let out = Command::new(hexmesh())
            .arg("sim")
            .arg(&self.launch)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        eprintln!(
            "--- sim stdout\n{}\n--- sim stderr\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        out
    }

    pub fn spawn(&self, extra: &[&str]) -> Child {
        self.command(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap()
    }

    pub fn summary(&self) -> Value {
        serde_json::from_slice(&std::fs::read(self.summary_path()).expect("summary json")).unwrap()
    }

    /// `hexmesh nodes` of this domain: (name, pid, state).
    pub fn nodes(&self) -> Vec<(String, i32, String)> {
        let out = Command::new(hexmesh())
            .args(["nodes", "--domain", &self.domain])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| {
                let mut f = l.split('\t');
                Some((
                    f.next()?.to_string(),
                    f.next()?.parse().ok()?,
                    f.next()?.to_string(),
                ))
            })
            .collect()
    }

    /// Waits until every node of `names` is alive (or `timeout`); returns the alive nodes.
    /// Waiting by name, not by count: the launcher alone has two nodes.
    pub fn wait_named(&self, names: &[String], timeout: Duration) -> Vec<(String, i32, String)> {
        let t0 = Instant::now();
        loop {
            let nodes: Vec<_> = self
                .nodes()
                .into_iter()
                .filter(|x| x.2 == "alive")
                .collect();
            let up = names.iter().all(|n| nodes.iter().any(|x| &x.0 == n));
            if up || t0.elapsed() > timeout {
                return nodes;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Waits until every process of the standard mesh is up (see [`mesh_nodes`]).
    pub fn wait_mesh(&self, with: Mesh) -> Vec<(String, i32, String)> {
        let names = mesh_nodes(with);
        let nodes = self.wait_named(&names, Duration::from_secs(30));
        for n in &names {
            assert!(nodes.iter().any(|x| &x.0 == n), "{n} is up: {nodes:?}");
        }
        nodes
    }

    pub fn shm_files(&self) -> Vec<String> {
        let prefix = format!("iox2_{}_", self.domain);
        std::fs::read_dir("/dev/shm")
            .unwrap()
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter(|n| n.starts_with(&prefix) && !n.ends_with(".global_mgmt"))
            .collect()
    }
}

/// The independent MCAP check (`tests/check_mcap.py`, Python `mcap` package).
pub fn check_mcap(file: &Path) -> Value {
    let out = Command::new("python3")
        .arg(repo().join("tests/check_mcap.py"))
        .arg(file)
        .output()
        .expect("python3 with the mcap package (pip install mcap)");
    let report: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|_| {
        panic!(
            "check_mcap.py failed: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    assert!(out.status.success(), "recording invalid: {report}");
    report
}

pub fn alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(pid, 0) == 0 }
}

/// Ctrl-C to a launcher (SIGINT), and its exit status once it stopped its mesh (30 s at most).
pub fn interrupt(launcher: &mut Child) -> std::process::ExitStatus {
    // SAFETY: our own child, not reaped yet.
    unsafe { libc::kill(launcher.id() as i32, libc::SIGINT) };
    wait_exit(launcher, Duration::from_secs(30)).expect("the mesh stops on Ctrl-C")
}

pub fn wait_exit(child: &mut Child, timeout: Duration) -> Option<std::process::ExitStatus> {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

/// The recording file the summary names.
pub fn recording(summary: &Value) -> PathBuf {
    PathBuf::from(summary["recording"].as_str().expect("a recording"))
}

/// Which of the optional processes a standard mesh runs.
#[derive(Clone, Copy, PartialEq)]
pub enum Mesh {
    /// recorder and plant
    Full,
    /// `--no-record`: the plant, no recorder
    NoRecorder,
    /// a robot (or its stand-in) outside the mesh: the recorder, no plant
    NoPlant,
    /// a robot outside the mesh and `--no-record`
    Bare,
}

/// The node names of the standard mesh's processes.
pub fn mesh_nodes(with: Mesh) -> Vec<String> {
    let mut n: Vec<String> = ["hexmesh-launcher", "estimator", "planner", "sensor-io"]
        .iter()
        .map(|s| s.to_string())
        .chain((0..6).map(|i| format!("leg-ctrl-{i}")))
        .collect();
    if with != Mesh::NoRecorder && with != Mesh::Bare {
        n.push("recorder".into());
    }
    if with != Mesh::NoPlant && with != Mesh::Bare {
        n.push("hexsim".into());
    }
    n
}

/// A shipped launch text made a test's, edited as TOML: its robot ports `port` and `port + 1`
/// (for 47100 and 47101), its domain, its recordings under `dir`, the repository's paths
/// absolute, and (without `priorities`) no process at SCHED_FIFO: parallel test meshes must
/// not run real-time against each other on two cores. Keys a file does not have are left out.
pub fn for_test(text: &str, port: u16, domain: &str, dir: &Path, priorities: bool) -> String {
    let mut e = LaunchEdit::parse(text).unwrap();
    let s = |e: &LaunchEdit, k: &str| e.get(k).and_then(|v| v.as_str()).map(str::to_string);
    move_ports(&mut e, 47100, port);
    e.absolute_paths(&repo()).unwrap();
    if s(&e, "mesh.domain").is_some() {
        e.set("mesh.domain", domain).unwrap();
    }
    if s(&e, "mesh.record").is_some() {
        e.set("mesh.record", format!("{}/", dir.join("rec").display()))
            .unwrap();
    }
    let mut i = 0;
    while e.get(&format!("process.{i}.name")).is_some() {
        let key = format!("process.{i}.rt_priority");
        if !priorities && e.get(&key).is_some() {
            e.remove(&key).unwrap();
        }
        i += 1;
    }
    e.to_string()
}

/// `text` with each `(key, TOML literal)` set, as TOML: replaced, or added with its tables
/// (the loader refuses a key outside the schema, so a mistyped key fails the test).
pub fn set(text: String, edits: &[(&str, &str)]) -> String {
    let mut e = LaunchEdit::parse(&text).unwrap();
    for (key, literal) in edits {
        e.set_literal(key, literal).unwrap();
    }
    e.to_string()
}

/// `text` with each `(key, TOML literal)` set in the `[[process]]` table named `name` (which
/// must be there).
pub fn set_process(text: String, name: &str, edits: &[(&str, &str)]) -> String {
    let mut e = LaunchEdit::parse(&text).unwrap();
    let i = (0..)
        .take_while(|i| e.get(&format!("process.{i}.name")).is_some())
        .find(|i| e.get(&format!("process.{i}.name")).and_then(|v| v.as_str()) == Some(name))
        .unwrap_or_else(|| panic!("the launch file has no process {name}"));
    for (key, literal) in edits {
        e.set_literal(&format!("process.{i}.{key}"), literal)
            .unwrap();
    }
    e.to_string()
}

/// The robot link's ports `from` and `from + 1` moved to `to` and `to + 1` in the plant's
/// and sensor-io's addresses; a file holding neither fails the test.
pub fn move_ports(e: &mut LaunchEdit, from: u16, to: u16) {
    let mut moved = 0;
    for key in [
        "plant.bind",
        "plant.host",
        "sensor_io.bind",
        "sensor_io.robot",
    ] {
        let Some(v) = e.get(key).and_then(|v| v.as_str()).map(str::to_string) else {
            continue;
        };
        let w = v
            .replace(&format!(":{from}"), &format!(":{to}"))
            .replace(&format!(":{}", from + 1), &format!(":{}", to + 1));
        if w != v {
            moved += 1;
            e.set(key, w).unwrap();
        }
    }
    assert!(
        moved > 0,
        "no address of the launch file is on port {from} or {}",
        from + 1
    );
}

/// `text` with `from` replaced by `to` in every string value (a path prefix moved); a text
/// without `from` in any value fails the test.
pub fn rewrite_strings(text: String, from: &str, to: &str) -> String {
    let mut e = LaunchEdit::parse(&text).unwrap();
    e.rewrite_strings(from, to).unwrap();
    e.to_string()
}

/// `text` with sensor-io bound to `host` and sending to the robot at `robot` (ports kept):
/// a real robot's launch file on test addresses.
pub fn robot_hosts(text: String, host: &str, robot: &str) -> String {
    let mut e = LaunchEdit::parse(&text).unwrap();
    for (key, ip) in [("sensor_io.bind", host), ("sensor_io.robot", robot)] {
        let v = e.get(key).and_then(|v| v.as_str()).expect(key).to_string();
        let (_, port) = v.rsplit_once(':').expect("host:port");
        e.replace(key, format!("{ip}:{port}")).unwrap();
    }
    e.to_string()
}

/// `text` with each `(from, to)` replaced once; a `from` that is not in the text fails the
/// test (an edit that finds nothing would silently test the unedited file).
pub fn edited(text: String, edits: &[(&str, &str)]) -> String {
    edits.iter().fold(text, |t, (from, to)| {
        assert!(t.contains(from), "the launch text has no {from:?}");
        t.replacen(from, to, 1)
    })
}

//! The mesh seen from a base station over iceoryx2's Zenoh tunnel (`hexmesh-tunnel`): the
//! control host's mesh in one network namespace, the base station's tunnel and recorder in
//! another, joined by a veth pair with addresses of 198.18.0.0/15 (reserved for network
//! tests), two iceoryx2 domains with their own root directories. Where namespaces cannot be
//! made (not root, no `ip`), the test says so and runs both "hosts" on loopback.

mod common;

use common::*;
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn tunnel_bin() -> PathBuf {
    let b = hexmesh().parent().unwrap().join("hexmesh-tunnel");
    assert!(
        b.is_file(),
        "{} is missing: build it (cargo build --release --workspace, or -p hexmesh-tunnel)",
        b.display()
    );
    b
}

/// Two hosts: namespaces joined by a veth pair, or (fallback) this host twice.
struct Hosts {
    ns: Option<[String; 2]>,
    veth: String,
    /// The control host's address as the base station reaches it.
    control_addr: String,
}

#[derive(Clone, Copy)]
enum Host {
    Control,
    Base,
}

impl Hosts {
    fn new() -> Hosts {
        let pid = std::process::id();
        let (a, b) = ((pid >> 6) & 0xff, (pid & 0x3f) * 4);
        let ns = [format!("hx-ctl-{pid}"), format!("hx-base-{pid}")];
        let veth = format!("hxc{pid}");
        let peer = format!("hxb{pid}");
        let (ctl, base) = (
            format!("198.18.{a}.{}", b + 1),
            format!("198.18.{a}.{}", b + 2),
        );
        let steps: Vec<Vec<String>> = vec![
            vec!["netns", "add", &ns[0]],
            vec!["netns", "add", &ns[1]],
            vec![
                "link", "add", &veth, "netns", &ns[0], "type", "veth", "peer", "name", &peer,
                "netns", &ns[1],
            ],
            vec![
                "-n",
                &ns[0],
                "addr",
                "add",
                &format!("{ctl}/30"),
                "dev",
                &veth,
            ],
            vec![
                "-n",
                &ns[1],
                "addr",
                "add",
                &format!("{base}/30"),
                "dev",
                &peer,
            ],
            vec!["-n", &ns[0], "link", "set", &veth, "up"],
            vec!["-n", &ns[1], "link", "set", &peer, "up"],
            vec!["-n", &ns[0], "link", "set", "lo", "up"],
            vec!["-n", &ns[1], "link", "set", "lo", "up"],
        ]
        .into_iter()
        .map(|v| v.into_iter().map(String::from).collect())
        .collect();
        let hosts = Hosts {
            ns: Some(ns.clone()),
            veth: veth.clone(),
            control_addr: ctl,
        };
        for s in &steps {
            let out = Command::new("ip").args(s).output();
            let why = match out {
                Ok(o) if o.status.success() => continue,
                Ok(o) => String::from_utf8_lossy(&o.stderr).trim().to_string(),
                Err(e) => e.to_string(),
            };
            eprintln!(
                "network namespaces cannot be made here (`ip {}`: {why}): both hosts on loopback, \
                 the link fault a stopped base-station tunnel",
                s.join(" ")
            );
            drop(hosts);
            return Hosts {
                ns: None,
                veth,
                control_addr: "127.0.0.1".into(),
            };
        }
        eprintln!(
            "hosts: namespaces {ns:?}, control host at {}",
            hosts.control_addr
        );
        hosts
    }

    fn command(&self, host: Host, program: &Path) -> Command {
        match &self.ns {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", &ns[host as usize]]).arg(program);
                c
            }
            None => Command::new(program),
        }
    }

    /// Takes the control host's end of the link down (or up).
    fn link(&self, up: bool, base_tunnel: &Child) {
        match &self.ns {
            Some(ns) => {
                let st = Command::new("ip")
                    .args(["-n", &ns[0], "link", "set", &self.veth])
                    .arg(if up { "up" } else { "down" })
                    .status()
                    .unwrap();
                assert!(st.success(), "ip link set {}", self.veth);
            }
            None => unsafe {
                libc::kill(
                    base_tunnel.id() as i32,
                    if up { libc::SIGCONT } else { libc::SIGSTOP },
                );
            },
        }
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        if let Some(ns) = &self.ns {
            for n in ns {
                let _ = Command::new("ip").args(["netns", "del", n]).status();
            }
        }
    }
}

/// launch.toml's tunnel block, commented out as shipped, switched on and listening on `listen`.
fn with_tunnel(text: String, listen: &str) -> String {
    let mut out = Vec::new();
    let mut on = false;
    for l in text.lines() {
        if l == "# [[process]]" {
            on = true;
        }
        if on && (l.starts_with("# ") || l == "#") {
            let l = l.strip_prefix("# ").unwrap_or("");
            out.push(if l.starts_with("listen = ") {
                format!("listen = [\"tcp/{listen}\"]")
            } else {
                l.to_string()
            });
            if l == "]" {
                on = false;
            }
            continue;
        }
        on = false;
        out.push(l.to_string());
    }
    let text = out.join("\n");
    assert!(text.contains("[tunnel]") && text.contains("binary = \"hexmesh-tunnel\""));
    text
}

fn read_json(p: &Path) -> Option<Value> {
    serde_json::from_slice(&std::fs::read(p).ok()?).ok()
}

fn topic(v: &Value, t: &str, k: &str) -> u64 {
    v["topics"][t][k].as_u64().unwrap_or(0)
}

/// Waits for the first line `hexmesh:ready` of a child's stdout.
fn wait_ready(c: &mut Child) {
    let out = c.stdout.take().unwrap();
    let mut lines = BufReader::new(out).lines();
    let ready = lines.any(|l| l.map(|l| l.contains("hexmesh:ready")).unwrap_or(false));
    assert!(ready, "the base station's tunnel came up");
    // keep draining its stdout so that it never blocks on a full pipe
    std::thread::spawn(move || for _ in lines {});
}

/// Children killed when the test ends, passed or not: a base station's tunnel left running
/// would hold the test's output open.
struct Reap(Vec<u32>);

impl Drop for Reap {
    fn drop(&mut self) {
        for &pid in &self.0 {
            unsafe {
                libc::kill(pid as i32, libc::SIGCONT);
                libc::kill(pid as i32, libc::SIGKILL);
            }
        }
    }
}

const STATE: &str = "hexmesh/robot/state";
const TERRAIN: &str = "hexmesh/est/terrain";

/// A realtime run of the mesh with the tunnel on the control host, mirrored into the base
/// station's domain and recorded there: zero loss in a clean 10 s, a counted gap across a 2 s
/// link fault and across a stopped tunnel, the base station's recorder resuming without a
/// restart, the mesh running through both.
#[test]
fn a_base_station_records_the_mesh_over_the_tunnel_and_counts_a_link_fault() {
    let _one = exclusive();
    // realtime: a base station starved for 64 ms overflows the carrier's inbox (counted)
    static ATTEMPT: std::sync::atomic::AtomicU16 = std::sync::atomic::AtomicU16::new(0);
    realtime_retry(|| base_station_run(ATTEMPT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)));
}

#[allow(clippy::too_many_lines)] // a test's script, read top to bottom
fn base_station_run(attempt: u16) {
    let tunnel = tunnel_bin();
    let hosts = Hosts::new();
    let zport = 47600 + (std::process::id() % 200) as u16 + attempt;
    let listen = format!("{}:{zport}", hosts.control_addr);
    let mesh = TestMesh::new("tunnel", 47480, |t| with_tunnel(t, &listen));
    let base_domain = format!("{}_base", mesh.domain);
    let base_root = mesh.dir.join("base-root");
    std::fs::create_dir_all(&base_root).unwrap();
    let base_stats = mesh.dir.join("base.json");
    let base_rec = mesh.dir.join("base.mcap");

    let mut control = hosts
        .command(Host::Control, &hexmesh())
        .arg("launch")
        .arg(&mesh.launch)
        .args(["--clock", "realtime", "--duration", "45", "--summary-json"])
        .arg(mesh.summary_path())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut reap = Reap(vec![control.id()]);
    let mut base = hosts
        .command(Host::Base, &tunnel)
        .args(["--base", "--domain", &base_domain])
        .arg("--connect")
        .arg(format!("tcp/{listen}"))
        .arg("--stats")
        .arg(&base_stats)
        .env("HEXMESH_IOX2_ROOT", &base_root)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    reap.0.push(base.id());
    wait_ready(&mut base);

    // the mesh's state arrives at the base station
    let t0 = Instant::now();
    let flowing = |v: &Option<Value>| v.as_ref().is_some_and(|v| topic(v, STATE, "received") > 50);
    while !flowing(&read_json(&base_stats)) && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(200));
    }
    let a = read_json(&base_stats).expect("the base station's figures");
    assert!(
        flowing(&Some(a.clone())),
        "the mesh's state reached the base station: {a:#}"
    );

    // the base station records the mirrored services as it would locally
    let mut rec = hosts
        .command(Host::Base, &hexmesh())
        .args([
            "record",
            "--domain",
            &base_domain,
            "--quiet-s",
            "0",
            "--duration",
            "28",
        ])
        .arg("--output")
        .arg(&base_rec)
        .env("HEXMESH_IOX2_ROOT", &base_root)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    reap.0.push(rec.id());
    std::thread::sleep(Duration::from_secs(2));

    // a clean 10 s
    let a = read_json(&base_stats).unwrap();
    std::thread::sleep(Duration::from_secs(10));
    let b = read_json(&base_stats).unwrap();
    eprintln!("clean 10 s: from {a:#}\nto {b:#}");
    for t in [STATE, TERRAIN] {
        let got = topic(&b, t, "received") - topic(&a, t, "received");
        let lost = topic(&b, t, "lost") - topic(&a, t, "lost");
        assert_eq!(lost, 0, "{t}: nothing lost in a clean 10 s");
        assert!(got > 0, "{t}: samples arrived in the clean 10 s");
    }
    // every sample of the terrain (1 kHz), 50 Hz of the state (every 20th)
    let got = topic(&b, TERRAIN, "received") - topic(&a, TERRAIN, "received");
    assert!(
        (8000..=12000).contains(&got),
        "est/terrain at 1 kHz over 10 s: {got}"
    );
    let got = topic(&b, STATE, "received") - topic(&a, STATE, "received");
    assert!(
        (400..=600).contains(&got),
        "robot/state at 50 Hz over 10 s: {got}"
    );

    // the link down for 2 s, then up
    hosts.link(false, &base);
    std::thread::sleep(Duration::from_secs(2));
    hosts.link(true, &base);
    std::thread::sleep(Duration::from_secs(6));
    let c = read_json(&base_stats).unwrap();
    eprintln!("after the link fault: {c:#}");
    let lost = topic(&c, TERRAIN, "lost") - topic(&b, TERRAIN, "lost");
    let silence = c["topics"][TERRAIN]["longest_silence_ms"].as_f64().unwrap();
    assert!(lost > 0, "the fault's samples are counted lost: {lost}");
    assert!(
        silence >= 1500.0,
        "the base station saw the fault: {silence} ms"
    );
    let resumed = topic(&c, STATE, "received") - topic(&b, STATE, "received");
    assert!(
        resumed > 100,
        "the state flows again after the fault: {resumed}"
    );

    // the mirrored services, listed on the base station as on the control host
    let out = Command::new(hexmesh())
        .args(["nodes", "--services", "--domain", &base_domain])
        .env("HEXMESH_IOX2_ROOT", &base_root)
        .output()
        .unwrap();
    let listed = String::from_utf8_lossy(&out.stdout);
    eprintln!("--- hexmesh nodes --services on the base station\n{listed}");
    for t in [STATE, TERRAIN] {
        assert!(
            listed.lines().any(|l| l.starts_with(&format!("{t}\t"))),
            "{t} is listed"
        );
    }

    // the control host's tunnel stopped for 2 s: its relay overflows, the mesh goes on
    let tunnel_pid = mesh
        .nodes()
        .into_iter()
        .find(|n| n.0 == "tunnel" && n.2 == "alive")
        .expect("the tunnel's node in the mesh's domain")
        .1;
    unsafe { libc::kill(tunnel_pid, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_secs(2));
    unsafe { libc::kill(tunnel_pid, libc::SIGCONT) };
    std::thread::sleep(Duration::from_secs(3));
    let d = read_json(&base_stats).unwrap();
    let lost = topic(&d, TERRAIN, "lost") - topic(&c, TERRAIN, "lost");
    assert!(
        lost > 0,
        "a stopped tunnel's samples are counted lost at the base station: {lost}"
    );
    assert!(
        topic(&d, TERRAIN, "received") > topic(&c, TERRAIN, "received") + 1000,
        "and the terrain flows again"
    );

    // the recorder ran through the faults without a restart, and counted the gaps
    let st = wait_exit(&mut rec, Duration::from_secs(30)).expect("the base recorder ends");
    assert!(
        st.success(),
        "the base station's recording ended cleanly: {st}"
    );
    let rv = Command::new(hexmesh())
        .arg("review")
        .arg(&base_rec)
        .output()
        .unwrap();
    let review = String::from_utf8_lossy(&rv.stdout);
    eprintln!("--- review of the base station's recording\n{review}");
    assert!(
        rv.status.success(),
        "hexmesh review reads the base station's recording"
    );
    let checked = check_mcap(&base_rec);
    eprintln!("check_mcap: {checked}");

    let st = wait_exit(&mut control, Duration::from_secs(60)).expect("the mesh ends");
    assert!(st.success(), "the control host's run: {st}");
    unsafe { libc::kill(base.id() as i32, libc::SIGTERM) };
    wait_exit(&mut base, Duration::from_secs(10)).expect("the base tunnel stops on SIGTERM");
    let s = mesh.summary();
    eprintln!(
        "control host: {} cycles, {} deadline misses; the tunnel: {:#}",
        s["cycles"], s["deadline_misses"], s["tunnel"]
    );
    // the relay never held a publisher back: it missed what overflowed while it was stopped
    let missed = s["tunnel"]["topics"][TERRAIN]["missed"].as_u64().unwrap();
    assert!(
        missed > 0,
        "the stopped relay's subscriber overflowed: {missed}"
    );
    let cycles = s["cycles"].as_u64().unwrap();
    assert_eq!(
        cycles, 45_000,
        "the mesh ran its whole duration through the tunnel's faults"
    );
    drop(hosts);
}

/// The samples each base station mirrored in 10 s of a realtime mesh whose tunnel runs with
/// the Zenoh configuration `control_cfg`; each base station runs with its own file. On loopback:
/// a refusal is Zenoh's, not the network's.
fn mirrored_per_base(
    name: &str,
    port: u16,
    dir: &Path,
    control_cfg: &Path,
    bases: &[(&str, PathBuf)],
) -> Vec<(String, u64)> {
    let tunnel = tunnel_bin();
    let mesh = TestMesh::new(name, port, |t| {
        let mut e =
            hexmesh_config::overrides::LaunchEdit::parse(&with_tunnel(t, "127.0.0.1:1")).unwrap();
        e.remove("tunnel.listen")
            .and_then(|e| e.set("tunnel.zenoh_config", control_cfg.display().to_string()))
            .unwrap();
        e.to_string()
    });
    let mut control = mesh.spawn(&["--clock", "realtime", "--duration", "14", "--no-record"]);
    let mut reap = Reap(vec![control.id()]);
    let mut running = Vec::new();
    for (who, cfg) in bases {
        let stats = dir.join(format!("base-{who}.json"));
        let mut c = Command::new(&tunnel)
            .args(["--base", "--domain", &format!("{}_{who}", mesh.domain)])
            .arg("--zenoh-config")
            .arg(cfg)
            .arg("--stats")
            .arg(&stats)
            .env("HEXMESH_IOX2_ROOT", dir.join(format!("root-{who}")))
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        reap.0.push(c.id());
        wait_ready(&mut c);
        running.push((who.to_string(), c, stats));
    }
    std::thread::sleep(Duration::from_secs(10));
    let mut received = Vec::new();
    for (who, mut c, stats) in running {
        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        wait_exit(&mut c, Duration::from_secs(10)).expect("a base tunnel stops on SIGTERM");
        let v = read_json(&stats).expect("the base station's figures");
        let got: u64 = v["topics"].as_object().map_or(0, |t| {
            t.values()
                .map(|x| x["received"].as_u64().unwrap_or(0))
                .sum()
        });
        eprintln!("{who}: {got} samples");
        received.push((who, got));
    }
    let st = wait_exit(&mut control, Duration::from_secs(30)).expect("the mesh ends");
    assert!(st.success(), "the control host's run: {st}");
    drop(reap);
    received
}

const NO_SCOUTING: &str = "scouting: { multicast: { enabled: false }, gossip: { enabled: false } }";

fn test_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hexmesh-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Who may connect: the control host's Zenoh asks for a user and password (`zenoh_config`
/// with `transport.auth.usrpwd`); a base station with the password mirrors the mesh, one with
/// a wrong password or none gets nothing.
#[test]
fn a_base_station_without_the_password_is_refused() {
    let _one = exclusive();
    let zport = 47800 + (std::process::id() % 100) as u16;
    let dir = test_dir("tunnel-auth-files");
    let dict = dir.join("credentials.txt");
    std::fs::write(&dict, "base:field-secret\n").unwrap();
    let control_cfg = dir.join("control.json5");
    std::fs::write(
        &control_cfg,
        format!(
            r#"{{ mode: "peer", listen: {{ endpoints: ["tcp/127.0.0.1:{zport}"] }}, {NO_SCOUTING},
  transport: {{ auth: {{ usrpwd: {{ user: "robot", password: "robot-secret",
    dictionary_file: "{}" }} }} }} }}"#,
            dict.display()
        ),
    )
    .unwrap();
    let mut bases = Vec::new();
    for (who, password) in [
        ("good", Some("field-secret")),
        ("wrong", Some("guess")),
        ("none", None),
    ] {
        let auth = password.map_or(String::new(), |p| {
            format!(r#"transport: {{ auth: {{ usrpwd: {{ user: "base", password: "{p}" }} }} }},"#)
        });
        let cfg = dir.join(format!("base-{who}.json5"));
        std::fs::write(
            &cfg,
            format!(
                r#"{{ mode: "peer", connect: {{ endpoints: ["tcp/127.0.0.1:{zport}"] }},
  {NO_SCOUTING}, {auth} }}"#
            ),
        )
        .unwrap();
        bases.push((who, cfg));
    }
    let received = mirrored_per_base("tunnel-auth", 47490, &dir, &control_cfg, &bases);
    assert!(
        received[0].1 > 1000,
        "the base station with the password mirrors the mesh: {received:?}"
    );
    assert_eq!(
        received[1].1, 0,
        "a wrong password gets nothing: {received:?}"
    );
    assert_eq!(received[2].1, 0, "no password gets nothing: {received:?}");
}

/// `openssl` with arguments, in `dir`; panics with its stderr when it fails.
fn openssl(dir: &Path, args: &[&str]) {
    let out = Command::new("openssl")
        .args(args)
        .current_dir(dir)
        .output()
        .expect("openssl runs (apt-get install openssl)");
    assert!(
        out.status.success(),
        "openssl {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A certificate authority `ca` (self-signed) and, signed by it, `name`'s certificate for
/// `localhost`: P-256 keys, PEM files `ca.pem`, `name.pem`, `name.key` in `dir`.
fn issue_certificate(dir: &Path, ca: &str, name: &str) {
    if !dir.join(format!("{ca}.pem")).is_file() {
        openssl(
            dir,
            &[
                "req",
                "-x509",
                "-newkey",
                "ec",
                "-pkeyopt",
                "ec_paramgen_curve:prime256v1",
                "-nodes",
                "-days",
                "2",
                "-subj",
                &format!("/CN={ca}"),
                "-keyout",
                &format!("{ca}.key"),
                "-out",
                &format!("{ca}.pem"),
            ],
        );
    }
    openssl(
        dir,
        &[
            "req",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
            "-nodes",
            "-subj",
            &format!("/CN={name}"),
            "-keyout",
            &format!("{name}.key"),
            "-out",
            &format!("{name}.csr"),
        ],
    );
    std::fs::write(
        dir.join(format!("{name}.ext")),
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n",
    )
    .unwrap();
    openssl(
        dir,
        &[
            "x509",
            "-req",
            "-in",
            &format!("{name}.csr"),
            "-CA",
            &format!("{ca}.pem"),
            "-CAkey",
            &format!("{ca}.key"),
            "-CAcreateserial",
            "-days",
            "2",
            "-extfile",
            &format!("{name}.ext"),
            "-out",
            &format!("{name}.pem"),
        ],
    );
}

/// TLS with client certificates (`transport.link.tls`, `enable_mtls`), every certificate made
/// by the test: a base station with a certificate of the robot's authority mirrors the mesh;
/// one whose certificate another authority signed, one without a certificate and one speaking
/// plain TCP to the TLS port get nothing.
#[test]
fn a_base_station_without_the_robots_client_certificate_is_refused() {
    let _one = exclusive();
    let zport = 47700 + (std::process::id() % 100) as u16;
    let dir = test_dir("tunnel-tls-files");
    issue_certificate(&dir, "robot-ca", "control");
    issue_certificate(&dir, "robot-ca", "base");
    issue_certificate(&dir, "rogue-ca", "rogue");
    let f = |n: &str| dir.join(n).display().to_string();
    let control_cfg = dir.join("control.json5");
    std::fs::write(
        &control_cfg,
        format!(
            r#"{{ mode: "peer", listen: {{ endpoints: ["tls/localhost:{zport}"] }}, {NO_SCOUTING},
  transport: {{ link: {{ tls: {{ root_ca_certificate: "{}", listen_certificate: "{}",
    listen_private_key: "{}", enable_mtls: true }} }} }} }}"#,
            f("robot-ca.pem"),
            f("control.pem"),
            f("control.key")
        ),
    )
    .unwrap();
    let mut bases = Vec::new();
    for (who, endpoint, tls) in [
        (
            "good",
            "tls",
            format!(
                r#"root_ca_certificate: "{}", connect_certificate: "{}", connect_private_key: "{}", enable_mtls: true"#,
                f("robot-ca.pem"),
                f("base.pem"),
                f("base.key")
            ),
        ),
        (
            "rogue",
            "tls",
            format!(
                r#"root_ca_certificate: "{}", connect_certificate: "{}", connect_private_key: "{}", enable_mtls: true"#,
                f("robot-ca.pem"),
                f("rogue.pem"),
                f("rogue.key")
            ),
        ),
        (
            "nocert",
            "tls",
            format!(
                r#"root_ca_certificate: "{}", enable_mtls: false"#,
                f("robot-ca.pem")
            ),
        ),
        ("plain", "tcp", String::new()),
    ] {
        let cfg = dir.join(format!("base-{who}.json5"));
        std::fs::write(
            &cfg,
            format!(
                r#"{{ mode: "peer", connect: {{ endpoints: ["{endpoint}/localhost:{zport}"] }},
  {NO_SCOUTING}, transport: {{ link: {{ tls: {{ {tls} }} }} }} }}"#
            ),
        )
        .unwrap();
        bases.push((who, cfg));
    }
    let received = mirrored_per_base("tunnel-tls", 47460, &dir, &control_cfg, &bases);
    assert!(
        received[0].1 > 1000,
        "the base station with the robot's certificate mirrors the mesh: {received:?}"
    );
    for r in &received[1..] {
        assert_eq!(r.1, 0, "{} gets nothing: {received:?}", r.0);
    }
}

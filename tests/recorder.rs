//! The recorder as a live tap, its crash safety, and `hexmesh review`.

mod common;

use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

fn review_json(file: &Path, extra: &[&str]) -> (std::process::Output, Option<Value>) {
    let json = file.with_extension("review.json");
    let _ = std::fs::remove_file(&json);
    let out = Command::new(hexmesh())
        .arg("review")
        .arg(file)
        .arg("--json")
        .arg(&json)
        .args(extra)
        .output()
        .unwrap();
    eprintln!("{}", String::from_utf8_lossy(&out.stdout));
    let v = std::fs::read(&json)
        .ok()
        .map(|b| serde_json::from_slice(&b).unwrap());
    (out, v)
}

fn topic_gaps(r: &Value) -> u64 {
    r["topics"]
        .as_object()
        .unwrap()
        .values()
        .map(|t| t["gaps"].as_u64().unwrap())
        .sum()
}

/// `hexmesh record` attached to a realtime mesh for 3 s (rotating every second) records every
/// sample of that time: no sequence gap in any file, none across them, and the mesh runs on.
#[test]
fn an_attached_recorder_records_every_sample_until_it_detaches() {
    let _one = exclusive();
    let m = TestMesh::new("tap", 42100, |t| t);
    let mut mesh = m.spawn(&["--duration", "10", "--no-record"]);
    m.wait_mesh(Mesh::NoRecorder);
    std::thread::sleep(Duration::from_millis(1500));
    let out_path = m.dir.join("tap.mcap");
    let out = Command::new(hexmesh())
        .args([
            "record",
            "--domain",
            &m.domain,
            "--duration",
            "3",
            "--rotate-s",
            "1",
        ])
        .arg("--output")
        .arg(&out_path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stats: Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let files: Vec<PathBuf> = stats["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| PathBuf::from(f.as_str().unwrap()))
        .collect();
    assert!(files.len() >= 3, "rotated every second: {files:?}");
    let mut states = 0;
    for f in &files {
        check_mcap(f);
        let (o, r) = review_json(f, &[]);
        assert!(o.status.success());
        let r = r.unwrap();
        assert_eq!(topic_gaps(&r), 0, "{f:?}: {r}");
        states += r["topics"]["/hexmesh/robot/state"]["messages"]
            .as_u64()
            .unwrap();
    }
    let counted = &stats["topics"]["/hexmesh/robot/state"];
    assert_eq!(
        counted["messages"].as_u64().unwrap(),
        states,
        "every file's samples"
    );
    assert!((2800..=3200).contains(&states), "3 s of 1 kHz: {states}");
    // no gap across the files either (the counters span the whole attachment)
    for (t, c) in stats["topics"].as_object().unwrap() {
        assert_eq!(c["gaps"], 0, "{t}: {c}");
    }
    let status = wait_exit(&mut mesh, Duration::from_secs(30)).expect("the mesh ends");
    assert!(status.success());
    let s = m.summary();
    assert_eq!(s["cycles"], 10000, "the mesh ran on: {s}");
}

/// SIGKILL of the recorder mid-run: the mesh keeps running, the launcher restarts the
/// recorder into a new file, and the killed file, recovered, holds every message older than
/// one second before the kill.
#[test]
fn a_killed_recording_loses_at_most_its_last_second_and_is_recovered() {
    let _one = exclusive();
    let m = TestMesh::new("kill-rec", 42110, |t| t);
    let mut mesh = m.spawn(&["--duration", "8"]);
    let up = m.wait_mesh(Mesh::Full);
    let rec = up
        .iter()
        .find(|n| n.0 == "recorder")
        .unwrap_or_else(|| panic!("recorder node: {up:?}"))
        .1;
    std::thread::sleep(Duration::from_millis(3300));
    // SAFETY: kill on a child's pid.
    assert_eq!(unsafe { libc::kill(rec, libc::SIGKILL) }, 0);
    let t_kill = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    let status = wait_exit(&mut mesh, Duration::from_secs(30)).expect("the mesh ends");
    assert!(status.success());
    let s = m.summary();
    assert_eq!(s["cycles"], 8000, "{s}");
    assert_eq!(s["restarts"]["recorder"], 1, "{s}");
    let killed = recording(&s);
    // the restarted recorder wrote beside it, never over it
    let next = killed.with_file_name(format!(
        "{}-1.mcap",
        killed.file_stem().unwrap().to_string_lossy()
    ));
    check_mcap(&next);
    // the killed file reviews with a warning, and recovers
    let (o, r) = review_json(&killed, &[]);
    assert!(o.status.success());
    assert_eq!(r.unwrap()["complete"], false);
    let fixed = m.dir.join("recovered.mcap");
    let o = Command::new(hexmesh())
        .args(["review", "--recover"])
        .arg(&killed)
        .arg("--output")
        .arg(&fixed)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    check_mcap(&fixed);
    let (_, r) = review_json(&fixed, &[]);
    let r = r.unwrap();
    assert_eq!(r["complete"], true);
    assert_eq!(topic_gaps(&r), 0, "{r}");
    let last = r["last_log_ns"].as_u64().unwrap();
    let lost_ms = (t_kill as f64 - last as f64) / 1e6;
    eprintln!("recovered up to {lost_ms:.0} ms before the kill");
    assert!(lost_ms <= 1050.0, "lost {lost_ms:.0} ms");
    let states = r["topics"]["/hexmesh/robot/state"]["messages"]
        .as_u64()
        .unwrap();
    assert!(states > 1000, "{states}");
}

/// A lockstep run's review agrees with the launcher's own summary, writes its plots; broken
/// files are refused with exit code 2, a truncated one is read as far as it goes.
#[test]
fn review_agrees_with_the_run_and_refuses_broken_files() {
    let _one = exclusive();
    let m = TestMesh::new("review", 42120, |t| t);
    let out = m.run(&["--clock", "lockstep", "--duration", "12"]);
    assert_eq!(out.status.code(), Some(0));
    let s = m.summary();
    let rec = recording(&s);
    let plots = m.dir.join("plots");
    let t0 = Instant::now();
    let (o, r) = review_json(&rec, &["--plot", plots.to_str().unwrap()]);
    eprintln!("review took {:.2} s", t0.elapsed().as_secs_f64());
    assert!(o.status.success());
    let r = r.unwrap();
    assert_eq!(r["complete"], true);
    assert_eq!(r["cycles"], 12001);
    assert_eq!(topic_gaps(&r), 0);
    let ours: Vec<f64> = r["force_rms_per_leg"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let theirs: Vec<f64> = s["force_rms_per_leg"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (a, b) in ours.iter().zip(&theirs) {
        assert!(
            (a - b).abs() <= 1e-6 * b.abs().max(1.0),
            "{ours:?} vs {theirs:?}"
        );
    }
    let tilt = |v: &Value| v.as_f64().unwrap();
    assert!((tilt(&r["max_tilt_deg"]) - tilt(&s["max_tilt_deg"])).abs() < 1e-9);
    assert!((tilt(&r["distance_m"]) - tilt(&s["distance_m"])).abs() < 1e-9);
    assert!(r["min_nesm_m"].as_f64().unwrap() > 0.0);
    for p in ["force-tracking", "attitude", "stability", "energy"] {
        let f = plots.join(format!("{p}.png"));
        let n = std::fs::metadata(&f).map(|m| m.len()).unwrap_or(0);
        assert!(n > 10_000, "{f:?}: {n} bytes");
    }
    // the 3D view's channels, the service logs, and every topic the Foxglove layout plots
    let report = check_mcap(&rec);
    let topics = report["topics"].as_object().unwrap();
    assert_eq!(topics["/tf"], 601);
    assert_eq!(topics["/scene"], 601);
    assert!(topics["/log"].as_u64().unwrap() >= 10);
    let layout: Value =
        serde_json::from_slice(&std::fs::read(repo().join("docs/foxglove-layout.json")).unwrap())
            .unwrap();
    for (id, panel) in layout["configById"].as_object().unwrap() {
        for p in panel["paths"].as_array().into_iter().flatten() {
            let path = p["value"].as_str().unwrap();
            let topic = path.split('.').next().unwrap();
            assert!(topics.contains_key(topic), "{id} plots {path}: no {topic}");
        }
    }
    // broken inputs: exit 2 and a clear message, no panic
    let junk = m.dir.join("junk.mcap");
    std::fs::write(&junk, b"this is not an MCAP file at all").unwrap();
    let empty = m.dir.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    for (f, why) in [
        (&junk, "not an MCAP file"),
        (&empty, "not an MCAP file"),
        (&m.dir.join("missing.mcap"), "No such file"),
    ] {
        let (o, _) = review_json(f, &[]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{f:?}: {err}");
        assert!(err.contains(why) && !err.contains("panicked"), "{err}");
    }
    // a cut file: what is complete is read, and the rest is named
    let bytes = std::fs::read(&rec).unwrap();
    let cut = m.dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let (o, r) = review_json(&cut, &[]);
    assert!(o.status.success());
    let r = r.unwrap();
    assert_eq!(r["complete"], false);
    assert!(r["cycles"].as_u64().unwrap() > 1000, "{r}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("--recover"));
}

/// `hexmesh record` stops when a signal is sent to its own pid (a script, a service manager):
/// SIGTERM and SIGINT reach its recorder, which finalises a valid file; and when the mesh it
/// records ends, it finalises after its quiet period and exits 0.
/// `hexmesh record` started before the mesh (a base station before its tunnel mirrors
/// anything) waits for the services and takes each as it appears; one whose domain never gets
/// a service exits 1 after its quiet period, saying so.
#[test]
fn hexmesh_record_stops_on_signals_and_when_the_mesh_ends() {
    let _one = exclusive();
    let m = TestMesh::new("tap-signals", 42400, |t| t);
    let record = |name: &str, extra: &[&str]| {
        Command::new(hexmesh())
            .args(["record", "--domain", &m.domain, "--output"])
            .arg(m.dir.join(name))
            .args(extra)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap()
    };
    let nothing = Command::new(hexmesh())
        .args([
            "record",
            "--domain",
            &format!("{}_empty", m.domain),
            "--quiet-s",
            "1",
        ])
        .arg("--output")
        .arg(m.dir.join("nothing.mcap"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&nothing.stderr);
    assert_eq!(nothing.status.code(), Some(1), "{err}");
    assert!(err.contains("no mesh service to record after 1 s"), "{err}");
    assert!(!m.dir.join("nothing.mcap").exists(), "no empty file left");
    let mut early = record("early.mcap", &["--quiet-s", "30"]);
    std::thread::sleep(Duration::from_millis(500));
    let mut mesh = m.spawn(&["--duration", "12", "--no-record"]);
    m.wait_mesh(Mesh::NoRecorder);
    for (name, sig) in [("term.mcap", libc::SIGTERM), ("int.mcap", libc::SIGINT)] {
        let mut tap = record(name, &[]);
        std::thread::sleep(Duration::from_millis(1500));
        // SAFETY: our own child.
        unsafe { libc::kill(tap.id() as i32, sig) };
        let t0 = Instant::now();
        let status = wait_exit(&mut tap, Duration::from_secs(5)).expect("hexmesh record stops");
        eprintln!("signal {sig}: stopped in {:?}, {status}", t0.elapsed());
        assert_eq!(status.code(), Some(0), "signal {sig}");
        let report = check_mcap(&m.dir.join(name));
        assert!(
            report["topics"]["/hexmesh/robot/state"].as_u64().unwrap() > 500,
            "{report}"
        );
    }
    // SAFETY: our own child.
    unsafe { libc::kill(early.id() as i32, libc::SIGTERM) };
    let status = wait_exit(&mut early, Duration::from_secs(5)).expect("the early tap stops");
    assert_eq!(status.code(), Some(0));
    let late = check_mcap(&m.dir.join("term.mcap"));
    let early = check_mcap(&m.dir.join("early.mcap"));
    for (t, n) in late["topics"].as_object().unwrap() {
        let got = early["topics"][t].as_u64().unwrap_or(0);
        assert!(
            got >= n.as_u64().unwrap(),
            "{t}: the tap started before the mesh has it ({got} against {n}): {early}"
        );
    }
    // attached until the mesh ends: finalised after its quiet period
    let mut tap = record("end.mcap", &["--quiet-s", "1"]);
    let status = wait_exit(&mut mesh, Duration::from_secs(60)).expect("the mesh ends");
    assert!(status.success());
    let ended = Instant::now();
    let status = wait_exit(&mut tap, Duration::from_secs(10)).expect("the tap ends with the mesh");
    eprintln!(
        "the tap finalised {:?} after the mesh ended",
        ended.elapsed()
    );
    assert_eq!(status.code(), Some(0));
    check_mcap(&m.dir.join("end.mcap"));
}

/// Unmounts the small file system of a test, whatever happens in it.
struct Mounted(PathBuf);
impl Drop for Mounted {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// A full disk ends the recording, not the run: the mesh completes every cycle without a
/// miss, the failure is in the summary with its cause, the run exits with code 3, and the
/// cut file is recovered by `hexmesh review --recover`.
#[test]
fn a_full_disk_stops_the_recording_not_the_mesh() {
    let _one = exclusive();
    let m = TestMesh::new("full-disk", 42420, |t| t);
    let small = m.dir.join("small");
    std::fs::create_dir_all(&small).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=3m", "tmpfs"])
        .arg(&small)
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        eprintln!("skipped: cannot mount a 3 MB tmpfs here (needs root)");
        return;
    }
    let _guard = Mounted(small.clone());
    let file = small.join("run.mcap");
    let out = m.run(&[
        "--clock",
        "lockstep",
        "--duration",
        "6",
        "--record",
        file.to_str().unwrap(),
    ]);
    assert_eq!(
        out.status.code(),
        Some(3),
        "a failed recording is not a success"
    );
    let s = m.summary();
    let cause = s["recording_failed"]
        .as_str()
        .expect("the failure in the summary");
    assert!(cause.contains("No space left on device"), "{cause}");
    assert_eq!(s["cycles"], 6000, "the mesh went on");
    assert_eq!(s["deadline_misses"], 0);
    assert_eq!(
        s["total_restarts"], 0,
        "a permanent failure is not restarted"
    );
    let recovered = m.dir.join("recovered.mcap");
    let r = Command::new(hexmesh())
        .args(["review", "--recover"])
        .arg(&file)
        .arg("--output")
        .arg(&recovered)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let report = check_mcap(&recovered);
    let states = report["topics"]["/hexmesh/robot/state"].as_u64().unwrap();
    eprintln!(
        "failed at {} s: {cause}; recovered {states} states",
        s["recording_failed_at_s"]
    );
    assert!(states > 300, "{report}");
}

/// Damaged recordings (truncations, bit flips, zeroed ranges, garbage appended; a fixed
/// seed): `hexmesh review` and `--recover` never panic or abort (exit 0 or 2), and whatever
/// `--recover` writes, `review` reads.
#[test]
fn damaged_recordings_never_crash_review_or_recover() {
    let _one = exclusive();
    let m = TestMesh::new("fuzz-mcap", 42480, |t| t);
    let rec = m.dir.join("run.mcap");
    let out = m.run(&[
        "--clock",
        "lockstep",
        "--duration",
        "2",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let good = std::fs::read(&rec).unwrap();
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = move || {
        // xorshift64*: the same variants in every run
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        x.wrapping_mul(0x2545_f491_4f6c_dd1d)
    };
    // the variants first (one random stream, in order), then checked on both cores
    let variants: Vec<(usize, usize, usize, Vec<u8>)> = (0..120)
        .map(|i| {
            let mut d = good.clone();
            let at = (next() % d.len() as u64) as usize;
            let kind = i % 5;
            match kind {
                0 => d.truncate(at),
                1 => d[at] ^= 1 << (next() % 8),
                2 => d[at..(at + 16).min(good.len())].fill(0),
                3 => d.extend((0..(next() % 4096)).map(|_| next() as u8)),
                _ => {
                    // a record length of 2^64 - 1 somewhere
                    let end = (at + 8).min(d.len());
                    d[at..end].fill(0xff);
                }
            }
            (i, kind, at, d)
        })
        .collect();
    let review = |args: &[&str], f: &Path| {
        Command::new(hexmesh())
            .arg("review")
            .args(args)
            .arg(f)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .output()
            .unwrap()
    };
    // one variant: review, recover, review of what recover wrote; the failures found
    let check = |(i, kind, at, d): &(usize, usize, usize, Vec<u8>)| {
        let mut wrong = Vec::new();
        let f = m.dir.join(format!("bad-{i}.mcap"));
        std::fs::write(&f, d).unwrap();
        let o = review(&[], &f);
        let reviewed = o.status.code();
        if !matches!(reviewed, Some(0) | Some(2)) {
            wrong.push(format!(
                "review of variant {i} (kind {kind} at {at}): {:?} {}",
                o.status,
                String::from_utf8_lossy(&o.stderr)
            ));
        }
        let fixed = m.dir.join(format!("bad-{i}-fixed.mcap"));
        let o = review(&["--recover", "--output", fixed.to_str().unwrap()], &f);
        let recovered = o.status.code();
        if !matches!(recovered, Some(0) | Some(2)) {
            wrong.push(format!(
                "recover of variant {i} (kind {kind} at {at}): {:?} {}",
                o.status,
                String::from_utf8_lossy(&o.stderr)
            ));
        }
        if recovered == Some(0) {
            let o = review(&[], &fixed);
            if o.status.code() != Some(0) {
                wrong.push(format!(
                    "review of recovered variant {i}: {}",
                    String::from_utf8_lossy(&o.stderr)
                ));
            }
        }
        let _ = std::fs::remove_file(&f);
        let _ = std::fs::remove_file(&fixed);
        (*kind, reviewed, recovered, wrong)
    };
    let results: Vec<_> = std::thread::scope(|sc| {
        let halves: Vec<_> = variants
            .chunks(variants.len().div_ceil(2))
            .map(|part| sc.spawn(move || part.iter().map(check).collect::<Vec<_>>()))
            .collect();
        halves.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    let mut codes = std::collections::BTreeMap::new();
    let mut wrong = Vec::new();
    for (kind, reviewed, recovered, w) in results {
        *codes.entry(("review", kind, reviewed)).or_insert(0) += 1;
        *codes.entry(("recover", kind, recovered)).or_insert(0) += 1;
        wrong.extend(w);
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    eprintln!("exit codes by (command, kind, code): {codes:?}");
}

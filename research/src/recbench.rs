//! The recorder's throughput: one process publishes the mesh's per-cycle topics at k times the
//! mesh's rate (realtime services, random payloads so that zstd gets no free ride), an attached
//! recorder takes them, and its own counters say what it lost.

use anyhow::{Context, Result};
use hexmesh_config::{ClockMode, Launch};
use hexmesh_mesh::{create_node, domain_config, publish, publisher, Pub};
use iceoryx2::prelude::*;
use serde::{de::DeserializeOwned, Serialize};
use serde_json::Value;
use std::fmt::Debug;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Serialize)]
pub struct RecRow {
    pub multiplier: u32,
    /// Messages per second offered and recorded, samples lost.
    pub offered_per_s: f64,
    pub recorded: u64,
    pub lost: u64,
    /// Recorder CPU, fraction of one core; file bytes per second of wall time.
    pub cpu: f64,
    pub bytes_per_s: f64,
}

const VARIANTS: u64 = 4096;

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 20.0 - 10.0
    }
}

fn randomise(v: &mut Value, r: &mut Lcg) {
    match v {
        // full precision, as measured values are (they cost the most to print and compress)
        Value::Number(n) if n.is_f64() => *v = Value::from(r.next()),
        Value::Array(a) => a.iter_mut().for_each(|x| randomise(x, r)),
        Value::Object(o) => o
            .iter_mut()
            .filter(|(k, _)| !matches!(k.as_str(), "header" | "leg" | "phase" | "method"))
            .for_each(|(_, x)| randomise(x, r)),
        _ => {}
    }
}

/// Payload variants of `T` with random floats: more than zstd's window holds, so that no
/// repeat compresses away.
fn variants<T: Default + Serialize + DeserializeOwned>(seed: u64) -> Result<Vec<T>> {
    let mut r = Lcg(seed);
    (0..VARIANTS)
        .map(|_| {
            let mut v = serde_json::to_value(T::default())?;
            randomise(&mut v, &mut r);
            Ok(serde_json::from_value(v)?)
        })
        .collect()
}

/// Payload variants of a sample type (every [`ipc_types::SampleKind`] has them: the dispatch
/// over [`ipc_types::TOPICS`] does not compile otherwise).
trait Payloads: Sized {
    fn variants(seed: u64) -> Result<Vec<Self>>;
}

macro_rules! random_floats {
    ($($t:ty),*) => {$(
        impl Payloads for $t {
            fn variants(seed: u64) -> Result<Vec<Self>> {
                variants::<$t>(seed)
            }
        }
    )*};
}
random_floats!(
    ipc_types::RobotState,
    ipc_types::IoStats,
    ipc_types::TerrainEstimate,
    ipc_types::GroundTruth,
    ipc_types::Obstacles,
    ipc_types::LegSetpoint,
    ipc_types::LegCommand
);

/// Log lines of random numbers (the log is not per cycle: not offered by this bench).
impl Payloads for ipc_types::LogLine {
    fn variants(seed: u64) -> Result<Vec<Self>> {
        let mut r = Lcg(seed);
        Ok((0..VARIANTS)
            .map(|_| ipc_types::LogLine::new(0, 0, 2, "recbench", &format!("{}", r.next())))
            .collect())
    }
}

trait Topic {
    fn send(&mut self, seq: u64) -> Result<()>;
}

struct Source<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: Pub<T>,
    samples: Vec<T>,
    set_seq: fn(&mut T, u64),
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Topic for Source<T> {
    fn send(&mut self, seq: u64) -> Result<()> {
        let mut v = self.samples[(seq % VARIANTS) as usize];
        (self.set_seq)(&mut v, seq);
        publish(&self.publisher, v)
    }
}

macro_rules! source {
    ($node:expr, $s:expr, $name:expr, $t:ty, $seed:expr) => {
        Box::new(Source::<$t> {
            publisher: publisher(&$node, $name, $s, ClockMode::Realtime)?,
            samples: <$t as Payloads>::variants($seed)?,
            set_seq: |v, seq| {
                v.header.seq = seq;
                v.header.robot_time_ns = seq * 1_000_000;
                v.header.publish_time_ns = hexmesh_mesh::now_ns();
            },
        }) as Box<dyn Topic>
    };
}

pub fn run(launch_file: &Path, seconds: f64, multipliers: &[u32]) -> Result<Vec<RecRow>> {
    let launch = Launch::load(launch_file)?;
    let recorder = crate::launch::resolve("recorder", Path::new("."))
        .context("the recorder binary is not beside hexmesh")?;
    let mut rows = Vec::new();
    for &k in multipliers {
        set_log_level(LogLevel::Error);
        let domain = format!("recbench_{}_{k}", std::process::id());
        let cfg = domain_config(&domain)?;
        let node = create_node("recbench", &cfg)?;
        let _services = crate::launch::create_services(&node, &launch, ClockMode::Realtime)?;
        let s = &launch.file.services;
        // every per-cycle service, each with its own payload variants
        let mut topics = ipc_types::TOPICS
            .iter()
            .enumerate()
            .filter(|(_, t)| t.per_cycle)
            .map(|(i, t)| {
                let seed = 1 + i as u64;
                Ok(ipc_types::with_sample_type!(t.kind, T => source!(node, s, t.name, T, seed)))
            })
            .collect::<Result<Vec<Box<dyn Topic>>>>()?;
        let out =
            std::env::temp_dir().join(format!("hexmesh-recbench-{}-{k}.mcap", std::process::id()));
        let _ = std::fs::remove_file(&out);
        let child = Command::new(&recorder)
            .args(["--attach", "--domain", &domain, "--output"])
            .arg(&out)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .context("starting the recorder")?;
        // until its subscribers are in: the first sample of each topic would be lost otherwise
        std::thread::sleep(Duration::from_millis(800));
        let pid = child.id();
        let cpu0 = crate::launch::cpu_seconds(pid).unwrap_or(0.0);
        let t0 = Instant::now();
        let ticks = (seconds * 1000.0) as u64;
        let mut seq = 0;
        for tick in 0..ticks {
            for _ in 0..k {
                for t in topics.iter_mut() {
                    t.send(seq)?;
                }
                seq += 1;
            }
            let due = Duration::from_micros((tick + 1) * 1000);
            if let Some(w) = due.checked_sub(t0.elapsed()) {
                std::thread::sleep(w);
            }
        }
        let wall = t0.elapsed().as_secs_f64();
        // let it drain, then stop it: it finalises and prints its counters
        std::thread::sleep(Duration::from_millis(300));
        let cpu = crate::launch::cpu_seconds(pid).unwrap_or(0.0) - cpu0;
        // SAFETY: kill on our child's pid.
        unsafe { libc::kill(pid as i32, libc::SIGINT) };
        let o = child.wait_with_output()?;
        let stats: Value = serde_json::from_str(
            String::from_utf8_lossy(&o.stdout)
                .lines()
                .last()
                .unwrap_or("{}"),
        )
        .context("the recorder's counters")?;
        let (mut recorded, mut lost) = (0, 0);
        for t in stats["topics"]
            .as_object()
            .into_iter()
            .flat_map(|o| o.values())
        {
            recorded += t["messages"].as_u64().unwrap_or(0);
            lost += t["missing"].as_u64().unwrap_or(0);
        }
        let bytes = std::fs::metadata(&out).map_or(0, |m| m.len());
        let _ = std::fs::remove_file(&out);
        rows.push(RecRow {
            multiplier: k,
            offered_per_s: (seq * topics.len() as u64) as f64 / wall,
            recorded,
            lost,
            cpu: cpu / wall,
            bytes_per_s: bytes as f64 / wall,
        });
    }
    Ok(rows)
}

pub fn print(rows: &[RecRow]) {
    println!("recorder throughput (16 per-cycle topics, random payloads, attached recorder):");
    println!("  x mesh rate   offered msg/s   recorded     lost   recorder CPU   MB/s written");
    for r in rows {
        println!(
            "  {:>10}   {:>13.0}   {:>8}   {:>6}   {:>11.0} %   {:>12.2}",
            r.multiplier,
            r.offered_per_s,
            r.recorded,
            r.lost,
            100.0 * r.cpu,
            r.bytes_per_s / 1e6
        );
    }
}

//! recorder: subscribes to every mesh service and writes MCAP. Polls its subscribers every
//! few milliseconds (never on the critical path: a slow recorder only overflows its own
//! buffers, which the gap counters show), closes a chunk every second, finalises on SIGTERM.

use anyhow::{Context, Result};
use clap::Parser;
use hexmesh_mesh::{Shell, ShellArgs, Sub};
use iceoryx2::prelude::ZeroCopySend;
use ipc_types::{
    names, GroundTruth, Header, IoStats, LegCommand, LegSetpoint, Obstacles, RobotState,
    TerrainEstimate,
};
use mcap::records::MessageHeader;
use recorder::{mcap_writer, run_metadata, schema_of, GapCounter};
use std::collections::BTreeMap;
use std::fmt::Debug;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::time::{Duration, Instant};

type Writer = mcap::Writer<BufWriter<File>>;

#[derive(Parser)]
#[command(about = "hexmesh recorder: every mesh sample to MCAP")]
struct Args {
    /// Output file.
    #[arg(long, env = "HEXMESH_RECORD")]
    output: PathBuf,
    #[command(flatten)]
    shell: ShellArgs,
}

trait Sampled {
    fn header(&self) -> &Header;
}
macro_rules! sampled {
    ($($t:ty),*) => { $(impl Sampled for $t { fn header(&self) -> &Header { &self.header } })* };
}
sampled!(
    RobotState,
    IoStats,
    TerrainEstimate,
    LegSetpoint,
    LegCommand,
    GroundTruth,
    Obstacles
);

trait Tap {
    fn poll(&mut self, w: &mut Writer, clock: &Clock) -> Result<usize>;
    fn counter(&self) -> (&str, GapCounter);
}

struct TopicTap<T: Debug + ZeroCopySend + 'static> {
    topic: String,
    sub: Sub<T>,
    channel: u16,
    gaps: GapCounter,
    /// Per-cycle topics count sequence gaps; event topics (obstacles) only messages.
    per_cycle: bool,
    buf: Vec<u8>,
}

/// Host monotonic to wall-clock ns, fixed at start.
struct Clock {
    offset: i128,
}

impl Clock {
    fn new() -> Self {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as i128;
        Clock {
            offset: wall - hexmesh_mesh::now_ns() as i128,
        }
    }
    fn wall(&self, mono: u64) -> u64 {
        (mono as i128 + self.offset).max(0) as u64
    }
}

impl<T> Tap for TopicTap<T>
where
    T: Debug + ZeroCopySend + Copy + serde::Serialize + Sampled + 'static,
{
    fn poll(&mut self, w: &mut Writer, clock: &Clock) -> Result<usize> {
        let mut n = 0;
        while let Some(s) = self
            .sub
            .receive()
            .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
        {
            let v: T = *s.payload();
            drop(s);
            if self.per_cycle {
                self.gaps.observe(v.header().seq);
            } else {
                self.gaps.messages += 1;
            }
            self.buf.clear();
            serde_json::to_writer(&mut self.buf, &v)?;
            let h = MessageHeader {
                channel_id: self.channel,
                sequence: self.gaps.messages as u32,
                log_time: clock.wall(hexmesh_mesh::now_ns()),
                publish_time: clock.wall(v.header().publish_time_ns),
            };
            w.write_to_known_channel(&h, &self.buf)?;
            n += 1;
        }
        Ok(n)
    }
    fn counter(&self) -> (&str, GapCounter) {
        (&self.topic, self.gaps)
    }
}

fn tap<T>(shell: &Shell, w: &mut Writer, service: &str, type_name: &str) -> Result<Box<dyn Tap>>
where
    T: Debug + ZeroCopySend + Copy + serde::Serialize + schemars::JsonSchema + Sampled + 'static,
{
    tap_with::<T>(shell, w, service, type_name, true)
}

fn tap_with<T>(
    shell: &Shell,
    w: &mut Writer,
    service: &str,
    type_name: &str,
    per_cycle: bool,
) -> Result<Box<dyn Tap>>
where
    T: Debug + ZeroCopySend + Copy + serde::Serialize + schemars::JsonSchema + Sampled + 'static,
{
    let buffer = shell.services().subscriber_max_buffer_size;
    let sub = shell.subscriber::<T>(service, buffer)?;
    let schema = w.add_schema(type_name, "jsonschema", &schema_of::<T>())?;
    let topic = format!("/{service}");
    let channel = w.add_channel(schema, &topic, "json", &BTreeMap::new())?;
    Ok(Box::new(TopicTap {
        topic,
        sub,
        channel,
        gaps: GapCounter::default(),
        per_cycle,
        buf: Vec::with_capacity(4096),
    }))
}

#[derive(serde::Serialize, schemars::JsonSchema)]
struct RecorderStats {
    topics: BTreeMap<String, TopicStats>,
}
#[derive(serde::Serialize, schemars::JsonSchema)]
struct TopicStats {
    messages: u64,
    gaps: u64,
    missing: u64,
}

fn stats_of(taps: &[Box<dyn Tap>]) -> RecorderStats {
    RecorderStats {
        topics: taps
            .iter()
            .map(|t| {
                let (name, g) = t.counter();
                (
                    name.to_string(),
                    TopicStats {
                        messages: g.messages,
                        gaps: g.gaps,
                        missing: g.missing,
                    },
                )
            })
            .collect(),
    }
}

fn main() -> Result<()> {
    let args = Args::parse();
    let shell = Shell::open(&args.shell, "recorder")?;
    if let Some(dir) = args.output.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let file = File::create(&args.output)
        .with_context(|| format!("creating {}", args.output.display()))?;
    let mut w = mcap_writer(BufWriter::with_capacity(1 << 20, file))?;
    let robot_text = std::fs::read_to_string(&shell.launch.robot_path).unwrap_or_default();
    let terrain_path = std::env::var_os("HEXMESH_TERRAIN")
        .map(std::path::PathBuf::from)
        .or(shell.launch.terrain_path.clone());
    let terrain_text = terrain_path
        .as_ref()
        .and_then(|p| std::fs::read_to_string(p).ok())
        .unwrap_or_default();
    w.write_metadata(&run_metadata(&[
        ("launch_file", shell.launch.path.display().to_string()),
        ("launch", shell.launch.text.clone()),
        ("robot", robot_text),
        (
            "terrain_file",
            terrain_path.map_or(String::new(), |p| p.display().to_string()),
        ),
        ("terrain", terrain_text),
        ("seed", shell.seed.to_string()),
        ("clock", format!("{:?}", shell.clock).to_lowercase()),
        ("version", env!("CARGO_PKG_VERSION").to_string()),
    ]))?;
    let mut taps: Vec<Box<dyn Tap>> = vec![
        tap::<RobotState>(&shell, &mut w, names::ROBOT_STATE, "hexmesh.RobotState")?,
        tap::<IoStats>(&shell, &mut w, names::IO_STATS, "hexmesh.IoStats")?,
        tap::<TerrainEstimate>(
            &shell,
            &mut w,
            names::EST_TERRAIN,
            "hexmesh.TerrainEstimate",
        )?,
        tap::<GroundTruth>(&shell, &mut w, names::TRUTH, "hexmesh.GroundTruth")?,
        tap_with::<Obstacles>(&shell, &mut w, names::OBSTACLES, "hexmesh.Obstacles", false)?,
    ];
    for n in names::PLAN_LEG {
        taps.push(tap::<LegSetpoint>(
            &shell,
            &mut w,
            n,
            "hexmesh.LegSetpoint",
        )?);
    }
    for n in names::LEG_COMMAND {
        taps.push(tap::<LegCommand>(&shell, &mut w, n, "hexmesh.LegCommand")?);
    }
    let stats_schema = w.add_schema(
        "hexmesh.RecorderStats",
        "jsonschema",
        &schema_of::<RecorderStats>(),
    )?;
    let stats_channel = w.add_channel(
        stats_schema,
        "/hexmesh/recorder/stats",
        "json",
        &BTreeMap::new(),
    )?;
    let clock = Clock::new();
    let mut stats_seq = 0u32;
    let mut write_stats = |w: &mut Writer, taps: &[Box<dyn Tap>]| -> Result<()> {
        stats_seq += 1;
        let now = clock.wall(hexmesh_mesh::now_ns());
        let h = MessageHeader {
            channel_id: stats_channel,
            sequence: stats_seq,
            log_time: now,
            publish_time: now,
        };
        w.write_to_known_channel(&h, &serde_json::to_vec(&stats_of(taps))?)?;
        Ok(())
    };
    shell.ready();
    tracing::info!(output = %args.output.display(), "recording");
    let mut last_flush = Instant::now();
    while !shell.stopping() {
        std::thread::sleep(Duration::from_millis(2));
        for t in taps.iter_mut() {
            t.poll(&mut w, &clock)?;
        }
        if last_flush.elapsed() >= Duration::from_secs(1) {
            write_stats(&mut w, &taps)?;
            w.flush()?; // closes the chunk: a killed recorder loses at most this second
            last_flush = Instant::now();
        }
    }
    for t in taps.iter_mut() {
        t.poll(&mut w, &clock)?;
    }
    write_stats(&mut w, &taps)?;
    w.finish()?;
    let out = w.into_inner();
    out.into_inner().map_err(|e| e.into_error())?.sync_all()?;
    let stats = stats_of(&taps);
    shell.write_stats("recorder", &stats)?;
    tracing::info!(output = %args.output.display(), "recording finalised");
    Ok(())
}

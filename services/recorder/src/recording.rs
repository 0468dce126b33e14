//! One recording: the MCAP files of a run (rotated by time or size), its channels, its clock,
//! the 3D view's join and every topic's gap counter. Fed sample by sample by whoever has the
//! samples: the recorder process from its iceoryx2 subscribers, `hexmesh sim` from the
//! services it steps in one thread. Both write the same bytes for the same samples.

use crate::join::{Sample, SceneJoin, Snapshot};
use crate::view3d;
use crate::{
    mcap_writer, next_free_path, run_metadata, schema_of, GapCounter, RecorderStats,
    RecorderStatsMessage, RobotDescription, Rotation, TopicStats,
};
use anyhow::{Context, Result};
use foxglove::Encode;
use hexmesh_robot::RobotModel;
use ipc_types::ZeroCopySend;
use ipc_types::{names, LogLine, MeshSample, RobotState, Topic};
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

type Writer = mcap::Writer<BufWriter<File>>;

/// The recording's times. Host monotonic to wall-clock ns, fixed at start; and in lockstep
/// robot time on the timeline: a sample's log time is the recording's start plus the robot
/// time of its cycle, so that a 15 s run is 15 s long whatever it took to compute. In
/// realtime (and attached) the log time is when the sample arrived.
pub struct Clock {
    offset: i128,
    /// Lockstep: the wall time robot time 0 is put at.
    robot_base: Option<u64>,
    /// The newest robot time seen (log lines and counters have none of their own).
    latest_robot: u64,
}

impl Clock {
    /// `robot_time`: lockstep (robot time on the timeline).
    pub fn new(robot_time: bool) -> Self {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_nanos() as i128;
        Clock {
            offset: wall - hexmesh_cycle::now_ns() as i128,
            robot_base: robot_time.then_some(wall.max(0) as u64),
            latest_robot: 0,
        }
    }
    /// Host monotonic ns as wall-clock ns.
    pub fn wall(&self, mono: u64) -> u64 {
        (mono as i128 + self.offset).max(0) as u64
    }
    /// The log time of a sample of robot time `robot_ns` (`None`: the newest seen).
    pub(crate) fn log_time(&mut self, robot_ns: Option<u64>) -> u64 {
        match self.robot_base {
            Some(base) => {
                let r = robot_ns.unwrap_or(self.latest_robot);
                self.latest_robot = self.latest_robot.max(r);
                base + r
            }
            None => self.wall(hexmesh_cycle::now_ns()),
        }
    }
    /// The stamp of a derived message (the 3D view) of the state `s`.
    pub(crate) fn stamp(&self, s: &RobotState) -> u64 {
        match self.robot_base {
            Some(base) => base + s.header.robot_time_ns,
            None => self.wall(s.header.publish_time_ns),
        }
    }
}

/// One channel of the recording.
#[derive(Debug, Clone)]
pub struct TopicSpec {
    /// Channel name, `/` + the service name.
    pub topic: String,
    pub type_name: String,
    /// `protobuf` (the mesh's samples, Foxglove's types) or `jsonschema` (the counters).
    pub schema_encoding: String,
    pub schema: Vec<u8>,
    /// `protobuf` or `json`.
    pub message_encoding: String,
    /// Per-cycle topics also count skipped cycles; event topics (obstacles, logs) do not.
    pub per_cycle: bool,
}

impl TopicSpec {
    /// A mesh sample, protobuf with the schema `foxglove::Encode` derives for it.
    pub fn of<T: Encode>(service: &str, per_cycle: bool) -> Self {
        TopicSpec {
            per_cycle,
            ..Self::foxglove::<T>(&format!("/{service}"))
        }
    }
    /// JSON with its JSON Schema (the recorder's own counters, once a second).
    pub fn json<T: schemars::JsonSchema>(topic: &str, type_name: &str) -> Self {
        TopicSpec {
            topic: topic.into(),
            type_name: type_name.into(),
            schema_encoding: "jsonschema".into(),
            schema: schema_of::<T>(),
            message_encoding: "json".into(),
            per_cycle: false,
        }
    }
    /// One of Foxglove's well-known types, with the `foxglove` crate's schema and encoding.
    pub fn foxglove<T: Encode>(topic: &str) -> Self {
        let s = T::get_schema().expect("every foxglove schema type has its schema");
        TopicSpec {
            topic: topic.into(),
            type_name: s.name,
            schema_encoding: s.encoding,
            schema: s.data.into_owned(),
            message_encoding: T::get_message_encoding(),
            per_cycle: false,
        }
    }
    /// `hexmesh/log` as `foxglove.Log` on `/log`.
    pub fn log() -> Self {
        Self::foxglove::<foxglove::schemas::Log>("/log")
    }
}

/// The channels a recording adds to the mesh's: its counters, the 3D view's frames and scene.
pub fn derived_specs() -> [TopicSpec; 3] {
    [
        TopicSpec::json::<RecorderStatsMessage>("/hexmesh/recorder/stats", "hexmesh.RecorderStats"),
        TopicSpec::foxglove::<foxglove::schemas::FrameTransforms>("/tf"),
        TopicSpec::foxglove::<foxglove::schemas::SceneUpdate>("/scene"),
    ]
}

/// The robot's URDF, once at the start of every file (Foxglove reads it back when seeking).
pub fn description_spec() -> TopicSpec {
    TopicSpec::json::<RobotDescription>("/robot_description", "std_msgs/String")
}

/// Each topic's counters, by topic name.
pub fn topic_stats(topics: &[TopicSpec], gaps: &[GapCounter]) -> BTreeMap<String, TopicStats> {
    topics
        .iter()
        .zip(gaps)
        .map(|(t, g)| {
            (
                t.topic.clone(),
                TopicStats {
                    messages: g.messages,
                    gaps: g.gaps,
                    missing: g.missing,
                    skipped: g.skipped,
                    restarts: g.restarts,
                },
            )
        })
        .collect()
}

/// `v` encoded into `buf` (cleared first).
pub fn encode<T: Encode>(buf: &mut Vec<u8>, v: &T) -> Result<()> {
    buf.clear();
    v.encode(buf)
        .map_err(|e| anyhow::anyhow!("encoding a Foxglove message: {e}"))
}

/// `l` as `foxglove.Log`, stamped `at` (ns since the epoch).
pub fn log_message(l: &LogLine, at: u64) -> foxglove::schemas::Log {
    foxglove::schemas::Log {
        timestamp: Some(view3d::time(at)),
        level: l.level.clamp(1, 5) as i32,
        message: l.message().to_string(),
        name: l.name().to_string(),
        file: String::new(),
        line: 0,
    }
}

/// The topic of one of the mesh's sample services, by name (`None`: not a sample service).
pub fn spec_for(service: &str) -> Option<TopicSpec> {
    let t = ipc_types::topics::topic(service)?;
    Some(ipc_types::with_sample_type!(t.kind, T => T::spec(t)))
}

/// Every sample service of the mesh, in the order a recording polls them
/// ([`ipc_types::TOPICS`]).
pub fn mesh_services() -> Vec<&'static str> {
    ipc_types::topics::names().collect()
}

/// Where the recorder writes samples: a recording or the live view.
pub trait SampleSink {
    /// The sample `v` of topic `topic`, `count` its publisher's sample count (from 1).
    fn sample<T: Encode + Sample>(&mut self, topic: usize, count: u64, v: &T) -> Result<()>;
    /// A process's log line on `/log`.
    fn log(&mut self, topic: usize, count: u64, l: &LogLine) -> Result<()>;
}

/// A mesh sample type as the recorder writes it: its channel, and a sample into a sink.
/// Every [`ipc_types::SampleKind`] has one (the dispatch in [`spec_for`] does not compile
/// otherwise).
pub trait Recorded: MeshSample + ZeroCopySend {
    /// The channel of topic `t`.
    fn spec(t: &Topic) -> TopicSpec;
    /// `self` into `sink`'s topic `topic`.
    fn write_to(&self, sink: &mut impl SampleSink, topic: usize, count: u64) -> Result<()>;
}

/// A sample type with its own schema is written as itself.
impl<T: Sample> Recorded for T {
    fn spec(t: &Topic) -> TopicSpec {
        TopicSpec::of::<T>(t.name, t.per_cycle)
    }
    fn write_to(&self, sink: &mut impl SampleSink, topic: usize, count: u64) -> Result<()> {
        sink.sample(topic, count, self)
    }
}

/// A log line is written as `foxglove.Log` on `/log`.
impl Recorded for LogLine {
    fn spec(_: &Topic) -> TopicSpec {
        TopicSpec::log()
    }
    fn write_to(&self, sink: &mut impl SampleSink, topic: usize, count: u64) -> Result<()> {
        sink.log(topic, count, self)
    }
}

/// One open file: its writer, channels and where it started.
struct Out {
    w: Writer,
    channels: Vec<u16>,
    stats_channel: u16,
    tf_channel: u16,
    scene_channel: u16,
    path: PathBuf,
    opened: Instant,
}

/// The run's recording: what is written where, and the counters.
pub struct Recording {
    out: Out,
    base: PathBuf,
    meta: Vec<(String, String)>,
    topics: Vec<TopicSpec>,
    gaps: Vec<GapCounter>,
    clock: Clock,
    join: SceneJoin,
    robot: Option<RobotModel>,
    /// `/robot_description`'s message (JSON), when there is a robot model.
    description: Option<Vec<u8>>,
    rotation: Rotation,
    files: Vec<PathBuf>,
    stats_seq: u32,
    derived_seq: u32,
    last_flush: Instant,
    buf: Vec<u8>,
}

impl Recording {
    /// Creates the first file at `path` (never overwriting: `-1`, `-2`, ... are appended).
    /// `robot`: the model the 3D view is drawn with (`None`: no `/tf` and `/scene` content).
    pub fn create(
        path: &Path,
        meta: Vec<(String, String)>,
        topics: Vec<TopicSpec>,
        clock: Clock,
        robot: Option<RobotModel>,
        rotation: Rotation,
    ) -> Result<Self> {
        let has_truth = topics
            .iter()
            .any(|t| t.topic == format!("/{}", names::TRUTH));
        let mut clock = clock;
        let description = robot
            .as_ref()
            .map(|r| serde_json::to_vec(&RobotDescription::of(r)))
            .transpose()?;
        let at = clock.log_time(None);
        let out = open_out(path, &meta, &topics, description.as_deref(), at)?;
        Ok(Recording {
            out,
            base: path.to_path_buf(),
            meta,
            gaps: vec![GapCounter::default(); topics.len()],
            topics,
            clock,
            join: SceneJoin::new(has_truth),
            robot,
            description,
            rotation,
            files: Vec::new(),
            stats_seq: 0,
            derived_seq: 0,
            last_flush: Instant::now(),
            buf: Vec::with_capacity(4096),
        })
    }

    pub fn topics(&self) -> &[TopicSpec] {
        &self.topics
    }

    /// A topic whose service appeared after the recording started (an attached recorder):
    /// its channel in the current file and every later one; its index for [`Recording::sample`].
    pub fn add_topic(&mut self, spec: TopicSpec) -> Result<usize> {
        self.out.channels.push(add_channel(&mut self.out.w, &spec)?);
        self.topics.push(spec);
        self.gaps.push(GapCounter::default());
        Ok(self.topics.len() - 1)
    }

    pub fn clock(&self) -> &Clock {
        &self.clock
    }

    /// Ends a pass over the samples: writes the 3D view's frames now complete (`last`: nothing
    /// more is coming, and no new file is started), and every second the counters, a closed
    /// chunk (a killed recorder loses at most this second) and, when due, the next file.
    pub fn end_pass(&mut self, last: bool) -> Result<()> {
        self.write_frames(last)?;
        if !last && self.last_flush.elapsed().as_secs_f64() >= 1.0 {
            self.write_stats()?;
            self.out.w.flush()?;
            // one instant for the flush and the next file's start: a file of `every_s` is
            // then due at the flush `every_s` later, not one flush after
            let now = Instant::now();
            self.last_flush = now;
            let size = std::fs::metadata(&self.out.path).map_or(0, |m| m.len());
            let open_s = now.duration_since(self.out.opened).as_secs_f64();
            if self.rotation.due(open_s, size) {
                let at = self.clock.log_time(None);
                let mut next = open_out(
                    &self.base,
                    &self.meta,
                    &self.topics,
                    self.description.as_deref(),
                    at,
                )?;
                next.opened = now;
                let done = std::mem::replace(&mut self.out, next);
                self.files.push(finish(done)?);
            }
        }
        Ok(())
    }

    /// The 3D view's frames now complete (`last`: all of them, nothing more is coming).
    fn write_frames(&mut self, last: bool) -> Result<()> {
        for p in self.join.ready(last) {
            self.derived_seq += 1;
            self.write_derived(&p)?;
        }
        Ok(())
    }

    /// Every topic's counters and the files so far.
    pub fn stats(&self) -> RecorderStats {
        RecorderStats {
            topics: topic_stats(&self.topics, &self.gaps),
            files: self
                .files
                .iter()
                .chain([&self.out.path])
                .map(|p| p.display().to_string())
                .collect(),
        }
    }

    fn write_stats(&mut self) -> Result<()> {
        self.stats_seq += 1;
        let now = self.clock.log_time(None);
        self.buf.clear();
        let stats = RecorderStatsMessage::from(&self.stats());
        serde_json::to_writer(&mut self.buf, &stats)?;
        self.write_buf(self.out.stats_channel, self.stats_seq, now, now)
    }

    /// The 3D view's frames and scene of one snapshot.
    fn write_derived(&mut self, v: &Snapshot) -> Result<()> {
        let Some(robot) = &self.robot else {
            return Ok(());
        };
        let s = &v.state;
        let (at, t) = (
            self.clock.stamp(s),
            self.clock.wall(s.header.publish_time_ns),
        );
        let (tfs, scene) = view3d::view(robot, v, at);
        encode(&mut self.buf, &tfs)?;
        self.write_buf(self.out.tf_channel, self.derived_seq, at, t)?;
        encode(&mut self.buf, &scene)?;
        self.write_buf(self.out.scene_channel, self.derived_seq, at, t)
    }

    /// `self.buf` as a message of `channel`.
    fn write_buf(
        &mut self,
        channel: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
    ) -> Result<()> {
        let h = MessageHeader {
            channel_id: channel,
            sequence,
            log_time,
            publish_time,
        };
        self.out.w.write_to_known_channel(&h, &self.buf)?;
        Ok(())
    }

    /// Writes the last frames and counters and closes the file: every file of the run.
    pub fn finish(mut self) -> Result<Vec<PathBuf>> {
        self.end_pass(true)?;
        self.write_stats()?;
        self.files.push(finish(self.out)?);
        Ok(self.files)
    }
}

impl SampleSink for Recording {
    fn sample<T: Encode + Sample>(&mut self, topic: usize, count: u64, v: &T) -> Result<()> {
        v.join(&mut self.join);
        let seq = self.topics[topic].per_cycle.then_some(v.header().seq);
        self.gaps[topic].observe(count, seq);
        encode(&mut self.buf, v)?;
        let at = self.clock.log_time(Some(v.header().robot_time_ns));
        let t = self.clock.wall(v.header().publish_time_ns);
        // the publisher's count as the sequence: a reader sees losses as sequence jumps
        self.write_buf(self.out.channels[topic], count as u32, at, t)
    }

    fn log(&mut self, topic: usize, count: u64, l: &LogLine) -> Result<()> {
        self.gaps[topic].observe(count, None);
        let t = self.clock.wall(l.header.publish_time_ns);
        let at = self.clock.log_time(None);
        encode(&mut self.buf, &log_message(l, at))?;
        self.write_buf(self.out.channels[topic], count as u32, at, t)
    }
}

/// A new file with the run's metadata and channels; `description`, the robot's URDF message,
/// written first at log time `at`.
fn open_out(
    path: &Path,
    meta: &[(String, String)],
    topics: &[TopicSpec],
    description: Option<&[u8]>,
    at: u64,
) -> Result<Out> {
    let path = next_free_path(path);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let file = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = mcap_writer(BufWriter::with_capacity(1 << 20, file))?;
    let pairs: Vec<(&str, String)> = meta.iter().map(|(k, v)| (k.as_str(), v.clone())).collect();
    w.write_metadata(&run_metadata(&pairs))?;
    let channels = topics
        .iter()
        .map(|t| add_channel(&mut w, t))
        .collect::<Result<Vec<_>>>()?;
    let [stats, tf, scene] = derived_specs();
    let (stats_channel, tf_channel, scene_channel) = (
        add_channel(&mut w, &stats)?,
        add_channel(&mut w, &tf)?,
        add_channel(&mut w, &scene)?,
    );
    if let Some(d) = description {
        let h = MessageHeader {
            channel_id: add_channel(&mut w, &description_spec())?,
            sequence: 1,
            log_time: at,
            publish_time: at,
        };
        w.write_to_known_channel(&h, d)?;
    }
    tracing::info!(output = %path.display(), "recording");
    Ok(Out {
        w,
        channels,
        stats_channel,
        tf_channel,
        scene_channel,
        path,
        opened: Instant::now(),
    })
}

fn add_channel(w: &mut Writer, t: &TopicSpec) -> Result<u16> {
    let schema = w.add_schema(&t.type_name, &t.schema_encoding, &t.schema)?;
    Ok(w.add_channel(schema, &t.topic, &t.message_encoding, &BTreeMap::new())?)
}

fn finish(mut out: Out) -> Result<PathBuf> {
    out.w.finish()?;
    let file = out.w.into_inner();
    file.into_inner().map_err(|e| e.into_error())?.sync_all()?;
    tracing::info!(output = %out.path.display(), "recording finalised");
    Ok(out.path)
}

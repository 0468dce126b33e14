//! The recorder's logic: per-topic sequence-gap counting, the join behind the 3D view
//! (`join.rs`), Foxglove's frames and scene (`foxglove.rs`), the rotation policy, JSON Schemas
//! for every sample type (Foxglove decodes `json` messages with a `jsonschema` schema), and
//! the MCAP writer set-up. `main.rs` wires them to iceoryx2 and the file.

pub mod decode;
pub mod join;
pub mod live;
pub mod recording;
pub mod view3d;

use schemars::{generate::SchemaSettings, JsonSchema};
use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};

/// Counts the samples of one topic: losses on the way (jumps in the publisher's sample count,
/// the iceoryx2 user header) apart from cycles the source skipped (jumps in `header.seq`).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct GapCounter {
    pub messages: u64,
    /// Samples lost between publisher and recorder: jumps, and the samples they skip.
    pub gaps: u64,
    pub missing: u64,
    /// Cycles the source did not publish (a late leg worker takes the newest state).
    pub skipped: u64,
    /// A publisher counting from 1 again (it restarted).
    pub restarts: u64,
    #[serde(skip)]
    last_count: Option<u64>,
    #[serde(skip)]
    last_seq: Option<u64>,
}

impl GapCounter {
    /// A sample with its publisher's `count` and, for per-cycle topics, its cycle `seq`.
    pub fn observe(&mut self, count: u64, seq: Option<u64>) {
        self.messages += 1;
        match self.last_count {
            Some(last) if count <= last => self.restarts += 1,
            Some(last) if count > last + 1 => {
                self.gaps += 1;
                self.missing += count - last - 1;
            }
            _ => {}
        }
        self.last_count = Some(count);
        if let Some(seq) = seq {
            if let Some(last) = self.last_seq {
                if seq > last + 1 {
                    self.skipped += seq - last - 1;
                }
            }
            self.last_seq = Some(seq);
        }
    }
}

pub use hexmesh_config::glob_match;

/// The recorder's counters: on `/hexmesh/recorder/stats` every second, and in its statistics
/// file at the end.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize, JsonSchema)]
pub struct RecorderStats {
    pub topics: BTreeMap<String, TopicStats>,
    pub files: Vec<String>,
}

#[derive(
    Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize, JsonSchema,
)]
pub struct TopicStats {
    pub messages: u64,
    /// Samples lost on the way to the recorder.
    pub gaps: u64,
    pub missing: u64,
    /// Cycles the source skipped, and publisher restarts.
    pub skipped: u64,
    pub restarts: u64,
}

/// [`RecorderStats`] as the `/hexmesh/recorder/stats` channel carries it: a list, not a map
/// (Foxglove's JSON-schema reader drops an object with only `additionalProperties`).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, JsonSchema)]
pub struct RecorderStatsMessage {
    pub topics: Vec<NamedTopicStats>,
    pub files: Vec<String>,
}

#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, JsonSchema)]
pub struct NamedTopicStats {
    pub topic: String,
    #[serde(flatten)]
    pub stats: TopicStats,
}

impl From<&RecorderStats> for RecorderStatsMessage {
    fn from(s: &RecorderStats) -> Self {
        RecorderStatsMessage {
            topics: s
                .topics
                .iter()
                .map(|(topic, stats)| NamedTopicStats {
                    topic: topic.clone(),
                    stats: *stats,
                })
                .collect(),
            files: s.files.clone(),
        }
    }
}

/// The robot's URDF (`hexmesh urdf`) on `/robot_description`, as ROS's `std_msgs/String`:
/// Foxglove's 3D panel draws a URDF it finds on that topic, on the recorded `/tf` frames.
#[derive(Debug, Clone, PartialEq, serde::Serialize, JsonSchema)]
pub struct RobotDescription {
    pub data: String,
}

impl RobotDescription {
    pub fn of(robot: &hexmesh_robot::RobotModel) -> Self {
        RobotDescription {
            data: hexmesh_robot::urdf::urdf(robot, "hexmesh"),
        }
    }
}

/// The recorder's statistics file (`recorder.json`; attached: its stdout).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunStats {
    #[serde(flatten)]
    pub stats: RecorderStats,
    /// Why the recording ended early (a write failed), and when, s after its start.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub failed: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub failed_at_s: Option<f64>,
}

/// When the recorder starts a new file: after `every_s` seconds or `max_bytes` bytes of the
/// current one (0: never), checked when a chunk closes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotation {
    pub every_s: f64,
    pub max_bytes: u64,
}

impl Rotation {
    /// From the command line's `--rotate-s` and `--rotate-mb` (MB of 10^6 bytes).
    pub fn new(every_s: f64, max_mb: f64) -> Self {
        Rotation {
            every_s: every_s.max(0.0),
            max_bytes: (max_mb.max(0.0) * 1e6) as u64,
        }
    }

    /// A file open for `open_s` seconds holding `bytes` is due for its successor.
    pub fn due(&self, open_s: f64, bytes: u64) -> bool {
        (self.every_s > 0.0 && open_s >= self.every_s)
            || (self.max_bytes > 0 && bytes >= self.max_bytes)
    }
}

/// `path` if it does not exist, else `stem-1.ext`, `stem-2.ext`, ...: a recording is never
/// overwritten (a restarted recorder, or the next file of a rotation, gets a new name).
pub fn next_free_path(path: &Path) -> PathBuf {
    if !path.exists() {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .unwrap_or_default()
        .to_string_lossy()
        .to_string();
    let ext = path.extension().map(|e| e.to_string_lossy().to_string());
    (1..)
        .map(|i| {
            let name = match &ext {
                Some(e) => format!("{stem}-{i}.{e}"),
                None => format!("{stem}-{i}"),
            };
            path.with_file_name(name)
        })
        .find(|p| !p.exists())
        .expect("some index is free")
}

/// A self-contained (inlined) JSON Schema for a sample type.
pub fn schema_of<T: JsonSchema>() -> Vec<u8> {
    let settings = SchemaSettings::draft07().with(|s| s.inline_subschemas = true);
    let schema = settings.into_generator().into_root_schema_for::<T>();
    serde_json::to_vec(&schema).expect("schema serialises")
}

/// zstd level of the chunks: 1 (the fast strategy). On the protobuf samples level 3 wrote 6 %
/// fewer bytes for half as much again recorder CPU, and lost twice as many samples at ten
/// times the mesh's rate (docs/results/2026-12-15-foxglove-live.md).
pub const ZSTD_LEVEL: u32 = 1;

/// An MCAP writer with zstd chunks and message indexes (16 bytes a message, uncompressed, an
/// eighth to a sixth of the file; Foxglove 1.48 refuses chunks without them).
pub fn mcap_writer<W: Write + Seek>(w: W) -> mcap::McapResult<mcap::Writer<W>> {
    mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(ZSTD_LEVEL)
        .chunk_size(Some(4 << 20))
        .profile("")
        .library(concat!("hexmesh-recorder ", env!("CARGO_PKG_VERSION")))
        .create(w)
}

/// Run metadata written as the `hexmesh.run` metadata record.
pub fn run_metadata(pairs: &[(&str, String)]) -> mcap::records::Metadata {
    mcap::records::Metadata {
        name: "hexmesh.run".into(),
        metadata: pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect::<BTreeMap<_, _>>(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn globs_and_free_paths() {
        assert!(glob_match(
            "hexmesh/ctrl/leg/*/command",
            "hexmesh/ctrl/leg/3/command"
        ));
        assert!(glob_match("*", "x"));
        assert!(glob_match("hexmesh/*", "hexmesh/robot/state"));
        assert!(!glob_match("hexmesh/plan/*", "hexmesh/robot/state"));
        assert!(!glob_match("hexmesh/robot/state", "hexmesh/robot/state2"));
        let d = std::env::temp_dir().join(format!("hexmesh-free-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("run.mcap");
        assert_eq!(next_free_path(&p), p);
        std::fs::write(&p, b"x").unwrap();
        std::fs::write(d.join("run-1.mcap"), b"x").unwrap();
        assert_eq!(next_free_path(&p), d.join("run-2.mcap"));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn gaps_are_counted() {
        let mut g = GapCounter::default();
        // counts 1 2 3 7 8 | restart 1 2; cycles skip 10 -> 12 once
        for (c, s) in [
            (1, 10),
            (2, 12),
            (3, 13),
            (7, 17),
            (8, 18),
            (1, 19),
            (2, 20),
        ] {
            g.observe(c, Some(s));
        }
        assert_eq!((g.messages, g.gaps, g.missing, g.restarts), (7, 1, 3, 1));
        assert_eq!(g.skipped, 1 + 3);
    }

    #[test]
    fn schemas_are_inlined_objects() {
        let s: serde_json::Value =
            serde_json::from_slice(&schema_of::<RecorderStatsMessage>()).unwrap();
        assert_eq!(s["type"], "object");
        assert!(!String::from_utf8(schema_of::<RecorderStatsMessage>())
            .unwrap()
            .contains("$ref"));
    }

    /// A sample written as protobuf with its derived schema reads back, by that schema, as
    /// the same sample.
    #[test]
    fn a_written_file_reads_back() {
        let spec = recording::TopicSpec::of::<ipc_types::LegCommand>("x", true);
        let mut sent = ipc_types::LegCommand::default();
        (sent.header.seq, sent.q_target, sent.force_measured) = (7, [0.1, -0.0, 2.5], 1234.5);
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap_writer(&mut buf).unwrap();
            let sid = w
                .add_schema(&spec.type_name, &spec.schema_encoding, &spec.schema)
                .unwrap();
            let cid = w
                .add_channel(sid, &spec.topic, &spec.message_encoding, &BTreeMap::new())
                .unwrap();
            let mut msg = Vec::new();
            recording::encode(&mut msg, &sent).unwrap();
            let h = mcap::records::MessageHeader {
                channel_id: cid,
                sequence: 1,
                log_time: 5,
                publish_time: 5,
            };
            w.write_to_known_channel(&h, &msg).unwrap();
            w.finish().unwrap();
        }
        let bytes = buf.into_inner();
        let n = mcap::MessageStream::new(&bytes).unwrap().count();
        assert_eq!(n, 1);
        let m = mcap::MessageStream::new(&bytes)
            .unwrap()
            .next()
            .unwrap()
            .unwrap();
        let v = decode::Decoder::default().value(&m).unwrap();
        let back: ipc_types::LegCommand = serde_json::from_value(v).unwrap();
        assert_eq!(back, sent);
        assert!(back.q_target[1].is_sign_negative(), "-0.0 kept");
    }

    /// The vendored mcap feeds zstd in 128 KiB batches (third_party/README.md): every message
    /// reads back byte for byte and by its index, across batch edges, messages larger than a
    /// batch, chunk closes (`flush`) and empty chunks, and the chunks' CRCs check.
    #[test]
    fn batched_chunks_read_back_whole() {
        let mut buf = std::io::Cursor::new(Vec::new());
        let mut sent = Vec::new();
        {
            let mut w = mcap_writer(&mut buf).unwrap();
            let sid = w.add_schema("x", "", &[]).unwrap();
            let cid = w.add_channel(sid, "/x", "raw", &BTreeMap::new()).unwrap();
            let mut x = 0x9e37_79b9_u32;
            for i in 0..3000u32 {
                // sizes 0 to ~4 KiB, and a message over a batch every 500
                let len = if i % 500 == 7 {
                    300_000
                } else {
                    (i * 37 % 4100) as usize
                };
                let data: Vec<u8> = (0..len)
                    .map(|_| {
                        x ^= x << 13;
                        x ^= x >> 17;
                        x ^= x << 5;
                        (x % 7) as u8 // compressible, not constant
                    })
                    .collect();
                let h = mcap::records::MessageHeader {
                    channel_id: cid,
                    sequence: i,
                    log_time: u64::from(i),
                    publish_time: u64::from(i),
                };
                w.write_to_known_channel(&h, &data).unwrap();
                if i % 1000 == 999 {
                    w.flush().unwrap();
                    w.flush().unwrap();
                }
                sent.push(data);
            }
            w.finish().unwrap();
        }
        let bytes = buf.into_inner();
        let crcs = mcap::read::Options::ValidateChunkCrcs.into();
        let back: Vec<_> = mcap::MessageStream::new_with_options(&bytes, crcs)
            .unwrap()
            .map(|m| m.unwrap())
            .collect();
        assert_eq!(back.len(), sent.len());
        for (i, (m, d)) in back.iter().zip(&sent).enumerate() {
            assert_eq!(m.sequence as usize, i);
            assert_eq!(&m.data[..], &d[..], "message {i}");
        }
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(
            summary.chunk_indexes.len() >= 3,
            "one chunk per flush at least"
        );
        let mut indexed = 0;
        for c in &summary.chunk_indexes {
            for (_, entries) in summary.read_message_indexes(&bytes, c).unwrap() {
                for (k, e) in entries.iter().enumerate() {
                    // each seek decompresses its chunk: a sample of them
                    if k % 50 == 0 {
                        let m = summary.seek_message(&bytes, c, e).unwrap();
                        assert_eq!(&m.data[..], &sent[m.sequence as usize][..]);
                    }
                    indexed += 1;
                }
            }
        }
        assert_eq!(indexed, sent.len());
    }

    #[test]
    fn rotation_by_time_or_size_and_never_by_default() {
        let never = Rotation::new(0.0, 0.0);
        assert!(!never.due(1e9, u64::MAX));
        let by_time = Rotation::new(10.0, 0.0);
        assert!(!by_time.due(9.9, u64::MAX) && by_time.due(10.0, 0));
        let by_size = Rotation::new(0.0, 2.5);
        assert!(!by_size.due(1e9, 2_499_999) && by_size.due(0.0, 2_500_000));
        assert!(!Rotation::new(-1.0, -1.0).due(1e9, u64::MAX));
    }
}

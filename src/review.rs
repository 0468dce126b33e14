//! `hexmesh review FILE.mcap`: a quick verdict on a recording, PNG plots a person would rather
//! look at than read, and the recovery of a recording whose writer was killed.
//!
//! A file without a summary section (the recorder was killed) is read as far as its last
//! complete chunk; `--recover` writes those messages, their schemas, channels and metadata to
//! a valid file. A file that is no MCAP at all is refused with exit code 2.

use crate::plot::{figure, Panel, Series};
use anyhow::{Context, Result};
use ipc_types::{
    names, phase, GroundTruth, IoStats, LegCommand, RobotState, TerrainEstimate, LEGS,
};
use recorder::GapCounter;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct ReviewArgs {
    /// The recording.
    pub file: PathBuf,
    /// Write PNG plots (force tracking per leg, torso attitude, NESM, energy) here.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Rewrite a truncated recording into a valid one (`--output`, default FILE-recovered.mcap).
    #[arg(long)]
    pub recover: bool,
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// Write the summary as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// A file that cannot be reviewed: exit code 2.
#[derive(Debug)]
pub struct BadFile(pub String);

impl std::fmt::Display for BadFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for BadFile {}

#[derive(Debug, Default, Serialize)]
pub struct TopicSummary {
    /// Messages, and samples lost between publisher and file (jumps in the MCAP sequence, the
    /// publisher's sample count) or skipped by the source (jumps in `header.seq`): counted as
    /// the recorder counts them.
    #[serde(flatten)]
    pub counts: GapCounter,
    /// Per second of robot time (of recorded time when there is no robot state).
    pub rate_hz: f64,
}

#[derive(Debug, Default, Serialize)]
pub struct Review {
    pub file: String,
    /// False when the file had no summary section (its writer did not finish).
    pub complete: bool,
    /// Why reading stopped early, if it did.
    pub truncated_at: Option<String>,
    pub messages: u64,
    /// Messages whose payload did not decode (counted, skipped).
    pub undecodable: u64,
    /// Log time of the first and last message read, ns since the epoch.
    pub first_log_ns: u64,
    pub last_log_ns: u64,
    pub duration_s: f64,
    pub robot_s: f64,
    pub topics: BTreeMap<String, TopicSummary>,
    pub metadata: BTreeMap<String, String>,
    pub cycles: u64,
    /// Commands the robot reported missed (its own deadline count) at the end.
    pub deadline_misses: u64,
    pub held_leg_cycles: u64,
    pub rejected_datagrams: u64,
    pub can_errors: u64,
    /// sensor-io's state-to-command collection time, us.
    pub collect_us_p50: f64,
    pub collect_us_p99: f64,
    pub collect_us_max: f64,
    /// Runs of 50 or more cycles without a leg's command (a worker restarted or stalled).
    pub leg_outages: Vec<u64>,
    pub distance_m: Option<f64>,
    pub energy_j: Option<f64>,
    pub strides: Option<u32>,
    /// The plant's meter over the last complete stride (LF touch-down to touch-down), J.
    pub last_stride_energy_j: Option<f64>,
    /// That stride as the paper measures energy: per step, mean power, cost of transport
    /// (the recorded launch file's step time and robot).
    pub stride_energy: Option<hexsim::stats::StrideEnergy>,
    /// The pump's energy by where it went, J (`ipc_types::budget`).
    pub energy_budget_j: Option<[f64; 6]>,
    /// RMS of desired minus measured foot force over support-phase commands, per leg, N.
    pub force_rms_per_leg: Vec<f64>,
    /// Largest torso tilt after the robot stood up (ground truth), deg.
    pub max_tilt_deg: Option<f64>,
    /// Smallest valid NESM once the robot stood on six feet, m.
    pub min_nesm_m: Option<f64>,
    /// How the feet met the ground (ground truth, the recorded terrain and each leg's phase):
    /// loaded swing feet, feet at the friction limit, dragged stances.
    pub feet: Option<hexsim::feet::FootStats>,
    /// The estimated NESM against the truth's support set (runs with a plant's truth).
    pub margin: Option<hexsim::margin::MarginStats>,
}

type Trace = Vec<(f64, f64)>;

/// Plot data, every 10th cycle.
#[derive(Default)]
pub struct Traces {
    force: [(Trace, Trace); LEGS],
    rpy: [Vec<(f64, f64)>; 2],
    slope: [Vec<(f64, f64)>; 2],
    nesm: Vec<(f64, f64)>,
    clearance: Vec<(f64, f64)>,
    energy: Vec<(f64, f64)>,
    pressure: Vec<(f64, f64)>,
}

/// Robot time between two plotted points, ns (100 Hz).
const PLOT_EVERY_NS: u64 = 10_000_000;
/// A leg without commands this long had an outage, ns.
const OUTAGE_NS: u64 = 50_000_000;

fn bad(file: &Path, why: impl std::fmt::Display) -> anyhow::Error {
    BadFile(format!("{}: {why}", file.display())).into()
}

/// Largest chunk a reader here decompresses (a hexmesh chunk holds about 1 s: tens of MB).
const MAX_CHUNK_BYTES: u64 = 256 << 20;

fn read_file(file: &Path) -> Result<Vec<u8>> {
    let mut data = std::fs::read(file).map_err(|e| bad(file, e))?;
    if data.len() < 8 || &data[..8] != mcap::MAGIC {
        return Err(bad(file, "not an MCAP file (no MCAP magic)"));
    }
    let sound = sound_prefix(&data);
    if sound < data.len() {
        tracing::warn!(
            file = %file.display(),
            "damaged from byte {sound} of {}: read up to there",
            data.len()
        );
        data.truncate(sound);
    }
    Ok(data)
}

/// The messages of an MCAP file in file order, as `mcap::MessageStream` gives them, but with
/// every record's length (inside chunks too) checked against [`MAX_CHUNK_BYTES`] before
/// anything is allocated for it, and chunk CRCs checked: mcap 0.26's `MessageStream` sets no
/// record length limit, so a damaged length inside a chunk made it allocate exabytes.
pub fn messages(data: &[u8]) -> impl Iterator<Item = Result<mcap::Message<'static>>> + '_ {
    use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
    use std::sync::Arc;
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(MAX_CHUNK_BYTES as usize),
    );
    let mut buf = data;
    let mut schemas: BTreeMap<u16, Arc<mcap::Schema<'static>>> = BTreeMap::new();
    let mut channels: BTreeMap<u16, Arc<mcap::Channel<'static>>> = BTreeMap::new();
    let mut done = false;
    std::iter::from_fn(move || {
        while !done {
            let rec = match reader.next_event()? {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = need.min(buf.len());
                    reader.insert(n).copy_from_slice(&buf[..n]);
                    reader.notify_read(n);
                    buf = &buf[n..];
                    continue;
                }
                Ok(LinearReadEvent::Record { data, opcode }) => mcap::parse_record(opcode, data),
                Err(e) => Err(e),
            };
            let rec = match rec {
                Ok(r) => r,
                Err(e) => {
                    done = true;
                    return Some(Err(anyhow::anyhow!("{e}")));
                }
            };
            match rec {
                mcap::records::Record::Schema { header, data } => {
                    schemas.insert(
                        header.id,
                        Arc::new(mcap::Schema {
                            id: header.id,
                            name: header.name,
                            encoding: header.encoding,
                            data: std::borrow::Cow::Owned(data.into_owned()),
                        }),
                    );
                }
                mcap::records::Record::Channel(c) => {
                    channels.insert(
                        c.id,
                        Arc::new(mcap::Channel {
                            id: c.id,
                            topic: c.topic,
                            schema: schemas.get(&c.schema_id).cloned(),
                            message_encoding: c.message_encoding,
                            metadata: c.metadata,
                        }),
                    );
                }
                mcap::records::Record::Message { header, data } => {
                    let Some(channel) = channels.get(&header.channel_id).cloned() else {
                        done = true;
                        return Some(Err(anyhow::anyhow!(
                            "a message on channel {} before that channel",
                            header.channel_id
                        )));
                    };
                    return Some(Ok(mcap::Message {
                        channel,
                        sequence: header.sequence,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: std::borrow::Cow::Owned(data.into_owned()),
                    }));
                }
                // the summary section repeats schemas and channels: the messages are over
                mcap::records::Record::DataEnd(_) => done = true,
                _ => {}
            }
        }
        None
    })
}

/// How many bytes from the start of an MCAP file hold whole records whose lengths fit in the
/// file (and whose chunks decompress to at most [`MAX_CHUNK_BYTES`], with every inner length
/// inside the chunk): the readers get only those, so that no length read from a damaged
/// file makes them allocate more than the file holds, or read past its end.
pub fn sound_prefix(data: &[u8]) -> usize {
    let u64_at = |b: &[u8], at: usize| -> Option<u64> {
        Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
    };
    let u32_at = |b: &[u8], at: usize| -> Option<u32> {
        Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
    };
    if data.len() < 8 {
        return 0;
    }
    let mut at = 8;
    while at < data.len() {
        if data.len() - at == 8 && data[at..] == *mcap::MAGIC {
            return data.len();
        }
        let Some(len) = u64_at(data, at + 1) else {
            return at;
        };
        let body = at + 9;
        if len > (data.len() - body.min(data.len())) as u64 {
            return at;
        }
        let end = body + len as usize;
        if data[at] == 0x06 {
            // chunk: start, end time, uncompressed size, crc, compression, records
            let rec = &data[body..end];
            let ok = (|| {
                let size = u64_at(rec, 16)?;
                let clen = u32_at(rec, 28)? as usize;
                let rlen_at = 32usize.checked_add(clen)?;
                let rlen = u64_at(rec, rlen_at)?;
                let fits = rlen <= (rec.len().saturating_sub(rlen_at + 8)) as u64;
                (size <= MAX_CHUNK_BYTES && fits).then_some(())
            })();
            if ok.is_none() {
                return at;
            }
        }
        at = end;
    }
    at
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    hexmesh_stats::quantile(v, q).unwrap_or(0.0)
}

/// Reads every message it can; stops at the first damaged or missing part.
pub fn review(file: &Path, traces: Option<&mut Traces>) -> Result<Review> {
    let data = read_file(file)?;
    let complete = matches!(mcap::Summary::read(&data), Ok(Some(_)));
    let mut r = Review {
        file: file.display().to_string(),
        complete,
        ..Default::default()
    };
    let run = run_files(&data, file, &mut r)?;
    let mut pass = Pass::new(traces, run.terrain.as_ref());
    let mut decoder = recorder::decode::Decoder::default();
    for m in messages(&data) {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                r.truncated_at = Some(e.to_string());
                break;
            }
        };
        r.messages += 1;
        pass.first_log = pass.first_log.min(m.log_time);
        pass.last_log = pass.last_log.max(m.log_time);
        let topic = m.channel.topic.clone();
        let t = r.topics.entry(topic.clone()).or_default();
        // the mesh's samples (the 3D view and the logs are Foxglove's, not read here)
        let value = if topic.starts_with("/hexmesh/") {
            decoder.value(&m).ok()
        } else {
            None
        };
        let seq = value.as_ref().and_then(|v| v["header"]["seq"].as_u64());
        // event topics (obstacles, recorder stats) count messages only
        let per_cycle = topic.strip_prefix('/') != Some(names::OBSTACLES)
            && !topic.starts_with("/hexmesh/recorder");
        t.counts
            .observe(m.sequence as u64, seq.filter(|_| per_cycle));
        // a message that does not decode (a damaged chunk without a CRC) is counted and
        // skipped; the rest of the file is still read
        macro_rules! decode {
            ($t:ty) => {
                match value.as_ref().map(<$t as serde::Deserialize>::deserialize) {
                    Some(Ok(v)) => v,
                    _ => {
                        r.undecodable += 1;
                        continue;
                    }
                }
            };
        }
        match topic.strip_prefix('/').unwrap_or("") {
            names::ROBOT_STATE => pass.robot_state(&mut r, &decode!(RobotState)),
            names::IO_STATS => pass.io_stats(&mut r, &decode!(IoStats)),
            names::EST_TERRAIN => pass.estimate(&mut r, &decode!(TerrainEstimate)),
            names::TRUTH => pass.truth(&mut r, &decode!(GroundTruth)),
            t if names::LEG_COMMAND.contains(&t) => pass.command(&mut r, &decode!(LegCommand)),
            _ => {}
        }
    }
    pass.finish(&mut r);
    // the step time and the weight of the recorded run
    let step_time = run
        .launch
        .and_then(|t| t.parse::<toml::Table>().ok())
        .and_then(|t| t.get("planner")?.get("step_time_s")?.as_float());
    let weight = run
        .robot
        .and_then(|t| hexmesh_robot::RobotModel::from_str("robot.toml", &t).ok())
        .map(|m| m.weight());
    if let (Some(step), Some(weight)) = (step_time, weight) {
        let (j, s, d) = pass.last_stride;
        r.stride_energy = hexsim::stats::StrideEnergy::new(j, s, d, weight, step);
    }
    Ok(r)
}

/// The run's files as its metadata holds them (`hexmesh.run`).
struct RunFiles {
    launch: Option<String>,
    robot: Option<String>,
    terrain: Option<hexsim::terrain::Terrain>,
}

/// Reads the run's metadata: its files, and the keys the review shows into `r`.
fn run_files(data: &[u8], file: &Path, r: &mut Review) -> Result<RunFiles> {
    let mut run = RunFiles {
        launch: None,
        robot: None,
        terrain: None,
    };
    let opts = enumset::enum_set!(
        mcap::read::Options::IgnoreEndMagic | mcap::read::Options::ValidateChunkCrcs
    );
    for rec in mcap::read::LinearReader::new_with_options(data, opts).map_err(|e| bad(file, e))? {
        match rec {
            Ok(mcap::records::Record::Metadata(m)) if m.name == "hexmesh.run" => {
                for (k, v) in m.metadata {
                    match k.as_str() {
                        "launch" => run.launch = Some(v.clone()),
                        "robot" => run.robot = Some(v.clone()),
                        "terrain" => {
                            run.terrain =
                                hexsim::terrain::Terrain::from_str("terrain.toml", &v).ok()
                        }
                        _ => {}
                    }
                    if matches!(
                        k.as_str(),
                        "seed" | "clock" | "version" | "launch_file" | "terrain_file"
                    ) {
                        r.metadata.insert(k, v);
                    }
                }
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    Ok(run)
}

/// What one pass over a recording's messages gathers, sample type by sample type.
struct Pass<'a> {
    traces: Option<&'a mut Traces>,
    terrain: Option<&'a hexsim::terrain::Terrain>,
    first_log: u64,
    last_log: u64,
    robot_t: (u64, u64),
    collect: Vec<f64>,
    force: [(f64, u64); LEGS],
    last_cmd: [Option<u64>; LEGS],
    last_stride: (f64, f64, f64),
    // plotted points: estimates, truths, each leg's commands
    plot: [recorder::join::Every; 2 + LEGS],
    start_x: Option<f64>,
    stood: bool,
    est_stood: bool,
    max_tilt: Option<f64>,
    phases: [Option<u32>; LEGS],
    feet: Option<hexsim::feet::FootStats>,
    margin: hexsim::margin::MarginStats,
}

impl<'a> Pass<'a> {
    fn new(traces: Option<&'a mut Traces>, terrain: Option<&'a hexsim::terrain::Terrain>) -> Self {
        Pass {
            traces,
            terrain,
            first_log: u64::MAX,
            last_log: 0,
            robot_t: (u64::MAX, 0),
            collect: Vec::new(),
            force: [(0.0, 0); LEGS],
            last_cmd: [None; LEGS],
            last_stride: (0.0, 0.0, 0.0),
            plot: [recorder::join::Every::new(PLOT_EVERY_NS); 2 + LEGS],
            start_x: None,
            stood: false,
            est_stood: false,
            max_tilt: None,
            phases: [None; LEGS],
            feet: terrain.map(|_| hexsim::feet::FootStats::default()),
            margin: hexsim::margin::MarginStats::default(),
        }
    }

    fn robot_state(&mut self, r: &mut Review, s: &RobotState) {
        r.cycles += 1;
        r.deadline_misses = s.robot_missed_commands as u64;
        self.robot_t = (
            self.robot_t.0.min(s.header.robot_time_ns),
            self.robot_t.1.max(s.header.robot_time_ns),
        );
    }

    fn io_stats(&mut self, r: &mut Review, s: &IoStats) {
        r.held_leg_cycles = s.held.iter().sum();
        r.rejected_datagrams = s.rejected.iter().sum();
        r.can_errors = s.can_rejected.iter().sum();
        self.collect.push(s.collect_ns as f64 / 1e3);
    }

    fn estimate(&mut self, r: &mut Review, s: &TerrainEstimate) {
        // standing: all six feet down and the torso clear of the ground (eq. 7-10)
        if s.contact_mask == 0b11_1111 && s.plane_valid == 1 && s.clearance > 0.15 {
            self.est_stood = true;
        }
        self.margin
            .estimate(s.header.seq, (s.nesm_valid == 1).then_some(s.nesm));
        if s.nesm_valid == 1 && self.est_stood {
            r.min_nesm_m = Some(r.min_nesm_m.map_or(s.nesm, |v| v.min(s.nesm)));
        }
        if let Some(tr) = self.traces.as_deref_mut() {
            if self.plot[0].take(s.header.robot_time_ns) {
                let x = s.header.robot_time_ns as f64 * 1e-9;
                if s.nesm_valid == 1 {
                    tr.nesm.push((x, s.nesm));
                }
                if s.plane_valid == 1 {
                    tr.clearance.push((x, s.clearance));
                }
            }
        }
    }

    fn truth(&mut self, r: &mut Review, s: &GroundTruth) {
        let x0 = *self.start_x.get_or_insert(s.position[0]);
        r.distance_m = Some(s.position[0] - x0);
        r.energy_j = Some(s.energy);
        r.last_stride_energy_j = Some(s.stride_energy);
        r.energy_budget_j = Some(s.energy_budget);
        self.last_stride = (s.stride_energy, s.stride_time, s.stride_distance);
        r.strides = Some(s.strides);
        self.stood |= s.standing();
        self.margin.truth(s.header.seq, s, self.stood);
        if let (Some(f), Some(t)) = (self.feet.as_mut(), self.terrain) {
            f.observe(s, &self.phases, t);
        }
        if self.stood {
            let tilt = s.tilt_deg();
            self.max_tilt = Some(self.max_tilt.map_or(tilt, |m| m.max(tilt)));
        }
        if let Some(tr) = self.traces.as_deref_mut() {
            if self.plot[1].take(s.header.robot_time_ns) {
                let x = s.header.robot_time_ns as f64 * 1e-9;
                for k in 0..2 {
                    tr.rpy[k].push((x, s.rpy[k].to_degrees()));
                }
                tr.slope[0].push((x, s.slope_roll.to_degrees()));
                tr.slope[1].push((x, s.slope_pitch.to_degrees()));
                tr.energy.push((x, s.energy / 1e3));
                tr.pressure.push((x, s.supply_pressure / 1e6));
            }
        }
    }

    fn command(&mut self, r: &mut Review, c: &LegCommand) {
        let l = c.leg as usize;
        if l >= LEGS {
            return;
        }
        if let Some(prev) = self.last_cmd[l] {
            if c.header.robot_time_ns >= prev + OUTAGE_NS {
                r.leg_outages.push(l as u64);
            }
        }
        self.last_cmd[l] = Some(c.header.robot_time_ns);
        self.phases[l] = Some(c.phase);
        if c.phase == phase::SUPPORT {
            let e = c.force_desired - c.force_measured;
            self.force[l].0 += e * e;
            self.force[l].1 += 1;
        }
        if let Some(tr) = self.traces.as_deref_mut() {
            if self.plot[2 + l].take(c.header.robot_time_ns) {
                let x = c.header.robot_time_ns as f64 * 1e-9;
                tr.force[l].0.push((x, c.force_desired / 1e3));
                tr.force[l].1.push((x, c.force_measured / 1e3));
            }
        }
    }

    /// The pass's figures into `r`: durations, rates, collect times, force tracking, tilt,
    /// margins and feet.
    fn finish(&mut self, r: &mut Review) {
        if r.messages > 0 {
            r.duration_s = (self.last_log - self.first_log) as f64 * 1e-9;
            (r.first_log_ns, r.last_log_ns) = (self.first_log, self.last_log);
        }
        if self.robot_t.1 >= self.robot_t.0 && r.cycles > 0 {
            r.robot_s = (self.robot_t.1 - self.robot_t.0) as f64 * 1e-9;
        }
        // rates per second of robot time (lockstep runs faster or slower than the wall clock)
        let per = if r.robot_s > 0.0 {
            r.robot_s
        } else {
            r.duration_s
        };
        for t in r.topics.values_mut() {
            if per > 0.0 {
                t.rate_hz = t.counts.messages as f64 / per;
            }
        }
        r.collect_us_p50 = percentile(&mut self.collect, 0.5);
        r.collect_us_p99 = percentile(&mut self.collect, 0.99);
        r.collect_us_max = self.collect.last().copied().unwrap_or(0.0);
        r.force_rms_per_leg = self
            .force
            .iter()
            .map(|(e, n)| if *n > 0 { (e / *n as f64).sqrt() } else { 0.0 })
            .collect();
        r.max_tilt_deg = self.max_tilt;
        let margin = &mut self.margin;
        if margin.cycles + margin.undefined_one_side > 0 {
            margin.finish();
            r.margin = Some(margin.clone());
        }
        r.feet = self.feet.take().map(|mut f| {
            f.finish();
            f
        });
    }
}

impl Review {
    pub fn human(&self) -> String {
        let mut o = String::new();
        let mut line = |l: String| {
            o.push_str(&l);
            o.push('\n');
        };
        line(format!("── hexmesh review: {} ──", self.file));
        if !self.complete {
            line(format!(
                "warning:   no summary section (the recorder did not finish); read up to {}{}",
                self.truncated_at
                    .as_deref()
                    .unwrap_or("the last complete chunk"),
                "; `hexmesh review --recover` writes a valid copy"
            ));
        }
        if self.complete && self.truncated_at.is_some() {
            line(format!(
                "warning:   damaged: read {} messages, then {}",
                self.messages,
                self.truncated_at.as_deref().unwrap_or("")
            ));
        }
        if self.undecodable > 0 {
            line(format!(
                "warning:   {} messages did not decode and were skipped",
                self.undecodable
            ));
        }
        let meta: Vec<String> = self
            .metadata
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect();
        line(format!("run:       {}", meta.join(", ")));
        line(format!(
            "duration:  {:.2} s recorded, {:.3} s robot time, {} messages, {} cycles",
            self.duration_s, self.robot_s, self.messages, self.cycles
        ));
        line("topics:    (rates per second of robot time)".into());
        for (k, t) in &self.topics {
            line(format!(
                "  {k:<34} {:>8} msgs {:>9.1} Hz  lost {} in {} gaps, {} cycles skipped by the source{}",
                t.counts.messages,
                t.rate_hz,
                t.counts.missing,
                t.counts.gaps,
                t.counts.skipped,
                if t.counts.restarts > 0 { format!(", {} publisher restarts", t.counts.restarts) } else { String::new() }
            ));
        }
        line(format!(
            "cycles:    deadline misses {}   held leg-cycles {}   rejected datagrams {}   CAN problems {}   leg outages {:?}",
            self.deadline_misses, self.held_leg_cycles, self.rejected_datagrams, self.can_errors, self.leg_outages
        ));
        line(format!(
            "collect:   state in -> command out p50 {:.0} us  p99 {:.0} us  max {:.0} us",
            self.collect_us_p50, self.collect_us_p99, self.collect_us_max
        ));
        let opt = |v: Option<f64>, unit: &str, scale: f64, prec: usize| {
            v.map_or("n/a".to_string(), |v| {
                format!("{:.prec$} {unit}", v * scale)
            })
        };
        line(format!(
            "robot:     walked {}   max tilt {}   min NESM {}",
            opt(self.distance_m, "m", 1.0, 2),
            opt(self.max_tilt_deg, "deg", 1.0, 2),
            opt(self.min_nesm_m, "m", 1.0, 3)
        ));
        line(format!(
            "energy:    {} in {} strides (stand-up included), last stride {}",
            opt(self.energy_j, "kJ", 1e-3, 1),
            self.strides.map_or("n/a".into(), |s| s.to_string()),
            opt(self.last_stride_energy_j, "kJ", 1e-3, 1)
        ));
        if let Some(e) = &self.stride_energy {
            line(format!(
                "           last stride {:.2} s over {:.2} m: {:.1} kW, {:.1} kJ per step, cost of transport {:.2}",
                e.stride_s,
                e.distance_m,
                e.mean_power_w / 1e3,
                e.step_j / 1e3,
                e.cost_of_transport
            ));
        }
        if let (Some(b), Some(total)) = (self.energy_budget_j, self.energy_j.filter(|e| *e > 0.0)) {
            let b = hexsim::stats::budget_parts(&b, total);
            line(format!("budget:    by flow: {}", b[..3].join(", ")));
            line(format!("           by pressure: {}", b[3..].join(", ")));
        }
        let per: Vec<String> = self
            .force_rms_per_leg
            .iter()
            .zip(hexmesh_robot::LEG_NAMES)
            .map(|(v, n)| format!("{n} {v:.0}"))
            .collect();
        line(format!(
            "force:     RMS error in support, N: {}",
            per.join("  ")
        ));
        if let Some(f) = &self.feet {
            line(format!("feet:      {}", f.human()));
        }
        if let Some(m) = &self.margin {
            line(format!("margin:    {}", m.human()));
        }
        o
    }
}

fn plots(dir: &Path, tr: &Traces) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let s = |name: &str, colour: usize, points: &[(f64, f64)]| Series {
        name: name.into(),
        colour,
        points: points.to_vec(),
    };
    let mut out = Vec::new();
    let p = dir.join("force-tracking.png");
    let panels: Vec<Panel> = (0..LEGS)
        .map(|l| Panel {
            y_label: format!("{} foot force, kN", hexmesh_robot::LEG_NAMES[l]),
            series: vec![
                s("desired", 0, &tr.force[l].0),
                s("measured", 1, &tr.force[l].1),
            ],
        })
        .collect();
    figure(&p, "Force tracking per leg (Fig. 16)", "t, s", &panels)?;
    out.push(p);
    let p = dir.join("attitude.png");
    figure(
        &p,
        "Torso attitude (ground truth)",
        "t, s",
        &[
            Panel {
                y_label: "roll, deg".into(),
                series: vec![s("torso", 2, &tr.rpy[0]), s("ground", 0, &tr.slope[0])],
            },
            Panel {
                y_label: "pitch, deg".into(),
                series: vec![s("torso", 2, &tr.rpy[1]), s("ground", 0, &tr.slope[1])],
            },
        ],
    )?;
    out.push(p);
    let p = dir.join("stability.png");
    figure(
        &p,
        "Stability margin and torso clearance (estimator)",
        "t, s",
        &[
            Panel {
                y_label: "NESM, m".into(),
                series: vec![s("NESM", 3, &tr.nesm)],
            },
            Panel {
                y_label: "clearance, m".into(),
                series: vec![s("torso above the fitted plane", 4, &tr.clearance)],
            },
        ],
    )?;
    out.push(p);
    let p = dir.join("energy.png");
    figure(
        &p,
        "Hydraulic energy (pump)",
        "t, s",
        &[
            Panel {
                y_label: "energy, kJ".into(),
                series: vec![s("delivered", 5, &tr.energy)],
            },
            Panel {
                y_label: "supply pressure, MPa".into(),
                series: vec![s("pump", 1, &tr.pressure)],
            },
        ],
    )?;
    out.push(p);
    Ok(out)
}

/// Writes the readable part of `file` (schemas, channels, messages, metadata) as a complete
/// MCAP; returns the number of messages.
pub fn recover(file: &Path, out: &Path) -> Result<u64> {
    let data = read_file(file)?;
    let opts = enumset::enum_set!(
        mcap::read::Options::IgnoreEndMagic | mcap::read::Options::ValidateChunkCrcs
    );
    let f = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library(concat!(
            "hexmesh-review --recover ",
            env!("CARGO_PKG_VERSION")
        ))
        .create(std::io::BufWriter::new(f))?;
    for rec in mcap::read::LinearReader::new_with_options(&data, opts).map_err(|e| bad(file, e))? {
        match rec {
            Ok(mcap::records::Record::Metadata(m)) => w.write_metadata(&m)?,
            Ok(_) => {}
            Err(_) => break,
        }
    }
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut n = 0;
    for m in messages(&data) {
        let Ok(m) = m else { break };
        let id = match channels.get(&m.channel.id) {
            Some(id) => *id,
            None => {
                let schema = match &m.channel.schema {
                    Some(s) => w.add_schema(&s.name, &s.encoding, &s.data)?,
                    None => 0,
                };
                let id = w.add_channel(
                    schema,
                    &m.channel.topic,
                    &m.channel.message_encoding,
                    &m.channel.metadata,
                )?;
                channels.insert(m.channel.id, id);
                id
            }
        };
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            },
            &m.data,
        )?;
        n += 1;
    }
    w.finish()?;
    Ok(n)
}

pub fn run(a: ReviewArgs) -> Result<i32> {
    if a.recover {
        let out = a.output.clone().unwrap_or_else(|| {
            let stem = a.file.file_stem().unwrap_or_default().to_string_lossy();
            a.file.with_file_name(format!("{stem}-recovered.mcap"))
        });
        let n = recover(&a.file, &out)?;
        println!("recovered {n} messages into {}", out.display());
        return Ok(0);
    }
    let mut traces = Traces::default();
    let r = review(&a.file, a.plot.as_ref().map(|_| &mut traces))?;
    print!("{}", r.human());
    if let Some(dir) = &a.plot {
        for p in plots(dir, &traces)? {
            println!("plot:      {}", p.display());
        }
    }
    if let Some(j) = &a.json {
        std::fs::write(j, serde_json::to_vec_pretty(&r)?)?;
    }
    Ok(0)
}

/// Property tests of `review`, `--recover`'s scan and the message reader on damaged copies of
/// a small recording made here by the recorder's library (`hexmesh_testkit::config`: a fixed
/// seed): read or refused, never a panic, and never more messages than the file holds.
#[cfg(test)]
mod fuzz {
    use super::*;
    use proptest::prelude::*;
    use recorder::recording::{spec_for, Clock, Recording, SampleSink};

    /// A lockstep recording of 50 cycles of robot/state and est/terrain, as bytes.
    fn recording() -> &'static [u8] {
        static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
        BYTES.get_or_init(|| {
            let dir =
                std::env::temp_dir().join(format!("hexmesh-review-fuzz-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let p = dir.join("small.mcap");
            let _ = std::fs::remove_file(&p);
            let names = [ipc_types::names::ROBOT_STATE, ipc_types::names::EST_TERRAIN];
            let specs = names.iter().map(|n| spec_for(n).unwrap()).collect();
            let robot = hexmesh_robot::RobotModel::load(Path::new(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/robot.toml"
            )))
            .ok();
            let mut r = Recording::create(
                &p,
                vec![],
                specs,
                Clock::new(true),
                robot,
                recorder::Rotation::new(0.0, 0.0),
            )
            .unwrap();
            for k in 0..50u64 {
                let mut s = ipc_types::RobotState::default();
                s.header.seq = k;
                s.header.robot_time_ns = k * 1_000_000;
                r.sample(0, k + 1, &s).unwrap();
                let e = ipc_types::TerrainEstimate {
                    header: s.header,
                    ..Default::default()
                };
                r.sample(1, k + 1, &e).unwrap();
                r.end_pass(false).unwrap();
            }
            let files = r.finish().unwrap();
            std::fs::read(&files[0]).unwrap()
        })
    }

    /// One damage: flip a byte, zero a range, cut the file, or insert bytes.
    fn damaged(b: &[u8], op: u8, at: prop::sample::Index, len: usize, byte: u8) -> Vec<u8> {
        let mut v = b.to_vec();
        if v.is_empty() {
            return v;
        }
        let i = at.index(v.len());
        match op % 4 {
            0 => v[i] ^= byte.max(1),
            1 => v[i..(i + len).min(b.len())].fill(0),
            2 => v.truncate(i),
            _ => {
                v.splice(i..i, std::iter::repeat_n(byte, len));
            }
        }
        v
    }

    proptest! {
        #![proptest_config(hexmesh_testkit::config(300, 5))]
        #[test]
        fn a_damaged_recording_is_read_or_refused(
            damage in prop::collection::vec((any::<u8>(), any::<prop::sample::Index>(), 1usize..64, any::<u8>()), 1..4),
        ) {
            let good = recording();
            let whole = messages(good).filter(|m| m.is_ok()).count();
            prop_assert!(whole > 100, "50 states and 50 estimates, and the derived: {whole}");
            let mut b = good.to_vec();
            for (op, at, len, byte) in &damage {
                b = damaged(&b, *op, *at, *len, *byte);
            }
            let read = messages(&b).take_while(|m| m.is_ok()).count();
            prop_assert!(read <= whole + 64, "{read} messages from a file of {whole}");
            prop_assert!(sound_prefix(&b) <= b.len());
            static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
            let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let p = std::env::temp_dir().join(format!("hexmesh-review-fuzz-{}/d{n}.mcap", std::process::id()));
            std::fs::write(&p, &b).unwrap();
            let _ = review(&p, None);
            let _ = std::fs::remove_file(&p);
        }
    }
}

//! The live view: the mesh's samples served to the Foxglove app over its WebSocket protocol
//! (the `foxglove` crate's server) instead of written to a file. The same channels, schemas,
//! clock and 3D view as a recording; per-cycle topics decimated to `rate_hz` of robot time (the
//! same cycles on every topic), event topics (obstacles, logs) and the 3D view (50 Hz) whole.
//!
//! It never holds up the mesh: it takes the samples off its subscribers every pass like the
//! recorder, and the server queues what it sends per client (at most [`BACKLOG`] messages,
//! the oldest dropped for a slow client) on its own threads.

use crate::join::{Every, Sample, SceneJoin, Snapshot};
use crate::recording::{
    derived_specs, description_spec, encode, log_message, topic_stats, Clock, SampleSink, TopicSpec,
};
use crate::{view3d, GapCounter, RecorderStats, RecorderStatsMessage, RobotDescription};
use anyhow::{Context as _, Result};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use hexmesh_robot::RobotModel;
use ipc_types::{names, LogLine};
use std::sync::Arc;
use std::time::Instant;

/// Messages queued per client before the oldest are dropped (about 2 s of the default rate).
pub const BACKLOG: usize = 4096;
/// The default rate of the per-cycle topics, Hz of robot time.
pub const DEFAULT_RATE_HZ: f64 = 50.0;

pub struct LiveView {
    ctx: Arc<Context>,
    server: Option<foxglove::WebSocketServerHandle>,
    /// The host it was asked to bind, as given (`[::1]` bracketed).
    host: String,
    channels: Vec<Arc<RawChannel>>,
    stats_channel: Arc<RawChannel>,
    tf_channel: Arc<RawChannel>,
    scene_channel: Arc<RawChannel>,
    /// `/robot_description` and its message (JSON), when there is a robot model: sent every
    /// second, since a client that subscribes later never gets an older message.
    description: Option<(Arc<RawChannel>, Vec<u8>)>,
    topics: Vec<TopicSpec>,
    gaps: Vec<GapCounter>,
    clock: Clock,
    join: SceneJoin,
    robot: Option<RobotModel>,
    /// Per topic, which per-cycle samples are served.
    served: Vec<Every>,
    /// The period of robot time between two served per-cycle samples.
    period_ns: u64,
    last_stats: Instant,
    /// Clients connected at the last pass.
    clients: usize,
    /// Messages handed to the server.
    sent: u64,
    buf: Vec<u8>,
}

fn raw_channel(ctx: &Arc<Context>, t: &TopicSpec) -> Result<Arc<RawChannel>> {
    ChannelBuilder::new(&t.topic)
        .context(ctx)
        .message_encoding(t.message_encoding.clone())
        .schema(Schema::new(
            t.type_name.clone(),
            t.schema_encoding.clone(),
            t.schema.clone(),
        ))
        .build_raw()
        .with_context(|| format!("channel {}", t.topic))
}

/// One of the view's channels.
#[derive(Clone, Copy)]
enum Channel {
    Topic(usize),
    Stats,
    Tf,
    Scene,
}

impl LiveView {
    /// Starts the server on `bind` (`HOST:PORT`; port 0 takes a free one) with a channel per
    /// topic. `rate_hz`: per-cycle topics are served at this rate of robot time (at most 1000).
    pub fn start(
        bind: &str,
        topics: Vec<TopicSpec>,
        clock: Clock,
        robot: Option<RobotModel>,
        rate_hz: f64,
    ) -> Result<Self> {
        if !(rate_hz > 0.0 && rate_hz <= 1000.0) {
            anyhow::bail!("rate {rate_hz} Hz: must be in (0, 1000]");
        }
        let (host, port) = bind
            .rsplit_once(':')
            .and_then(|(h, p)| Some((h.trim_matches(['[', ']']), p.parse::<u16>().ok()?)))
            .with_context(|| format!("--view {bind}: expected HOST:PORT"))?;
        let ctx = Context::new();
        let channel = |t: &TopicSpec| raw_channel(&ctx, t);
        let channels = topics.iter().map(channel).collect::<Result<Vec<_>>>()?;
        let [stats, tf, scene] = derived_specs();
        let server = WebSocketServer::new()
            .name("hexmesh")
            .bind(host, port)
            .context(&ctx)
            .message_backlog_size(BACKLOG)
            .start_blocking()
            .map_err(|e| anyhow::anyhow!("serving the live view on {bind}: {e}"))?;
        let has_truth = topics
            .iter()
            .any(|t| t.topic == format!("/{}", names::TRUTH));
        let description = match &robot {
            Some(r) => Some((
                channel(&description_spec())?,
                serde_json::to_vec(&RobotDescription::of(r))?,
            )),
            None => None,
        };
        Ok(LiveView {
            description,
            stats_channel: channel(&stats)?,
            tf_channel: channel(&tf)?,
            scene_channel: channel(&scene)?,
            ctx,
            server: Some(server),
            host: bind.rsplit_once(':').map_or("", |b| b.0).to_string(),
            channels,
            gaps: vec![GapCounter::default(); topics.len()],
            served: vec![Every::new((1e9 / rate_hz).round() as u64); topics.len()],
            period_ns: (1e9 / rate_hz).round() as u64,
            topics,
            clock,
            join: SceneJoin::new(has_truth),
            robot,
            last_stats: Instant::now(),
            clients: 0,
            sent: 0,
            buf: Vec::with_capacity(16384),
        })
    }

    /// A topic whose service appeared after the view started: advertised to the clients;
    /// its index for [`LiveView::sample`].
    pub fn add_topic(&mut self, spec: TopicSpec) -> Result<usize> {
        self.channels.push(raw_channel(&self.ctx, &spec)?);
        self.topics.push(spec);
        self.gaps.push(GapCounter::default());
        self.served.push(Every::new(self.period_ns));
        Ok(self.topics.len() - 1)
    }

    /// The port the server listens on.
    pub fn port(&self) -> u16 {
        self.server.as_ref().map_or(0, |s| s.port())
    }

    /// Where a client connects.
    pub fn url(&self) -> String {
        format!("ws://{}:{}", self.host, self.port())
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.server.as_ref().map_or(0, |s| s.client_count())
    }

    pub fn topics(&self) -> &[TopicSpec] {
        &self.topics
    }

    /// Messages handed to the server so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// `self.buf` to the server on `channel`.
    fn send_buf(&mut self, channel: Channel, log_time: u64) {
        let ch = match channel {
            Channel::Topic(i) => &self.channels[i],
            Channel::Stats => &self.stats_channel,
            Channel::Tf => &self.tf_channel,
            Channel::Scene => &self.scene_channel,
        };
        ch.log_with_meta(
            &self.buf,
            PartialMetadata {
                log_time: Some(log_time),
            },
        );
        self.sent += 1;
    }

    /// Ends a pass: the 3D view's frames now complete, and every second the counters.
    pub fn end_pass(&mut self) -> Result<()> {
        for p in self.join.ready(false) {
            self.write_derived(&p)?;
        }
        if self.last_stats.elapsed().as_secs_f64() >= 1.0 {
            self.last_stats = Instant::now();
            let clients = self.clients();
            if clients != self.clients {
                tracing::info!(clients, "live view clients connected");
                self.clients = clients;
            }
            let at = self.clock.log_time(None);
            self.buf.clear();
            let stats = RecorderStatsMessage::from(&self.stats());
            serde_json::to_writer(&mut self.buf, &stats)?;
            self.send_buf(Channel::Stats, at);
            if let Some((ch, d)) = &self.description {
                ch.log_with_meta(d, PartialMetadata { log_time: Some(at) });
                self.sent += 1;
            }
        }
        Ok(())
    }

    fn write_derived(&mut self, v: &Snapshot) -> Result<()> {
        let Some(robot) = &self.robot else {
            return Ok(());
        };
        let at = self.clock.stamp(&v.state);
        let (tfs, scene) = view3d::view(robot, v, at);
        encode(&mut self.buf, &tfs)?;
        self.send_buf(Channel::Tf, at);
        encode(&mut self.buf, &scene)?;
        self.send_buf(Channel::Scene, at);
        Ok(())
    }

    /// Every topic's counters (what reached the view, before decimation).
    pub fn stats(&self) -> RecorderStats {
        RecorderStats {
            topics: topic_stats(&self.topics, &self.gaps),
            files: Vec::new(),
        }
    }

    /// Stops the server (its clients are disconnected).
    pub fn finish(mut self) -> Result<()> {
        if let Some(s) = self.server.take() {
            s.stop().wait_blocking();
        }
        drop(self.ctx);
        Ok(())
    }
}

impl SampleSink for LiveView {
    /// Joined for the 3D view and counted always, served when its cycle is one of the
    /// decimated ones.
    fn sample<T: foxglove::Encode + Sample>(
        &mut self,
        topic: usize,
        count: u64,
        v: &T,
    ) -> Result<()> {
        v.join(&mut self.join);
        let per_cycle = self.topics[topic].per_cycle;
        let seq = v.header().seq;
        self.gaps[topic].observe(count, per_cycle.then_some(seq));
        if per_cycle && !self.served[topic].take(v.header().robot_time_ns) {
            return Ok(());
        }
        encode(&mut self.buf, v)?;
        let at = self.clock.log_time(Some(v.header().robot_time_ns));
        self.send_buf(Channel::Topic(topic), at);
        Ok(())
    }

    fn log(&mut self, topic: usize, count: u64, l: &LogLine) -> Result<()> {
        self.gaps[topic].observe(count, None);
        let at = self.clock.log_time(None);
        encode(&mut self.buf, &log_message(l, at))?;
        self.send_buf(Channel::Topic(topic), at);
        Ok(())
    }
}

//! The launch file (`launch.toml`): the mesh's settings, one section per service, and the
//! processes to start. Parsed and validated in one go so that a bad file is refused before
//! anything starts; every service reads its own section from the same file.
// `!(x > 0.0)` on purpose: a NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use hexmesh_robot::tomlfile::{self, ConfigError};
use serde::Deserialize;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use toml::Spanned;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockMode {
    /// The plant steps every 1 ms on the wall clock; a late command is a counted miss.
    Realtime,
    /// The plant steps once the previous frame's commands arrived (or a counted timeout).
    Lockstep,
}

impl std::str::FromStr for ClockMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "realtime" => Ok(ClockMode::Realtime),
            "lockstep" => Ok(ClockMode::Lockstep),
            o => Err(format!("unknown clock mode `{o}` (realtime | lockstep)")),
        }
    }
}

/// Longest run a launch file or `--duration` may ask for, s (about 116 days).
pub const MAX_DURATION_S: f64 = 1e7;

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSection {
    pub clock: ClockMode,
    pub seed: u64,
    /// Run length, s of robot time; 0 runs until stopped.
    pub duration_s: f64,
    /// Robot file, relative to the launch file.
    pub robot: String,
    /// iceoryx2 domain: "" is iceoryx2's default (seen by `iox2`), else files are `iox2_<domain>_*`.
    #[serde(default)]
    pub domain: String,
    /// Recording directory (a new file per run) or `.mcap` path; "" records nothing.
    #[serde(default)]
    pub record: String,
    /// Time each stop stage waits before SIGKILL, s.
    #[serde(default = "default_stop_timeout")]
    pub stop_timeout_s: f64,
    /// While the mesh runs, the launcher asks Linux PM QoS (`/dev/cpu_dma_latency`, root) for
    /// CPU wake-ups within this many us, keeping idle CPUs out of deep idle states, as
    /// `cyclictest` does; unset leaves the machine's setting.
    #[serde(default)]
    pub cpu_wakeup_latency_us: Option<u32>,
}

fn default_stop_timeout() -> f64 {
    1.0
}

/// Capacities every mesh service is created with (a later opener cannot raise them).
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ServicesSection {
    pub max_subscribers: usize,
    pub max_publishers: usize,
    pub max_nodes: usize,
    pub subscriber_max_buffer_size: usize,
    pub max_listeners: usize,
    pub max_notifiers: usize,
}

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// IMU attitude noise and the standard deviation of its constant bias, rad.
    pub imu_angle: f64,
    pub imu_angle_bias: f64,
    /// Gyro noise and bias, rad/s.
    pub gyro: f64,
    pub gyro_bias: f64,
    /// Accelerometer noise, m/s^2.
    pub accel: f64,
    /// Cylinder displacement sensors, m.
    pub cylinder: f64,
    /// Foot force sensors, per axis, N.
    pub foot_force: f64,
    /// Supply pressure sensor, Pa.
    pub pressure: f64,
}

/// The obstacle detector standing in for the paper's vision module.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct VisionConfig {
    /// Obstacles closer than this and inside the field of view ahead are reported, m.
    pub range_m: f64,
    /// Full horizontal field of view, degrees.
    pub fov_deg: f64,
    /// Position error, standard deviation per axis, m (paper: under 8 mm).
    pub error_m: f64,
    /// One obstacle frame every so many cycles.
    pub period_cycles: u64,
}

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// The plant's UDP address (the robot control host's).
    pub bind: String,
    /// Where state frames go (sensor-io).
    pub host: String,
    /// Lockstep: longest wait for a command before the step goes ahead as a counted miss.
    pub lockstep_timeout_ms: u64,
    /// Physics sub-steps per 1 ms cycle.
    pub substeps: u32,
    /// Terrain file, relative to the launch file.
    pub terrain: String,
    pub noise: NoiseConfig,
    pub vision: VisionConfig,
}

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SensorIoConfig {
    pub bind: String,
    /// The robot's address; datagrams from any other peer are rejected.
    pub robot: String,
    /// Collection window for the six leg commands after a state frame, realtime, us.
    pub deadline_us: u64,
    /// The same window in lockstep, ms.
    pub lockstep_deadline_ms: u64,
    /// Robot sessions (docs/protocol.md): a frame continues the session when its `seq` is at
    /// most this many frames ahead of the last accepted one...
    #[serde(default = "default_session_max_gap_frames")]
    pub session_max_gap_frames: u64,
    /// ... and its `robot_time_ns` at most this much ahead, ms.
    #[serde(default = "default_session_max_gap_ms")]
    pub session_max_gap_ms: u64,
    /// Consecutive frames of a new sequence that start a new session (a robot restart).
    #[serde(default = "default_session_confirm_frames")]
    pub session_confirm_frames: u32,
}

fn default_session_max_gap_frames() -> u64 {
    50
}
fn default_session_max_gap_ms() -> u64 {
    100
}
fn default_session_confirm_frames() -> u32 {
    8
}

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct LegCtrlConfig {
    /// Target inertia m_d, damping b_d and stiffness k_d of eq. 24.
    pub m_d: f64,
    pub b_d: f64,
    pub k_d: f64,
    /// Largest impedance position correction, m.
    pub max_correction: f64,
    /// Lockstep: longest wait for the cycle's setpoint, ms.
    pub lockstep_plan_timeout_ms: u64,
    /// Outer loop of every leg: `position`, `ic` (eq. 24), `ad` (eq. 32-33), `af` (ad with the
    /// fuzzy damping of eq. 38-39).
    #[serde(default)]
    pub method: ForceMethod,
    /// Per-leg overrides of `method`, by leg name: `{ RR = "af" }`.
    #[serde(default)]
    pub methods: std::collections::BTreeMap<String, ForceMethod>,
    /// Adaptive learning rate zeta of eq. 32; must satisfy eq. 37.
    #[serde(default = "default_zeta")]
    pub zeta: f64,
    #[serde(default)]
    pub fuzzy: FuzzyConfig,
    #[serde(default)]
    pub inner: InnerLoopConfig,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ForceMethod {
    Position,
    #[default]
    Ic,
    Ad,
    Af,
}

fn default_zeta() -> f64 {
    0.01
}

/// The fuzzy damping adjustment (eq. 38-39); defaults are the paper's ranges.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct FuzzyConfig {
    /// Ranges [min, max] of the force error E_f (N), its rate Ec_f (N/s) and the damping
    /// increment Delta b (N s/m) mapped onto [-1, 1].
    pub e_range: [f64; 2],
    pub ec_range: [f64; 2],
    pub db_range: [f64; 2],
    /// Scale of the error rate, eq. 38: Ec_f = dE_f/dt / kappa.
    pub kappa: f64,
    /// Low-pass time constant of dE_f/dt (the foot force is noisy), s.
    pub ec_filter_s: f64,
    /// The damping never goes below this, N s/m.
    pub b_floor: f64,
}

impl Default for FuzzyConfig {
    fn default() -> Self {
        FuzzyConfig {
            e_range: [-5000.0, 5000.0],
            ec_range: [-1000.0, 1000.0],
            db_range: [-5000.0, 5000.0],
            kappa: 1.0,
            ec_filter_s: 0.02,
            b_floor: 500.0,
        }
    }
}

/// The inner position loop: PD plus a feedback-error-learning network per joint (eq. 19-23).
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct InnerLoopConfig {
    /// Off: the joint targets go to the robot's own valve loop unchanged.
    pub enabled: bool,
    /// PD on the joint error, rad per rad and rad per rad/s.
    pub kp: f64,
    pub kd: f64,
    /// Network: hidden units, initial weights uniform in [-w, w], learning rate.
    pub hidden: usize,
    pub weight_range: f64,
    pub learning_rate: f64,
    /// Largest network output, rad (the bipolar sigmoid's [-1, 1] scaled).
    pub u_max: f64,
    /// Learning pauses while |PD output| stays below this, rad.
    pub pause_threshold: f64,
    /// Joint error that maps to a network input of 1, rad.
    pub error_scale: f64,
}

impl Default for InnerLoopConfig {
    fn default() -> Self {
        InnerLoopConfig {
            enabled: false,
            kp: 0.5,
            kd: 0.0,
            hidden: 8,
            weight_range: 0.1,
            learning_rate: 0.07,
            u_max: 0.05,
            pause_threshold: 1e-5,
            error_scale: 0.01,
        }
    }
}

impl LegCtrlConfig {
    /// The method of leg `name`.
    pub fn method_of(&self, name: &str) -> ForceMethod {
        self.methods.get(name).copied().unwrap_or(self.method)
    }

    /// The smallest damping the outer loop of `method` can use, N s/m.
    pub fn min_damping(&self, method: ForceMethod) -> f64 {
        match method {
            ForceMethod::Af => (self.b_d + self.fuzzy.db_range[0]).max(self.fuzzy.b_floor),
            _ => self.b_d,
        }
    }

    /// Eq. 37: 0 < zeta < k b_d / (m_d + k b_d), k the 1 ms sampling period.
    pub fn zeta_bound(&self, method: ForceMethod) -> f64 {
        let k = 0.001;
        let b = self.min_damping(method);
        k * b / (self.m_d + k * b)
    }
}

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Contact on above this vertical foot force, off below the lower one, N.
    pub contact_on_n: f64,
    pub contact_off_n: f64,
    /// How long the fit of slope and sinkage (s = c F_max^2) remembers the support feet, s;
    /// 0: the support plane as the feet stand (no sinkage correction).
    #[serde(default = "default_sinkage_memory")]
    pub sinkage_memory_s: f64,
}

fn default_sinkage_memory() -> f64 {
    1.0
}

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Stand-up time from resting torso to `body_height`, s.
    pub stand_time_s: f64,
    /// Pause after standing before walking, s.
    pub settle_time_s: f64,
    /// Torso centre above the ground plane, m (paper: 0.2-0.5, 0.4 nominal).
    pub body_height: f64,
    /// Foot travel in the torso frame per swing, m (paper: 0.8).
    pub step_length: f64,
    /// Time of one step (two legs swing, then six-leg co-support), s (paper: 3).
    pub step_time_s: f64,
    /// Six-leg co-support at the end of each step, s.
    pub transition_time_s: f64,
    /// Swing lift height, m (paper: 0.3).
    pub lift_height: f64,
    /// Expected force of a leg in the transition phase, N (paper: 6000).
    pub transition_force: f64,
    /// Least force the distribution gives a support leg, N (it keeps every foot pressing).
    #[serde(default = "default_force_floor")]
    pub force_floor_n: f64,
    /// Lockstep: longest wait for the terrain estimate, ms.
    pub lockstep_input_timeout_ms: u64,
    /// `four-leg`: the paper's walking gait; `tripod`: three legs swing at a time, twice as fast
    /// for the same step; both with a six-leg co-support transition at the end of every step;
    /// `single-leg`: the force-tracking rig, five legs
    /// stand and `rig_leg` steps in place once per `step_time_s`.
    #[serde(default)]
    pub gait: GaitKind,
    #[serde(default = "default_rig_leg")]
    pub rig_leg: String,
    /// The rig leg's desired force in support: `distribution` (from the force distribution),
    /// `ramp` (transition_force + rig_ramp t) or `accelerating` (transition_force + rig_accel t^2),
    /// t from the start of support (paper Fig. 10).
    #[serde(default)]
    pub rig_profile: RigProfile,
    #[serde(default = "default_rig_ramp")]
    pub rig_ramp: f64,
    #[serde(default = "default_rig_accel")]
    pub rig_accel: f64,
    /// Torso pitch relative to the horizontal, nose up positive, deg, taken on during the settle
    /// phase against the estimated slope (paper Table 3: 0 = level, the slope = parallel to the
    /// ground). Unset: the torso stays parallel to the ground.
    #[serde(default)]
    pub torso_pitch_deg: Option<f64>,
    /// Torso roll relative to the horizontal, deg (eq. 2: positive lifts the left side), taken
    /// on like the pitch. Unset: parallel to the ground across the slope.
    #[serde(default)]
    pub torso_roll_deg: Option<f64>,
    /// Obstacle avoidance and heading hold (paper section 2.2.1); absent: walk straight ahead.
    #[serde(default)]
    pub avoid: Option<AvoidConfig>,
    /// Energy-optimal posture (section 2.2.3): height and attitude chosen on the estimated
    /// slope, replacing `body_height` and `torso_pitch_deg` once standing.
    #[serde(default)]
    pub posture: Option<PostureConfig>,
}

/// `[planner.posture]`: limits of the posture search and the network that replaces it online.
#[derive(Debug, Clone, Deserialize, PartialEq, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PostureConfig {
    /// Weights file of the posture network (`hexmesh posture-train` writes it), relative to the
    /// launch file; absent: the direct optimisation only.
    #[serde(default)]
    pub net: Option<String>,
    /// Torso heights searched, m (paper: 0.2-0.5).
    pub min_height_m: f64,
    pub max_height_m: f64,
    /// Torso attitude searched relative to the slope, +- deg.
    pub max_tilt_deg: f64,
    /// Safety zone: lowest torso corner above the support plane, m (eq. 7-10).
    pub min_clearance_m: f64,
    /// Lowest stability margin over the stride, m (eq. 12-18).
    pub min_nesm_m: f64,
    /// How fast the torso moves to a new posture: m/s and deg/s.
    pub height_rate_m_s: f64,
    pub tilt_rate_deg_s: f64,
    /// The horizontal force the ground pushes each support foot inward with, per unit of its
    /// vertical force: [along the torso (front and rear legs), across it (all legs)]. The
    /// legs' internal forces: `tests/contact_ratio.py` measures them from the foot force
    /// sensors. Absent: vertical foot forces only.
    #[serde(default)]
    pub contact_ratio: [f64; 2],
}

/// `[planner.avoid]`: walk a world heading, steer around reported obstacles (eq. 11), stop
/// when no safe heading is left.
#[derive(Debug, Clone, Deserialize, PartialEq, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct AvoidConfig {
    /// Goal heading, world yaw, deg.
    #[serde(default)]
    pub heading_deg: f64,
    /// R: obstacles nearer than this along a heading make it unsafe, m.
    pub safe_distance_m: f64,
    /// w_2: width of the robot's safe zone (feet included), m.
    pub zone_width_m: f64,
    /// Extra clearance the eq. 11 deflection aims for beyond w_2 / 2, m.
    pub margin_m: f64,
    /// Largest torso yaw rate, deg/s (turning also slows the walk so that no foot travels
    /// more than the step length).
    pub max_yaw_rate_deg_s: f64,
    /// Largest deflection from the goal heading, deg.
    pub max_deflection_deg: f64,
    /// Obstacles up to this high are stepped onto, not avoided, m.
    pub step_height_m: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RigProfile {
    #[default]
    Distribution,
    Ramp,
    Accelerating,
}

fn default_force_floor() -> f64 {
    500.0
}

fn default_rig_ramp() -> f64 {
    4000.0
}

fn default_rig_accel() -> f64 {
    8000.0
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum GaitKind {
    /// The paper's: three steps a cycle, two legs (LF+RM, LR+RF, LM+RR) swing in each.
    #[default]
    FourLeg,
    /// Two steps a cycle, three legs (LF+LR+RM, LM+RF+RR) swing in each.
    Tripod,
    SingleLeg,
}

fn default_rig_leg() -> String {
    "LM".into()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    Never,
    OnFailure,
    Always,
}

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessConfig {
    pub name: Spanned<String>,
    /// Executable; a bare name is looked up beside the `hexmesh` binary, then on PATH.
    pub binary: Spanned<String>,
    #[serde(default)]
    pub args: Vec<String>,
    /// Number of instances; instance i gets `--instance i` (leg workers: `--leg i`).
    #[serde(default = "one")]
    pub instances: Spanned<usize>,
    #[serde(default = "never")]
    pub restart: RestartPolicy,
    /// Restarts allowed within `restart_window_s`; one more failure in the window and the
    /// process stays down (systemd's StartLimitBurst / StartLimitIntervalSec).
    #[serde(default = "five")]
    pub max_restarts: u32,
    /// Delay before the k-th restart in a row: `restart_backoff_s * 2^(k-1)`, at most
    /// `restart_backoff_max_s` (systemd's RestartSec with RestartSteps / RestartMaxDelaySec).
    #[serde(default = "backoff")]
    pub restart_backoff_s: f64,
    #[serde(default = "backoff_max")]
    pub restart_backoff_max_s: f64,
    /// A process that ran this long since its last start is healthy again: the count of
    /// restarts in a row and the backoff start over.
    #[serde(default = "restart_window")]
    pub restart_window_s: f64,
    #[serde(default = "ready_timeout")]
    pub ready_timeout_s: f64,
    /// The run is complete when this process exits with status 0 (the plant's duration ran).
    #[serde(default)]
    pub ends_run: bool,
    /// Flag the instance index is passed with.
    #[serde(default = "instance_flag")]
    pub instance_flag: String,
    /// Scheduling niceness (-20..19); the recorder runs nicer than the control path.
    #[serde(default)]
    pub nice: i32,
    /// SCHED_FIFO priority (1..99) for the 1 kHz path; 0 keeps the default scheduler. Needs
    /// root or CAP_SYS_NICE; refused with a warning otherwise.
    #[serde(default)]
    pub rt_priority: i32,
    /// This process is the recorder: it gets `--output PATH`, and `--no-record` skips it.
    #[serde(default)]
    pub records: bool,
    /// For a third-party tool that does not print `hexmesh:ready` (socat making a CAN pty
    /// link): ready once these absolute paths exist. They are removed before it starts, so a
    /// stale link of an earlier run is never taken for a new one.
    #[serde(default)]
    pub ready_paths: Vec<String>,
}

fn one() -> Spanned<usize> {
    Spanned::new(0..0, 1)
}
fn never() -> RestartPolicy {
    RestartPolicy::Never
}
fn five() -> u32 {
    5
}
fn ready_timeout() -> f64 {
    10.0
}
fn backoff() -> f64 {
    0.02
}
fn backoff_max() -> f64 {
    5.0
}
fn restart_window() -> f64 {
    60.0
}
fn instance_flag() -> String {
    "--instance".into()
}

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    pub mesh: MeshSection,
    pub services: ServicesSection,
    pub plant: Option<PlantConfig>,
    pub sensor_io: SensorIoConfig,
    pub leg_ctrl: LegCtrlConfig,
    pub estimator: EstimatorConfig,
    pub planner: PlannerConfig,
    #[serde(default)]
    pub process: Vec<ProcessConfig>,
    /// The robot's CAN buses, if some of its devices are on CAN.
    pub can: Option<CanConfig>,
}

/// `[can]`: the DBC file and the buses; each bus names the legs whose cylinder sensors, foot
/// force amplifier and valve drivers are on it (the IMU, pump and vision stay on UDP).
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct CanConfig {
    /// The DBC file, relative to the launch file: the one source of the frame layout.
    pub dbc: String,
    /// Realtime: how long sensor-io waits after the state frame for the cycle's CAN frames, us.
    #[serde(default = "gather_us")]
    pub gather_us: u64,
    /// Lockstep: the same wait, ms (only a dead link runs into it).
    #[serde(default = "lockstep_gather_ms")]
    pub lockstep_gather_ms: u64,
    /// A node that misses this many cycles in a row is silent: held, and not waited for until
    /// it sends again.
    #[serde(default = "silent_after_cycles")]
    pub silent_after_cycles: u32,
    /// Polls the SLCAN adapters' status flags every this many cycles (0: never).
    #[serde(default = "status_poll_cycles")]
    pub status_poll_cycles: u32,
    #[serde(default)]
    pub bus: Vec<CanBusConfig>,
}

fn gather_us() -> u64 {
    300
}
fn lockstep_gather_ms() -> u64 {
    200
}
fn silent_after_cycles() -> u32 {
    10
}
fn status_poll_cycles() -> u32 {
    100
}

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct CanBusConfig {
    pub name: String,
    /// sensor-io's end: `slcan:/dev/ttyACM0` (a USB-CAN adapter) or `socketcan:can0`.
    pub host: String,
    /// The plant's end of the link (an SLCAN pty), when a plant stands in for the robot.
    pub robot: Option<String>,
    /// Leg names (LF, LM, LR, RF, RM, RR) whose devices are on this bus.
    pub legs: Vec<String>,
}

impl CanConfig {
    /// Bus index of each leg, if it is on CAN.
    pub fn leg_buses(&self) -> [Option<usize>; 6] {
        let mut v = [None; 6];
        for (b, bus) in self.bus.iter().enumerate() {
            for l in &bus.legs {
                if let Some(i) = hexmesh_robot::LEG_NAMES.iter().position(|n| n == l) {
                    v[i] = Some(b);
                }
            }
        }
        v
    }
}

/// A parsed and validated launch file with the paths it refers to.
#[derive(Debug, Clone)]
pub struct Launch {
    pub file: LaunchFile,
    pub path: PathBuf,
    pub text: String,
    pub robot_path: PathBuf,
    /// The plant's terrain file, if the launch file has a plant.
    pub terrain_path: Option<PathBuf>,
    /// The CAN DBC file, if the launch file has a `[can]` section.
    pub dbc_path: Option<PathBuf>,
    /// The posture network's weights file, if `[planner.posture]` names one.
    pub posture_net_path: Option<PathBuf>,
}

/// Longest time a lockstep publisher waits for a full subscriber before it discards, ms.
pub const LOCKSTEP_BACKPRESSURE_MAX_MS: u64 = 2000;

/// Largest capacities iceoryx2 is asked for; above them a file is refused as impossible.
pub const MAX_CAPACITY: usize = 4096;

impl Launch {
    /// Clock, seed and iceoryx2 domain: the command line's where given, else the file's.
    pub fn resolve(
        &self,
        clock: Option<ClockMode>,
        seed: Option<u64>,
        domain: Option<&str>,
    ) -> (ClockMode, u64, String) {
        let m = &self.file.mesh;
        (
            clock.unwrap_or(m.clock),
            seed.unwrap_or(m.seed),
            domain.unwrap_or(&m.domain).to_string(),
        )
    }

    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let (file, text) = tomlfile::load::<LaunchFile>(path)?;
        let name = path.display().to_string();
        let dir = path.parent().unwrap_or(Path::new("."));
        let launch = Launch {
            robot_path: dir.join(&file.mesh.robot),
            terrain_path: file.plant.as_ref().map(|p| dir.join(&p.terrain)),
            dbc_path: file.can.as_ref().map(|c| dir.join(&c.dbc)),
            posture_net_path: file
                .planner
                .posture
                .as_ref()
                .and_then(|p| p.net.as_ref())
                .map(|n| dir.join(n)),
            file,
            path: path.to_path_buf(),
            text,
        };
        launch.validate(&name)?;
        let mut launch = launch;
        // the launcher's choice of the simulated robot's ports for this run (its configured
        // ones were taken by another mesh): `plant,sensor_io`
        if let Ok(v) = std::env::var("HEXMESH_SIM_PORTS") {
            let ports: Vec<u16> = v.split(',').filter_map(|p| p.parse().ok()).collect();
            if let [plant, io] = ports[..] {
                launch.set_sim_ports(plant, io);
            }
        }
        Ok(launch)
    }

    /// The simulated robot's link on other ports: the plant binds `plant` and sends to
    /// `io`, sensor-io binds `io` and takes frames from `plant`. Only for the usual pairing
    /// (plant.host is sensor_io.bind, sensor_io.robot is plant.bind); false otherwise.
    pub fn set_sim_ports(&mut self, plant: u16, io: u16) -> bool {
        let f = &mut self.file;
        let Some(p) = &mut f.plant else {
            return false;
        };
        if p.host != f.sensor_io.bind || f.sensor_io.robot != p.bind {
            return false;
        }
        let with = |a: &str, port: u16| match a.parse::<std::net::SocketAddr>() {
            Ok(mut s) => {
                s.set_port(port);
                s.to_string()
            }
            Err(_) => a.to_string(),
        };
        p.bind = with(&p.bind, plant);
        p.host = with(&p.host, io);
        f.sensor_io.bind = p.host.clone();
        f.sensor_io.robot = p.bind.clone();
        true
    }

    fn validate(&self, name: &str) -> Result<(), ConfigError> {
        let f = &self.file;
        let t = &self.text;
        let bad = |key: &str, msg: &str| Err(ConfigError::key(name, t, key, msg));
        for (i, p) in f.process.iter().enumerate() {
            if p.ready_paths.iter().any(|r| !r.starts_with('/')) {
                return Err(ConfigError::key_in(
                    name,
                    t,
                    "process",
                    i,
                    "process.ready_paths",
                    "absolute paths only",
                ));
            }
        }
        if let Some(c) = &f.can {
            if c.bus.len() > 8 {
                return bad("can.bus", "at most 8 buses");
            }
            if c.silent_after_cycles == 0 {
                return bad("can.silent_after_cycles", "must be at least 1");
            }
            let mut seen = [false; 6];
            for (b, bus) in c.bus.iter().enumerate() {
                let badb = |key: &str, msg: &str| {
                    Err(ConfigError::key_in(
                        name,
                        t,
                        "can.bus",
                        b,
                        &format!("can.bus.{key}"),
                        msg,
                    ))
                };
                let spec = |s: &str| {
                    s.starts_with("slcan:/") || s.starts_with("socketcan:") && s.len() > 10
                };
                if !spec(&bus.host) {
                    return badb("host", "expected slcan:/dev/tty... or socketcan:IFACE");
                }
                if bus
                    .robot
                    .as_deref()
                    .is_some_and(|r| !r.starts_with("slcan:/"))
                {
                    return badb("robot", "the plant's end is an SLCAN pty: slcan:/path");
                }
                if bus.legs.is_empty() {
                    return badb("legs", "name at least one leg");
                }
                for l in &bus.legs {
                    let Some(i) = hexmesh_robot::LEG_NAMES.iter().position(|n| n == l) else {
                        return badb(
                            "legs",
                            &format!("unknown leg {l:?} (LF, LM, LR, RF, RM, RR)"),
                        );
                    };
                    if seen[i] {
                        return badb("legs", &format!("leg {l} is on two buses"));
                    }
                    seen[i] = true;
                }
            }
        }
        if !(0.0..=MAX_DURATION_S).contains(&f.mesh.duration_s) {
            return bad(
                "mesh.duration_s",
                &format!("must be in 0..={MAX_DURATION_S} s (0 runs until stopped)"),
            );
        }
        if !(f.mesh.stop_timeout_s > 0.0 && f.mesh.stop_timeout_s <= 60.0) {
            return bad("mesh.stop_timeout_s", "must be in (0, 60] s");
        }
        if !f
            .mesh
            .domain
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            return bad("mesh.domain", "only letters, digits and _ are allowed");
        }
        let s = &f.services;
        for (key, v, min) in [
            ("services.max_subscribers", s.max_subscribers, 10),
            ("services.max_publishers", s.max_publishers, 1),
            ("services.max_nodes", s.max_nodes, 12),
            (
                "services.subscriber_max_buffer_size",
                s.subscriber_max_buffer_size,
                4,
            ),
            ("services.max_listeners", s.max_listeners, 10),
            ("services.max_notifiers", s.max_notifiers, 7),
        ] {
            if v < min || v > MAX_CAPACITY {
                return bad(
                    key,
                    &format!("impossible capacity {v}: the mesh needs {min} to {MAX_CAPACITY}"),
                );
            }
        }
        if let Some(p) = &f.plant {
            if p.substeps == 0 || p.substeps > 1000 {
                return bad("plant.substeps", "must be 1 to 1000");
            }
            let n = &p.noise;
            for (key, v) in [
                ("plant.noise.imu_angle", n.imu_angle),
                ("plant.noise.imu_angle_bias", n.imu_angle_bias),
                ("plant.noise.gyro", n.gyro),
                ("plant.noise.gyro_bias", n.gyro_bias),
                ("plant.noise.accel", n.accel),
                ("plant.noise.cylinder", n.cylinder),
                ("plant.noise.foot_force", n.foot_force),
                ("plant.noise.pressure", n.pressure),
                ("plant.vision.error_m", p.vision.error_m),
            ] {
                if !(v >= 0.0) {
                    return bad(key, "a standard deviation must be zero or positive");
                }
            }
            let v = &p.vision;
            if !(v.range_m > 0.0 && v.fov_deg > 0.0 && v.fov_deg <= 360.0) {
                return bad(
                    "plant.vision.range_m",
                    "range must be positive, fov in (0, 360]",
                );
            }
            if v.period_cycles == 0 {
                return bad("plant.vision.period_cycles", "must be at least 1");
            }
        }
        for (key, addr) in [
            ("sensor_io.bind", &f.sensor_io.bind),
            ("sensor_io.robot", &f.sensor_io.robot),
        ] {
            if addr.parse::<std::net::SocketAddr>().is_err() {
                return bad(key, "not an address of the form ip:port");
            }
        }
        if f.mesh.cpu_wakeup_latency_us.is_some_and(|v| v > 10_000) {
            return bad("mesh.cpu_wakeup_latency_us", "must be in 0..=10000 us");
        }
        let io = &f.sensor_io;
        if !(1..=1000).contains(&io.session_max_gap_frames) {
            return bad("sensor_io.session_max_gap_frames", "must be in 1..=1000");
        }
        if !(1..=10_000).contains(&io.session_max_gap_ms) {
            return bad("sensor_io.session_max_gap_ms", "must be in 1..=10000 ms");
        }
        if !(2..=50).contains(&io.session_confirm_frames) {
            return bad(
                "sensor_io.session_confirm_frames",
                "must be in 2..=50 (a restart is taken within 50 frames)",
            );
        }
        if !(100..=100_000).contains(&io.deadline_us) {
            return bad("sensor_io.deadline_us", "must be in 100..=100000 us");
        }
        let l = &f.leg_ctrl;
        if !(l.m_d > 0.0 && l.b_d > 0.0 && l.k_d >= 0.0) {
            return bad(
                "leg_ctrl.m_d",
                "m_d and b_d must be positive, k_d not negative",
            );
        }
        for name in l.methods.keys() {
            if !hexmesh_robot::LEG_NAMES.contains(&name.as_str()) {
                return bad(
                    "leg_ctrl.methods",
                    &format!(
                        "`{name}` is not a leg: one of {:?}",
                        hexmesh_robot::LEG_NAMES
                    ),
                );
            }
        }
        let fz = &l.fuzzy;
        for (key, r) in [
            ("leg_ctrl.fuzzy.e_range", fz.e_range),
            ("leg_ctrl.fuzzy.ec_range", fz.ec_range),
            ("leg_ctrl.fuzzy.db_range", fz.db_range),
        ] {
            if !(r[0] < r[1]) {
                return bad(key, "a range is [min, max] with min < max");
            }
        }
        if !(fz.kappa > 0.0 && fz.ec_filter_s >= 0.0 && fz.b_floor > 0.0) {
            return bad(
                "leg_ctrl.fuzzy.b_floor",
                "b_floor and kappa must be positive, ec_filter_s not negative",
            );
        }
        let inner = &l.inner;
        if f.planner
            .torso_pitch_deg
            .is_some_and(|p| !(p.abs() <= 30.0))
        {
            return bad("planner.torso_pitch_deg", "within +-30 deg");
        }
        if f.planner.torso_roll_deg.is_some_and(|r| !(r.abs() <= 30.0)) {
            return bad("planner.torso_roll_deg", "within +-30 deg");
        }
        if !(f.planner.force_floor_n >= 0.0 && f.planner.force_floor_n < 1e5) {
            return bad("planner.force_floor_n", "within 0 to 100000 N");
        }
        if let Some(p) = &f.planner.posture {
            for (key, set) in [
                (
                    "planner.torso_pitch_deg",
                    f.planner.torso_pitch_deg.is_some(),
                ),
                ("planner.torso_roll_deg", f.planner.torso_roll_deg.is_some()),
            ] {
                if set {
                    return bad(
                        key,
                        "[planner.posture] chooses the attitude: set one or the other",
                    );
                }
            }
            if !(p.min_height_m > 0.0 && p.min_height_m < p.max_height_m && p.max_height_m < 2.0) {
                return bad(
                    "planner.posture.min_height_m",
                    "heights: 0 < min_height_m < max_height_m < 2 m",
                );
            }
            if !(p.max_tilt_deg > 0.0 && p.max_tilt_deg <= 30.0) {
                return bad("planner.posture.max_tilt_deg", "within (0, 30] deg");
            }
            if !(p.min_clearance_m >= 0.0 && p.min_nesm_m >= 0.0) {
                return bad(
                    "planner.posture.min_clearance_m",
                    "clearance and NESM limits must not be negative",
                );
            }
            if !(p.height_rate_m_s > 0.0 && p.tilt_rate_deg_s > 0.0) {
                return bad("planner.posture.height_rate_m_s", "rates must be positive");
            }
            if !p.contact_ratio.iter().all(|r| (0.0..1.0).contains(r)) {
                return bad(
                    "planner.posture.contact_ratio",
                    "two ratios within [0, 1): [along, across]",
                );
            }
            if p.net.as_deref() == Some("") {
                return bad("planner.posture.net", "an empty path");
            }
        }
        if let Some(a) = &f.planner.avoid {
            if !(a.heading_deg.abs() <= 360.0) {
                return bad("planner.avoid.heading_deg", "within +-360 deg");
            }
            for (key, v) in [
                ("planner.avoid.safe_distance_m", a.safe_distance_m),
                ("planner.avoid.zone_width_m", a.zone_width_m),
                ("planner.avoid.max_yaw_rate_deg_s", a.max_yaw_rate_deg_s),
            ] {
                if !(v > 0.0 && v < 1e3) {
                    return bad(key, "must be positive");
                }
            }
            if !(a.margin_m >= 0.0 && a.step_height_m >= 0.0) {
                return bad(
                    "planner.avoid.margin_m",
                    "margin and step height not negative",
                );
            }
            if !(a.max_deflection_deg > 0.0 && a.max_deflection_deg <= 90.0) {
                return bad("planner.avoid.max_deflection_deg", "within (0, 90] deg");
            }
        }
        if inner.hidden == 0 || inner.hidden > 64 {
            return bad("leg_ctrl.inner.hidden", "1 to 64 hidden units");
        }
        if !(inner.error_scale > 0.0) {
            return bad("leg_ctrl.inner.error_scale", "must be positive (rad)");
        }
        if !(inner.kp >= 0.0
            && inner.kd >= 0.0
            && inner.learning_rate >= 0.0
            && inner.weight_range >= 0.0
            && inner.u_max >= 0.0
            && inner.pause_threshold >= 0.0)
        {
            return bad(
                "leg_ctrl.inner.kp",
                "gains, rates and ranges must not be negative",
            );
        }
        // eq. 37 for every leg that adapts
        for name in hexmesh_robot::LEG_NAMES {
            let m = l.method_of(name);
            if matches!(m, ForceMethod::Ad | ForceMethod::Af) {
                let bound = l.zeta_bound(m);
                if !(l.zeta > 0.0 && l.zeta < bound) {
                    return bad(
                        "leg_ctrl.zeta",
                        &format!(
                            "eq. 37 needs 0 < zeta < k b_d / (m_d + k b_d) = {bound:.5} for leg {name} \
                             ({m:?}, smallest damping {:.0} N s/m, k = 1 ms); zeta = {}",
                            l.min_damping(m),
                            l.zeta
                        ),
                    );
                }
            }
        }
        let e = &f.estimator;
        if !(e.contact_off_n < e.contact_on_n) {
            return bad(
                "estimator.contact_off_n",
                "must be below contact_on_n (hysteresis)",
            );
        }
        if !(0.0..=60.0).contains(&e.sinkage_memory_s) {
            return bad("estimator.sinkage_memory_s", "within 0 to 60 s (0: off)");
        }
        let p = &f.planner;
        if !hexmesh_robot::LEG_NAMES.contains(&p.rig_leg.as_str()) {
            return bad(
                "planner.rig_leg",
                &format!("not a leg: one of {:?}", hexmesh_robot::LEG_NAMES),
            );
        }
        if !(p.transition_time_s >= 0.0 && p.transition_time_s < p.step_time_s) {
            return bad("planner.transition_time_s", "must be in [0, step_time_s)");
        }
        if !(p.body_height > 0.0 && p.stand_time_s > 0.0) {
            return bad(
                "planner.body_height",
                "body height and stand time must be positive",
            );
        }
        // lockstep waits nest: each consumer must wait longer than the producer it waits for
        let waits = [
            (
                "planner.lockstep_input_timeout_ms",
                f.planner.lockstep_input_timeout_ms,
            ),
            (
                "leg_ctrl.lockstep_plan_timeout_ms",
                f.leg_ctrl.lockstep_plan_timeout_ms,
            ),
            (
                "sensor_io.lockstep_deadline_ms",
                f.sensor_io.lockstep_deadline_ms,
            ),
        ];
        for w in waits.windows(2) {
            if w[1].1 <= w[0].1 {
                return bad(
                    w[1].0,
                    &format!("must be longer than {} ({} ms)", w[0].0, w[0].1),
                );
            }
        }
        if let Some(p) = &f.plant {
            if p.lockstep_timeout_ms
                <= f.sensor_io.lockstep_deadline_ms + LOCKSTEP_BACKPRESSURE_MAX_MS
            {
                return bad(
                    "plant.lockstep_timeout_ms",
                    &format!(
                        "must exceed sensor_io.lockstep_deadline_ms plus the {LOCKSTEP_BACKPRESSURE_MAX_MS} ms a \
                         publisher may wait for a full subscriber"
                    ),
                );
            }
        }
        let mut seen = HashSet::new();
        for proc in &f.process {
            let at = |sp: std::ops::Range<usize>, key: &str, msg: String| {
                Err(ConfigError::at(name, t, sp.start, key, msg))
            };
            if !seen.insert(proc.name.get_ref().clone()) {
                return at(
                    proc.name.span(),
                    "process.name",
                    format!("duplicate process name `{}`", proc.name.get_ref()),
                );
            }
            if *proc.instances.get_ref() == 0 || *proc.instances.get_ref() > 64 {
                return at(
                    proc.instances.span(),
                    "process.instances",
                    "must be 1 to 64".into(),
                );
            }
            if !(-20..=19).contains(&proc.nice) {
                return at(proc.name.span(), "process.nice", "must be -20 to 19".into());
            }
            if !(0..=99).contains(&proc.rt_priority) {
                return at(
                    proc.name.span(),
                    "process.rt_priority",
                    "must be 0 to 99".into(),
                );
            }
            // NaN fails every comparison
            if !(proc.ready_timeout_s > 0.0 && proc.ready_timeout_s <= 600.0) {
                return at(
                    proc.name.span(),
                    "process.ready_timeout_s",
                    "must be a number in (0, 600] s".into(),
                );
            }
            for (key, v, hi) in [
                ("process.restart_backoff_s", proc.restart_backoff_s, 60.0),
                (
                    "process.restart_backoff_max_s",
                    proc.restart_backoff_max_s,
                    600.0,
                ),
                ("process.restart_window_s", proc.restart_window_s, 86_400.0),
            ] {
                if !(0.0..=hi).contains(&v) {
                    return at(
                        proc.name.span(),
                        key,
                        format!("must be a number in [0, {hi}] s"),
                    );
                }
            }
            if proc.restart_backoff_max_s < proc.restart_backoff_s {
                return at(
                    proc.name.span(),
                    "process.restart_backoff_max_s",
                    "must not be below restart_backoff_s".into(),
                );
            }
            if proc.binary.get_ref().trim().is_empty() {
                return at(
                    proc.binary.span(),
                    "process.binary",
                    "empty binary name".into(),
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hexmesh-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // one file per call: the tests run in parallel threads
        static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let p = dir.join(format!("launch-{n}.toml"));
        std::fs::write(&p, text).unwrap();
        p
    }

    const SHIPPED: &str = include_str!("../../launch.toml");

    #[test]
    fn shipped_launch_file_is_valid() {
        let l = Launch::load(&write(SHIPPED)).unwrap();
        assert_eq!(l.file.mesh.clock, ClockMode::Realtime);
        assert!(l.file.process.iter().any(|p| *p.instances.get_ref() == 6));
    }

    #[test]
    fn zeta_outside_eq_37_is_refused() {
        let with = |method: &str, zeta: &str| {
            SHIPPED.replace("method = \"ic\"", method).replacen(
                "zeta = 0.01 ",
                &format!("zeta = {zeta} "),
                1,
            )
        };
        // af with b_d 3e4 and Delta b down to -5000: bound 0.001 x 25000 / (100 + 25) = 0.2
        Launch::load(&write(&with("method = \"af\"", "0.19"))).unwrap();
        let text = with("methods = { RR = \"ad\" }", "0.3");
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(
            e.contains("leg_ctrl.zeta") && e.contains("eq. 37") && e.contains("RR"),
            "{e}"
        );
        let line = text.lines().position(|l| l.starts_with("zeta")).unwrap() + 1;
        assert!(e.contains(&format!(":{line}:")), "{e}");
        // without an adapting leg any zeta is accepted
        Launch::load(&write(&with("method = \"ic\"", "0.3"))).unwrap();
        let text = with("methods = { XX = \"af\" }", "0.01");
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(e.contains("`XX` is not a leg"), "{e}");
    }

    /// A fixed attitude and the posture chooser exclude each other; the contact ratio is a
    /// fraction of the vertical force, two of them.
    #[test]
    fn posture_settings_are_checked() {
        let roll = SHIPPED.replacen("[planner]\n", "[planner]\ntorso_roll_deg = 4.0\n", 1);
        let e = Launch::load(&write(&roll)).unwrap_err().to_string();
        assert!(e.contains("planner.torso_roll_deg"), "{e}");
        let fixed = without_posture(&roll);
        assert_eq!(
            Launch::load(&write(&fixed))
                .unwrap()
                .file
                .planner
                .torso_roll_deg,
            Some(4.0)
        );
        let e = Launch::load(&write(&fixed.replace("= 4.0", "= 45.0")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("within +-30 deg"), "{e}");
        let e = Launch::load(&write(
            &SHIPPED.replace("sinkage_memory_s = 1.0", "sinkage_memory_s = -1"),
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("estimator.sinkage_memory_s"), "{e}");
        for bad in ["[0.08, -0.1]", "[1.5, 0.1]", "[0.08]", "[nan, 0.1]"] {
            let text = SHIPPED.replace(
                "contact_ratio = [0.08, 0.12]",
                &format!("contact_ratio = {bad}"),
            );
            let e = Launch::load(&write(&text)).unwrap_err().to_string();
            assert!(e.contains("contact_ratio"), "{bad}: {e}");
        }
    }

    fn without_posture(text: &str) -> String {
        let mut skip = false;
        text.lines()
            .filter(|l| {
                if l.starts_with('[') {
                    skip = l.starts_with("[planner.posture]");
                }
                !skip
            })
            .map(|l| format!("{l}\n"))
            .collect()
    }

    #[test]
    fn unknown_key_names_line_and_key() {
        let text = SHIPPED.replacen("seed = ", "sede = 3\nseed = ", 1);
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(e.contains("`sede`"), "{e}");
        let line = text.lines().position(|l| l.starts_with("sede")).unwrap() + 1;
        assert!(e.contains(&format!(":{line}:")), "{e}");
    }

    #[test]
    fn duplicate_process_is_refused() {
        let text = format!("{SHIPPED}\n[[process]]\nname = \"plant\"\nbinary = \"hexsim\"\n");
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(e.contains("duplicate process name `plant`"), "{e}");
    }

    #[test]
    fn lockstep_waits_must_nest() {
        let text = SHIPPED.replacen(
            "lockstep_plan_timeout_ms = 1500",
            "lockstep_plan_timeout_ms = 900",
            1,
        );
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(
            e.contains("leg_ctrl.lockstep_plan_timeout_ms") && e.contains("longer than"),
            "{e}"
        );
    }

    #[test]
    fn impossible_capacity_is_refused() {
        let text = SHIPPED.replacen("max_subscribers = 12", "max_subscribers = 2", 1);
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(
            e.contains("services.max_subscribers") && e.contains("impossible"),
            "{e}"
        );
    }
}

//! `hexmesh experiment rig|robot|posture` (`obstacles` is [`crate::obstacles`]): the paper's
//! force-tracking comparisons and Table 3, run as lockstep meshes on the plant, scored from
//! their recordings (the leg's command sample and the plant's ground truth), printed as a
//! table and written as CSV and JSON, with one PNG per case.
//!
//! - `rig` (Fig. 10): `launch-single-leg.toml`, leg LM stepping every 2 s onto hard ground,
//!   foam, soil or sand, with a ramp and an accelerating desired force in support, per method
//!   of LM (the five standing legs keep IC).
//! - `robot` (Fig. 16, Table 4): the four-leg walk of `launch.toml` on hard ground and on the
//!   soft soil hillside, leg RR through swing, the 6000 N transition and support, per method,
//!   once with every leg under the method and once with RR alone under it; and with every leg
//!   on the 14 deg asphalt, flat sand (leg RR) and the foam patch (leg LM).
//!
//! Scores per touch-down of the studied leg, then the median over touch-downs with a 95 %
//! bootstrap interval (2000 resamples of the touch-downs, a fixed seed):
//! - settle time (the paper's): from the start of the support phase until the force stays
//!   within 10 % of the desired (at least 300 N) for 100 ms, s; and the same from the start of
//!   the transition (labelled);
//! - overshoot: the largest excess of the measured force over the desired in the transition
//!   and the support, per cent of the largest desired force there (0 when never above);
//! - steady-state error: RMS of F_r - F over the last 0.5 s of support, N;
//! - torso tilt error (the paper's): the largest change of the torso's pitch (truth) from its
//!   value at touch-down, within 1 s after it, degrees; and the largest of roll and pitch
//!   (labelled).
//!
//! Methods: `ic`, `ad`, `af`, `position`, and `ic-kdK` (IC with k_d = K, a labelled
//! sensitivity: the paper gives no k_d).

use anyhow::{bail, Context, Result};
use hexmesh_config::overrides::LaunchEdit;
use hexsim::terrain::{MaterialKind, Terrain};
use ipc_types::{names, Cycle, LEGS};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

#[derive(Debug, Clone, clap::Args)]
pub struct ExperimentArgs {
    /// `rig` (single leg, Fig. 10), `robot` (whole robot, Fig. 16 / Table 4), `posture`
    /// (energy per stride and per step for torso heights and pitches on slopes, Table 3),
    /// `attitude` (energy against the torso's pitch and roll on terrains that pitch and roll,
    /// Fig. 6), `obstacles` (stepping stones under position and force-position control,
    /// Fig. 13), `drive-force` (the cylinders' forces against the foot's position, Fig. 5) or
    /// `envelope` (the claimed 40 deg and 30 deg slopes, 1 m obstacle and 1.2 m trench).
    pub which: String,
    /// Methods to compare (`ic-kdK`: IC at k_d = K N/m, a sensitivity; `position-open`:
    /// position control on the timeline alone). Default: `ic,ad,af,ic-kd3e4,ic-kd1e5`, and
    /// `position-open,position,ic,af` for `obstacles`.
    #[arg(long, value_delimiter = ',')]
    pub methods: Vec<String>,
    /// Where the CSV, JSON, plots and the runs' launch files go (and the recordings, with
    /// `--keep-recordings`).
    #[arg(long, default_value = "experiments")]
    pub out: PathBuf,
    /// Keep every run's MCAP recording in `--out` (a 130 s robot run writes about 300 MB;
    /// without this each is deleted once scored).
    #[arg(long)]
    pub keep_recordings: bool,
    /// Seed of every run.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run every case in one process (`hexmesh sim`: the same payloads as the lockstep mesh,
    /// many times faster) instead of as a lockstep mesh.
    #[arg(long)]
    pub in_process: bool,
    /// Robot time of every run, s (default: each experiment's own).
    #[arg(long, value_parser = crate::args::duration_s)]
    pub duration: Option<f64>,
    /// A launch-file key set in every case's launch file before the case's own edits
    /// (repeatable, in order), as `hexmesh sim --set`: `--set leg_ctrl.schedule.enabled=true`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<hexmesh_config::overrides::Set>,
}

/// A shipped launch text, to be edited as TOML, with the files it names
/// made absolute: the runs' launch files go into `--out`, away from the repository `repo`.
fn absolute_paths(text: &str, repo: &Path) -> Result<LaunchEdit> {
    let mut e = LaunchEdit::parse(text).map_err(anyhow::Error::msg)?;
    e.absolute_paths(repo).map_err(anyhow::Error::msg)?;
    Ok(e)
}

/// The shipped launch file `launch` with `--set`'s edits, the files it names made absolute.
pub(crate) fn shipped(a: &ExperimentArgs, repo: &Path, launch: &str) -> Result<LaunchEdit> {
    let mut text =
        std::fs::read_to_string(repo.join(launch)).with_context(|| format!("reading {launch}"))?;
    for s in &a.set {
        text = hexmesh_config::overrides::apply(&text, s)
            .map_err(|m| anyhow::anyhow!("--set {s}: {m}"))?;
    }
    absolute_paths(&text, repo)
}

/// The planner's energy model (the one its posture network learns) and posture settings, from
/// the shipped launch file.
pub(crate) fn shipped_model(
    repo: &Path,
) -> Result<(planner::posture::EnergyModel, hexmesh_config::PostureConfig)> {
    let launch = hexmesh_config::Launch::load(&repo.join("launch.toml"))?;
    let robot = hexmesh_robot::RobotModel::load(&launch.robot_path)?;
    let pc = launch
        .file
        .planner
        .posture
        .clone()
        .context("launch.toml has no [planner.posture]")?;
    let model = planner::energy_model(
        &launch.file.planner,
        launch.file.mesh.cycle(),
        &pc,
        &robot,
        0.05,
    );
    Ok((model, pc))
}

/// A recorded lockstep run of the launch text `text` on `terrain` for `duration` s (unless
/// `--duration`), named `slug` in `--out`: this run's recording (an earlier one of that name
/// removed first).
pub(crate) fn recorded_run(
    a: &ExperimentArgs,
    exe: &Path,
    repo: &Path,
    slug: &str,
    text: &str,
    terrain: &str,
    duration: f64,
) -> Result<PathBuf> {
    let launch = a.out.join(format!("{slug}.toml"));
    std::fs::write(&launch, text)?;
    let rec = fresh(&a.out.join(format!("{slug}.mcap")))?;
    let status = lockstep(a, exe, &launch)
        .args(["--duration", &a.duration.unwrap_or(duration).to_string()])
        .arg("--terrain")
        .arg(repo.join(terrain))
        .arg("--record")
        .arg(&rec)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()?;
    if !status.success() {
        bail!("{slug} failed: {status}");
    }
    Ok(rec)
}

/// Removes a scored recording, unless `--keep-recordings`.
pub(crate) fn scored(a: &ExperimentArgs, rec: &Path) -> Result<()> {
    if !a.keep_recordings {
        std::fs::remove_file(rec).with_context(|| format!("removing {}", rec.display()))?;
    }
    Ok(())
}

/// The shipped launch file `launch` with `--set`'s edits and `method` (`ic`, `ad`, `af`,
/// `position`, `ic-kdK`) on every leg, or on leg `only` alone (the others under IC).
pub(crate) fn launch_for(
    a: &ExperimentArgs,
    repo: &Path,
    launch: &str,
    method: &str,
    only: Option<&str>,
) -> Result<LaunchEdit> {
    let mut e = shipped(a, repo, launch)?;
    // `ic-kdK`: IC with the target stiffness K
    let (law, k_d) = match method.strip_prefix("ic-kd") {
        Some(k) => (
            "ic",
            Some(
                k.parse::<f64>()
                    .ok()
                    .filter(|k| k.is_finite() && *k >= 0.0)
                    .with_context(|| format!("method `{method}`: ic-kd and a k_d, N/m"))?,
            ),
        ),
        None => (method, None),
    };
    if let Some(k) = k_d {
        e.replace("leg_ctrl.k_d", k).map_err(anyhow::Error::msg)?;
    }
    let all = match only {
        Some(name) => {
            e.set(&format!("leg_ctrl.methods.{name}"), law)
                .map_err(anyhow::Error::msg)?;
            "ic"
        }
        None => law,
    };
    e.replace("leg_ctrl.method", all)
        .map_err(anyhow::Error::msg)?;
    Ok(e)
}

/// `rec` with an earlier run's recording of that name removed: the recorder never overwrites
/// a file (it writes beside it under a new name), and this run's scores must be read from this
/// run's recording.
fn fresh(rec: &Path) -> Result<PathBuf> {
    match std::fs::remove_file(rec) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("removing {}", rec.display())),
    }
    Ok(rec.to_path_buf())
}

/// A lockstep run of `launch`: the mesh (`hexmesh launch --clock lockstep`) or the same work
/// in one process (`hexmesh sim`).
fn lockstep(a: &ExperimentArgs, exe: &Path, launch: &Path) -> Command {
    let mut c = Command::new(exe);
    if a.in_process {
        c.arg("sim").arg(launch);
    } else {
        c.arg("launch").arg(launch).args(["--clock", "lockstep"]);
    }
    c.args(["--seed", &a.seed.to_string()]);
    c
}

/// One configuration to run: a launch file, a terrain and edits to the launch text.
struct Case {
    name: String,
    launch: &'static str,
    terrain: &'static str,
    leg: usize,
    /// Only this leg runs the compared method.
    only: Option<&'static str>,
    duration: f64,
    /// Launch-file keys set for this case (`planner.rig_profile`).
    edits: Vec<(&'static str, String)>,
}

/// A median over touch-downs and its 95 % bootstrap interval.
#[derive(Debug, Default, Clone, Copy, serde::Serialize)]
pub struct Stat {
    pub median: f64,
    pub lo: f64,
    pub hi: f64,
}

impl Stat {
    /// Of `v` (NaN when empty): 2000 resamples with replacement, seeded, their medians' 2.5
    /// and 97.5 % quantiles.
    pub fn of(v: &[f64]) -> Stat {
        use rand::{Rng, SeedableRng};
        if v.is_empty() {
            return Stat {
                median: f64::NAN,
                lo: f64::NAN,
                hi: f64::NAN,
            };
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed);
        let mut medians = Vec::with_capacity(BOOTSTRAP);
        let mut draw = vec![0.0; v.len()];
        for _ in 0..BOOTSTRAP {
            for d in draw.iter_mut() {
                *d = v[rng.random_range(0..v.len())];
            }
            medians.push(median(&mut draw));
        }
        medians.sort_by(f64::total_cmp);
        Stat {
            median: median(&mut v.to_vec()),
            lo: hexmesh_stats::quantile(&medians, 0.025).unwrap_or(f64::NAN),
            hi: hexmesh_stats::quantile(&medians, 0.975).unwrap_or(f64::NAN),
        }
    }
}

/// Bootstrap resamples per interval.
const BOOTSTRAP: usize = 2000;

/// One touch-down's scores.
#[derive(Debug, Default, Clone, Copy, serde::Serialize)]
pub struct TouchDown {
    pub settle_support_s: f64,
    pub settle_transition_s: f64,
    pub overshoot_pct: f64,
    /// NaN without a support tail.
    pub steady_rms_n: f64,
    /// NaN without the truth's attitude at touch-down.
    pub pitch_err_deg: f64,
    pub tilt_deg: f64,
}

#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct Score {
    pub case: String,
    pub method: String,
    pub touchdowns: usize,
    pub settle_support_s: Stat,
    pub settle_transition_s: Stat,
    pub overshoot_pct: Stat,
    pub steady_rms_n: Stat,
    pub pitch_err_deg: Stat,
    pub tilt_deg: Stat,
    /// What the studied foot landed on.
    pub ground: Ground,
    pub each: Vec<TouchDown>,
}

impl Score {
    fn of(case: &str, method: &str, each: Vec<TouchDown>) -> Score {
        let stat = |f: fn(&TouchDown) -> f64| {
            let v: Vec<f64> = each.iter().map(f).filter(|x| x.is_finite()).collect();
            Stat::of(&v)
        };
        Score {
            case: case.into(),
            method: method.into(),
            touchdowns: each.len(),
            settle_support_s: stat(|t| t.settle_support_s),
            settle_transition_s: stat(|t| t.settle_transition_s),
            overshoot_pct: stat(|t| t.overshoot_pct),
            steady_rms_n: stat(|t| t.steady_rms_n),
            pitch_err_deg: stat(|t| t.pitch_err_deg),
            tilt_deg: stat(|t| t.tilt_deg),
            ground: Ground::default(),
            each,
        }
    }
}

/// The median by the one quantile rule (nearest rank: the lower middle of an even count).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    hexmesh_stats::quantile(v, 0.5).unwrap_or(f64::NAN)
}

/// Torso roll and pitch from the ground truth, by cycle.
type Attitude = BTreeMap<u64, [f64; 2]>;

/// Every foot's true position (x, y) and the contact mask, by cycle.
type Feet = BTreeMap<u64, ([[f64; 2]; LEGS], u32)>;

/// What the studied foot lands on, over a run's touch-downs: the material under it where it
/// first touches, and whether that spot is fresh (no foot left a rut in the soil there before:
/// the plant reloads from a rut whose centre lies within a foot radius).
#[derive(Debug, Default, Clone, PartialEq, serde::Serialize)]
pub struct Ground {
    pub hard: usize,
    pub foam: usize,
    pub soil: usize,
    pub fresh: usize,
}

impl Ground {
    fn label(&self) -> String {
        let n = self.hard + self.foam + self.soil;
        format!(
            "hard {}, foam {}, soil {}; fresh {} of {n}",
            self.hard, self.foam, self.soil, self.fresh
        )
    }
}

/// The ground under `leg` at each touch-down of `cmds` (swing to transition), from `feet`.
pub fn grounds(cmds: &[Value], feet: &Feet, leg: usize, terrain: &Terrain) -> Ground {
    let ph = |c: &Value| c["phase"].as_u64().unwrap_or(99);
    let seq = |c: &Value| c["header"]["seq"].as_u64().unwrap_or(0);
    let radius = terrain.materials.soil.foot_radius;
    let mut g = Ground::default();
    // ruts: where a foot left the soil, in order
    let mut ruts: Vec<(u64, [f64; 2])> = Vec::new();
    let mut last: Option<u32> = None;
    for (&s, (xy, mask)) in feet {
        if let Some(m) = last {
            for (l, p) in xy.iter().enumerate() {
                let left = m & (1 << l) != 0 && mask & (1 << l) == 0;
                if left && terrain.material_at(p[0], p[1]) == MaterialKind::Soil {
                    ruts.push((s, *p));
                }
            }
        }
        last = Some(*mask);
    }
    for i in 1..cmds.len() {
        if !(ph(&cmds[i - 1]) == 0 && ph(&cmds[i]) == 1) {
            continue;
        }
        let t0 = seq(&cmds[i]);
        // where the foot first touches from the touch-down on (within 1 s), else where it is
        let Some((&t, (xy, _))) = feet
            .range(t0..t0 + 1000)
            .find(|(_, (_, m))| m & (1 << leg) != 0)
            .or_else(|| feet.range(t0..).next())
        else {
            continue;
        };
        let p = xy[leg];
        match terrain.material_at(p[0], p[1]) {
            MaterialKind::Hard => g.hard += 1,
            MaterialKind::Foam => g.foam += 1,
            MaterialKind::Soil => g.soil += 1,
        }
        let rutted = ruts
            .iter()
            .take_while(|(s, _)| *s < t)
            .any(|(_, r)| (r[0] - p[0]).hypot(r[1] - p[1]) <= radius);
        if !rutted {
            g.fresh += 1;
        }
    }
    g
}

/// Reads the studied leg's commands, the truth's attitude and every foot by cycle.
fn read(file: &Path, leg: usize) -> Result<(Vec<Value>, Attitude, Feet)> {
    let data = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
    let topic = format!("/{}", names::LEG_COMMAND[leg]);
    let mut cmds = Vec::new();
    let mut att = BTreeMap::new();
    let mut feet = BTreeMap::new();
    let mut decoder = recorder::decode::Decoder::default();
    for m in mcap::MessageStream::new(&data)? {
        let m = m?;
        if m.channel.topic == topic {
            cmds.push(decoder.value(&m)?);
        } else if m.channel.topic.strip_prefix('/') == Some(names::TRUTH) {
            let v: Value = decoder.value(&m)?;
            let seq = v["header"]["seq"].as_u64().unwrap_or(0);
            let rpy = &v["rpy"];
            att.insert(
                seq,
                [
                    rpy[0].as_f64().unwrap_or(0.0),
                    rpy[1].as_f64().unwrap_or(0.0),
                ],
            );
            let at = |l: usize, k: &str| v["foot_pos"][l][k].as_f64().unwrap_or(f64::NAN);
            let xy = core::array::from_fn(|l| [at(l, "x"), at(l, "y")]);
            let mask = v["contact_mask"].as_u64().unwrap_or(0) as u32;
            feet.insert(seq, (xy, mask));
        }
    }
    cmds.sort_by_key(|c| c["header"]["seq"].as_u64().unwrap_or(0));
    Ok((cmds, att, feet))
}

/// The control cycle a recording ran at: robot time over cycles between its first and last
/// command.
fn cycle_of(cmds: &[Value]) -> Result<Cycle> {
    let at = |c: &Value| {
        let h = &c["header"];
        (
            h["seq"].as_u64().unwrap_or(0),
            h["robot_time_ns"].as_u64().unwrap_or(0),
        )
    };
    let (first, last) = (
        at(cmds.first().context("no commands recorded")?),
        at(cmds.last().context("no commands recorded")?),
    );
    let (n, ns) = (
        last.0.saturating_sub(first.0),
        last.1.saturating_sub(first.1),
    );
    if n == 0 || ns % n != 0 {
        bail!("cannot tell the cycle: {ns} ns of robot time over {n} cycles");
    }
    Cycle::from_us(((ns / n) / 1000) as u32).map_err(anyhow::Error::msg)
}

/// The first cycle of `window` (its index, s) from which the force stays in the band for
/// `hold` cycles; the window's length when it never does.
fn settle(window: &[&Value], hold: u64, cycle: Cycle) -> f64 {
    let f = |c: &Value, k: &str| c[k].as_f64().unwrap_or(0.0);
    let inside = |c: &Value| {
        let fr = f(c, "force_desired");
        (fr - f(c, "force_measured")).abs() <= (0.1 * fr).max(300.0)
    };
    let mut run = 0u64;
    for (k, c) in window.iter().enumerate() {
        if inside(c) {
            run += 1;
            if run >= hold {
                return cycle.time_s(k as u64 + 1 - run);
            }
        } else {
            run = 0;
        }
    }
    cycle.time_s(window.len() as u64)
}

/// Scores one recording of commands every `cycle`, a record per touch-down.
pub fn score(cmds: &[Value], att: &Attitude, cycle: Cycle) -> Vec<TouchDown> {
    // the band must hold 0.1 s; the steady error is of the last 0.5 s; the tilt within 1 s
    let (hold, tail_n, tilt_n) = (cycle.cycles(0.1), cycle.cycles(0.5), cycle.cycles(1.0));
    let f = |c: &Value, k: &str| c[k].as_f64().unwrap_or(0.0);
    let ph = |c: &Value| c["phase"].as_u64().unwrap_or(99);
    let seq = |c: &Value| c["header"]["seq"].as_u64().unwrap_or(0);
    let mut out = Vec::new();
    let mut i = 1;
    while i < cmds.len() {
        // a touch-down: swing (0) followed by transition (1)
        if !(ph(&cmds[i - 1]) == 0 && ph(&cmds[i]) == 1) {
            i += 1;
            continue;
        }
        let start = i;
        let mut end = start;
        while end < cmds.len() && matches!(ph(&cmds[end]), 1 | 2) {
            end += 1;
        }
        let window: Vec<&Value> = cmds[start..end].iter().collect();
        let support: Vec<&Value> = window.iter().copied().filter(|c| ph(c) == 2).collect();
        let tail = &support[support.len().saturating_sub(tail_n as usize)..];
        let steady_rms_n = if tail.is_empty() {
            f64::NAN
        } else {
            let sq: f64 = tail
                .iter()
                .map(|c| (f(c, "force_desired") - f(c, "force_measured")).powi(2))
                .sum();
            (sq / tail.len() as f64).sqrt()
        };
        // the largest excess over the desired, per cent of the largest desired
        let peak_desired = window
            .iter()
            .map(|c| f(c, "force_desired"))
            .fold(0.0f64, f64::max);
        let overshoot_pct = if peak_desired > 0.0 {
            let excess = window
                .iter()
                .map(|c| f(c, "force_measured") - f(c, "force_desired"))
                .fold(0.0f64, f64::max);
            100.0 * excess / peak_desired
        } else {
            f64::NAN
        };
        let t0 = seq(&cmds[start]);
        let (pitch_err_deg, tilt_deg) = match att.get(&t0) {
            Some(a0) => {
                let (mut p, mut t) = (0.0f64, 0.0f64);
                for (_, a) in att.range(t0..t0 + tilt_n) {
                    let (dr, dp) = ((a[0] - a0[0]).abs(), (a[1] - a0[1]).abs());
                    p = p.max(dp);
                    t = t.max(dr.max(dp));
                }
                (p.to_degrees(), t.to_degrees())
            }
            None => (f64::NAN, f64::NAN),
        };
        out.push(TouchDown {
            settle_support_s: settle(&support, hold, cycle),
            settle_transition_s: settle(&window, hold, cycle),
            overshoot_pct,
            steady_rms_n,
            pitch_err_deg,
            tilt_deg,
        });
        i = end.max(i + 1);
    }
    out
}

fn cases(which: &str) -> Result<Vec<Case>> {
    let mut out = Vec::new();
    match which {
        "rig" => {
            for (tname, terrain) in [
                ("hard", "terrain/flat-hard.toml"),
                ("foam", "terrain/foam-patch.toml"),
                ("soil", "terrain/soil-patch.toml"),
                ("sand", "terrain/flat-sand.toml"),
            ] {
                for profile in ["ramp", "accelerating"] {
                    out.push(Case {
                        name: format!("rig {tname} {profile}"),
                        launch: "launch-single-leg.toml",
                        terrain,
                        leg: 1,
                        only: Some("LM"),
                        // a step every 2 s: ten touch-downs after the stand-up, one on each
                        // of launch-single-leg.toml's fresh footholds
                        duration: 26.0,
                        edits: vec![("planner.rig_profile", profile.to_string())],
                    });
                }
            }
        }
        "robot" => {
            // the paper's hard and soft ground, leg RR, with every leg and with RR alone (the
            // others under IC); asphalt and sand with every leg; foam with every leg, leg LM
            // (the strip lies along LM's whole track)
            for (tname, terrain, leg, alone) in [
                ("hard", "terrain/flat-hard.toml", 5, true),
                ("soft", "terrain/hillside-soil-10.toml", 5, true),
                ("asphalt", "terrain/asphalt-14.toml", 5, false),
                ("foam", "terrain/foam-strip.toml", 1, false),
                ("sand", "terrain/flat-sand.toml", 5, false),
            ] {
                let rr = [("all legs", None), ("RR only", Some("RR"))];
                for (suffix, only) in rr.into_iter().take(if alone { 2 } else { 1 }) {
                    out.push(Case {
                        name: format!("robot {tname} {suffix}"),
                        launch: "launch.toml",
                        terrain,
                        leg,
                        only,
                        // a foot lands once a 9 s stride: ten or more after the stand-up
                        // (on sand the feet search longer: 8-10 in 130 s; LM on the foam
                        // strip 9-10)
                        duration: match tname {
                            "sand" => 170.0,
                            "foam" => 150.0,
                            _ => 130.0,
                        },
                        edits: Vec::new(),
                    });
                }
            }
        }
        w => bail!(
            "unknown experiment `{w}`: rig, robot, posture, attitude, obstacles, drive-force or envelope"
        ),
    }
    Ok(out)
}

/// The studied leg's force and the torso's roll and pitch around its second touch-down, every
/// method on one figure (the paper's Fig. 10 and 16).
fn plot_case(path: &Path, case: &Case, runs: &[(String, Vec<Value>, Attitude)]) -> Result<()> {
    use crate::plot::{figure, Panel, Series};
    let Some((_, first, _)) = runs.first() else {
        return Ok(());
    };
    let ph = |c: &Value| c["phase"].as_u64().unwrap_or(99);
    let seq = |c: &Value| c["header"]["seq"].as_u64().unwrap_or(0);
    let downs: Vec<usize> = (1..first.len())
        .filter(|&i| ph(&first[i - 1]) == 0 && ph(&first[i]) == 1)
        .collect();
    let Some(&td) = downs.get(1).or(downs.first()) else {
        return Ok(());
    };
    let t0 = seq(&first[td]);
    let mut end = td;
    while end < first.len() && matches!(ph(&first[end]), 1 | 2) {
        end += 1;
    }
    let cycle = cycle_of(first)?;
    let margin = cycle.cycles(0.3);
    let (from, to) = (
        t0.saturating_sub(margin),
        seq(&first[end.min(first.len() - 1)]) + margin,
    );
    let t = |s: u64| cycle.time_s(s) - cycle.time_s(t0);
    let f = |c: &Value, k: &str| c[k].as_f64().unwrap_or(0.0);
    let window = |cmds: &[Value]| -> Vec<Value> {
        cmds.iter()
            .filter(|c| (from..=to).contains(&seq(c)))
            .cloned()
            .collect()
    };
    let mut force = vec![Series {
        name: "desired".into(),
        colour: 0,
        points: window(first)
            .iter()
            .map(|c| (t(seq(c)), f(c, "force_desired")))
            .collect(),
    }];
    let (mut roll, mut pitch) = (Vec::new(), Vec::new());
    for (i, (method, cmds, att)) in runs.iter().enumerate() {
        force.push(Series {
            name: method.to_uppercase(),
            colour: i + 1,
            points: window(cmds)
                .iter()
                .map(|c| (t(seq(c)), f(c, "force_measured")))
                .collect(),
        });
        let a0 = att.get(&t0).copied().unwrap_or_default();
        for (k, out) in [(0, &mut roll), (1, &mut pitch)] {
            out.push(Series {
                name: method.to_uppercase(),
                colour: i + 1,
                points: att
                    .range(from..=to)
                    .map(|(s, a)| (t(*s), (a[k] - a0[k]).to_degrees()))
                    .collect(),
            });
        }
    }
    figure(
        path,
        &format!(
            "{}: leg {} force and torso attitude around a touch-down",
            case.name,
            hexmesh_robot::LEG_NAMES[case.leg]
        ),
        "time from touch-down, s",
        &[
            Panel {
                y_label: "foot force, N".into(),
                series: force,
            },
            Panel {
                y_label: "roll change, deg".into(),
                series: roll,
            },
            Panel {
                y_label: "pitch change, deg".into(),
                series: pitch,
            },
        ],
    )
}

/// `posture` (Table 3): energy of a stride walking up the 10 and 14 deg soil hillsides for
/// torso heights and pitches, from the plant's energy meter (the last complete stride, LF
/// touch-down to touch-down, of a 30 s walk). A run whose torso touched the ground, or came
/// within 2 cm of it, is marked instead.
fn posture(a: &ExperimentArgs) -> Result<i32> {
    let repo = std::env::current_dir()?;
    let exe = std::env::current_exe()?;
    std::fs::create_dir_all(&a.out)?;
    let heights = [0.3, 0.35, 0.4, 0.45, 0.5];
    let pitches: [f64; 7] = [0.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0];
    let mut rows = Vec::new();
    let base = shipped(a, &repo, "launch.toml")?.to_string();
    let run =
        |slug: &str, text: &str, terrain: &str| posture_run(a, &exe, &repo, slug, text, terrain);
    // the planner's model first: its optimum roll on each slope gets a grid of its own
    let (model, pc) = shipped_model(&repo)?;
    let slope_of = |slope: i32| planner::posture::Slope {
        pitch: -(slope as f64).to_radians(),
        roll: 0.0,
    };
    // per slope: (roll, heights) of each grid, the model's optimum solved once
    let grid_of = |slope: i32| -> Vec<(f64, &[f64])> {
        let roll = planner::posture::optimise(&model, slope_of(slope))
            .map_or(0.0, |p| p.roll.to_degrees().round());
        // the rolled grid only near the ground: the level one shows energy rising with height
        let mut g: Vec<(f64, &[f64])> = vec![(0.0, &heights[..])];
        if roll != 0.0 {
            g.push((roll, &heights[..3]));
        }
        g
    };
    let all_grids = [(10, grid_of(10)), (14, grid_of(14))];
    let grids = |slope: i32| {
        all_grids
            .iter()
            .find(|(s, _)| *s == slope)
            .map_or(Vec::new(), |(_, g)| g.clone())
    };
    let runs: usize = all_grids
        .iter()
        .flat_map(|(_, g)| g.iter().map(|(_, hs)| hs.len() * pitches.len()))
        .sum();
    let progress = crate::progress::Progress::new("experiment posture", runs);
    for (slope, terrain) in [
        (10, "terrain/hillside-soil-10.toml"),
        (14, "terrain/hillside-soil-14.toml"),
    ] {
        for (roll, hs) in grids(slope) {
            for &h in hs {
                for p in pitches {
                    let mut e = LaunchEdit::parse(&base).map_err(anyhow::Error::msg)?;
                    e.remove("planner.posture")
                        .and_then(|e| e.replace("planner.body_height", h))
                        .and_then(|e| e.set("planner.torso_pitch_deg", (p * 10.0).round() / 10.0))
                        .map_err(anyhow::Error::msg)?;
                    if roll != 0.0 {
                        e.set("planner.torso_roll_deg", (roll * 10.0).round() / 10.0)
                            .map_err(anyhow::Error::msg)?;
                    }
                    let text = e.to_string();
                    let slug = format!("posture-{slope}-{h}-{p}-r{roll}");
                    eprintln!(
                        "experiment: {slope} deg, height {h} m, pitch {p} deg, roll {roll} deg ..."
                    );
                    let (ok, s) = run(&slug, &text, terrain)?;
                    progress.tick();
                    rows.push(posture_row(slope, h, p, roll, ok, &s));
                }
            }
        }
    }
    print_measured_tables(&rows, &grids, &pitches);
    // the model's view of the same grids, and the planner's own choice on each slope
    println!(
        "\nthe planner's energy model on the same grid, kJ (a dash: infeasible for the planner)"
    );
    let mut choices = Vec::new();
    for slope in [10, 14] {
        let sl = slope_of(slope);
        for (roll, hs) in grids(slope) {
            print_table(slope, roll, hs, &pitches, |h, p| {
                let pose = planner::posture::Posture {
                    height: h,
                    pitch: -p.to_radians(),
                    roll: roll.to_radians(),
                };
                model
                    .cost(&pose, &sl)
                    .is_finite()
                    .then(|| model.evaluate(&pose, &sl).energy / 1e3)
            });
        }
        let terrain = format!("terrain/hillside-soil-{slope}.toml");
        eprintln!("experiment: {slope} deg, the planner's own posture ...");
        let (ok, s) = run(&format!("posture-{slope}-planner"), &base, &terrain)?;
        let best = measured_optimum(&rows, slope, pc.min_clearance_m);
        choices.push(planner_choice(slope, ok, &s, best));
    }
    print_choices(&choices);
    std::fs::write(
        a.out.join("posture.json"),
        serde_json::to_vec_pretty(&serde_json::json!({ "grid": rows, "planner": choices }))?,
    )?;
    Ok(0)
}

/// One lockstep walk of `posture`: the launch text `text` on `terrain`; whether it ran, and
/// its summary.
pub(crate) fn posture_run(
    a: &ExperimentArgs,
    exe: &Path,
    repo: &Path,
    slug: &str,
    text: &str,
    terrain: &str,
) -> Result<(bool, Value)> {
    let launch = a.out.join(format!("{slug}.toml"));
    std::fs::write(&launch, text)?;
    let summary = a.out.join(format!("{slug}.json"));
    let mut c = lockstep(a, exe, &launch);
    if !a.in_process {
        c.arg("--no-record"); // one process records only when asked
    }
    let status = c
        .args(["--duration", &a.duration.unwrap_or(30.0).to_string()])
        .arg("--terrain")
        .arg(repo.join(terrain))
        .arg("--summary-json")
        .arg(&summary)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()?;
    let s: Value = serde_json::from_slice(&std::fs::read(&summary)?)?;
    Ok((status.success(), s))
}

/// One cell of the `posture` grid: valid when it ran, the torso kept 2 cm clear of the
/// ground without touching it, and a stride's energy was metered.
fn posture_row(slope: i32, h: f64, p: f64, roll: f64, ran: bool, s: &Value) -> Value {
    let pl = &s["plant"];
    let end = &pl["end_truth"];
    let clear = end["torso_clearance_m"].as_f64().unwrap_or(0.0);
    let touched = end["torso_ground_force_n"].as_f64().unwrap_or(1.0) > 0.0;
    let energy = pl["stride_energy_j"].as_f64().unwrap_or(0.0);
    let ok = ran && !touched && clear > 0.02 && energy > 0.0;
    let step = s["stride_energy"]["step_j"].as_f64().unwrap_or(f64::NAN);
    serde_json::json!({
        "slope_deg": slope, "height_m": h, "pitch_deg": p, "roll_deg": roll,
        "stride_energy_kj": energy / 1e3, "step_energy_kj": step / 1e3,
        "cost_of_transport": s["stride_energy"]["cost_of_transport"],
        "end_clearance_m": clear,
        "end_pitch_deg": end["rpy_deg"][1], "valid": ok,
    })
}

/// The measured grids of `posture`: the stride's and the step's energy, a table per slope
/// and roll.
fn print_measured_tables<'g>(
    rows: &[Value],
    grids: &dyn Fn(i32) -> Vec<(f64, &'g [f64])>,
    pitches: &[f64],
) {
    for (key, title) in [
        (
            "stride_energy_kj",
            "energy of the last complete stride, kJ (a dash: torso on or within 2 cm of the ground)",
        ),
        (
            "step_energy_kj",
            "energy of one step, kJ (paper Table 3: energy in each step; the last stride's mean power times the step time)",
        ),
    ] {
        println!("\n{title}");
        for slope in [10, 14] {
            for (roll, hs) in grids(slope) {
                print_table(slope, roll, hs, pitches, |h, p| {
                    let r = rows.iter().find(|r| {
                        r["slope_deg"] == slope
                            && r["height_m"] == h
                            && r["pitch_deg"] == p
                            && r["roll_deg"] == roll
                    })?;
                    (r["valid"] == true).then(|| r[key].as_f64().unwrap_or(f64::NAN))
                });
            }
        }
    }
}

/// The least stride energy among the valid runs on `slope` that kept the planner's safety
/// zone (eq. 7-10), or null.
fn measured_optimum(rows: &[Value], slope: i32, min_clearance_m: f64) -> Value {
    rows.iter()
        .filter(|r| r["slope_deg"] == slope && r["valid"] == true)
        .filter(|r| r["end_clearance_m"].as_f64().unwrap_or(0.0) >= min_clearance_m)
        .min_by(|x, y| {
            let e = |r: &Value| r["stride_energy_kj"].as_f64().unwrap_or(f64::INFINITY);
            e(x).total_cmp(&e(y))
        })
        .cloned()
        .unwrap_or(Value::Null)
}

/// The planner's own posture on `slope` (its run `s`) beside the measured optimum `best`.
fn planner_choice(slope: i32, ok: bool, s: &Value, best: Value) -> Value {
    let cur = &s["planner"]["posture"]["current"];
    let (h, p) = (
        cur["height_m"].as_f64().unwrap_or(f64::NAN),
        cur["pitch_up_deg"].as_f64().unwrap_or(f64::NAN),
    );
    let energy = s["plant"]["stride_energy_j"].as_f64().unwrap_or(0.0) / 1e3;
    let (bh, bp) = (
        best["height_m"].as_f64().unwrap_or(f64::NAN),
        best["pitch_deg"].as_f64().unwrap_or(f64::NAN),
    );
    serde_json::json!({
        "slope_deg": slope, "ran": ok, "height_m": h, "pitch_deg": p,
        "stride_energy_kj": energy, "roll_deg": cur["roll_deg"],
        "measured_optimum": best,
        "height_off_mm": (h - bh) * 1e3, "pitch_off_deg": p - bp,
    })
}

/// The planner's own posture on each slope against the measured optimum.
fn print_choices(choices: &[Value]) {
    println!();
    for c in choices {
        let f = |k: &str| c[k].as_f64().unwrap_or(f64::NAN);
        let m = &c["measured_optimum"];
        println!(
            "{} deg: the planner chose height {:.3} m, pitch {:.1} deg, roll {:.1} deg ({:.1} kJ a \
             stride); the measured optimum with the safety zone kept is {:.2} m, {:.0} deg, roll \
             {:.0} deg ({:.1} kJ): {:+.0} mm, {:+.1} deg",
            c["slope_deg"],
            f("height_m"),
            f("pitch_deg"),
            f("roll_deg"),
            f("stride_energy_kj"),
            m["height_m"].as_f64().unwrap_or(f64::NAN),
            m["pitch_deg"].as_f64().unwrap_or(f64::NAN),
            m["roll_deg"].as_f64().unwrap_or(f64::NAN),
            m["stride_energy_kj"].as_f64().unwrap_or(f64::NAN),
            f("height_off_mm"),
            f("pitch_off_deg"),
        );
    }
}

/// One slope's table at one roll: a row per height, a column per pitch, kJ or a dash.
fn print_table(
    slope: i32,
    roll: f64,
    heights: &[f64],
    pitches: &[f64],
    cell: impl Fn(f64, f64) -> Option<f64>,
) {
    let head: Vec<String> = pitches.iter().map(|p| format!("pitch {p:>4.1}")).collect();
    println!(
        "\n{slope} deg uphill, roll {roll:>4.1}    {}",
        head.join("  ")
    );
    for &h in heights {
        let cells: Vec<String> = pitches
            .iter()
            .map(|&p| match cell(h, p) {
                Some(v) => format!("{v:>10.1}"),
                None => format!("{:>10}", "-"),
            })
            .collect();
        println!("height {h:.2} m  {}", cells.join(" "));
    }
}

/// The scores' columns: name, heading, value.
type Metric = (&'static str, &'static str, fn(&Score) -> Stat);
const METRICS: [Metric; 6] = [
    ("settle_support_s", "settle s (support)", |s| {
        s.settle_support_s
    }),
    ("settle_transition_s", "settle s (transition)", |s| {
        s.settle_transition_s
    }),
    ("overshoot_pct", "overshoot %", |s| s.overshoot_pct),
    ("pitch_err_deg", "pitch error deg", |s| s.pitch_err_deg),
    ("tilt_deg", "max(roll, pitch) deg", |s| s.tilt_deg),
    ("steady_rms_n", "steady RMS N", |s| s.steady_rms_n),
];

/// One table per metric: a row per case and method, the median and its 95 % interval.
fn print_scores(scores: &[Score]) {
    println!("\nground under the studied foot at its touch-downs");
    for s in scores {
        println!("{:<26} {:<9} {}", s.case, s.method, s.ground.label());
    }
    for (_, heading, get) in METRICS {
        println!("\n{heading}: median [95 % bootstrap interval] over the touch-downs");
        println!("{:<26} {:<9} {:>5}  {:>30}", "case", "method", "n", heading);
        for s in scores {
            let st = get(s);
            let p = if st.median.abs() >= 100.0 { 0 } else { 3 };
            println!(
                "{:<26} {:<9} {:>5}  {:>12.p$} [{:.p$}, {:.p$}]",
                s.case, s.method, s.touchdowns, st.median, st.lo, st.hi
            );
        }
    }
}

/// The launch text without its `[planner.posture]` section (the grid sets height and pitch).
pub fn run(a: ExperimentArgs) -> Result<i32> {
    if a.which == "posture" {
        return posture(&a);
    }
    let repo = std::env::current_dir()?;
    let exe = std::env::current_exe()?;
    std::fs::create_dir_all(&a.out)?;
    if a.which == "obstacles" {
        return crate::obstacles::run(&a);
    }
    if a.which == "attitude" {
        return crate::attitude::run(&a);
    }
    if a.which == "envelope" {
        return crate::envelope::run(&a);
    }
    if a.which == "drive-force" {
        return crate::drive_force::run(&a.out);
    }
    let mut a = a;
    if a.methods.is_empty() {
        a.methods = ["ic", "ad", "af", "ic-kd3e4", "ic-kd1e5"]
            .map(String::from)
            .to_vec();
    }
    let mut scores = Vec::new();
    let cases = cases(&a.which)?;
    let progress = crate::progress::Progress::new("experiment", cases.len() * a.methods.len());
    for case in cases {
        let mut runs: Vec<(String, Vec<Value>, Attitude)> = Vec::new();
        let terrain = Terrain::load(&repo.join(case.terrain))
            .with_context(|| format!("terrain {}", case.terrain))?;
        for method in &a.methods {
            let mut e = launch_for(&a, &repo, case.launch, method, case.only)?;
            for (key, value) in &case.edits {
                e.set(key, value.as_str()).map_err(anyhow::Error::msg)?;
            }
            let slug = format!("{}-{method}", case.name.replace(' ', "-"));
            eprintln!("experiment: {} with {method} ...", case.name);
            let rec = recorded_run(
                &a,
                &exe,
                &repo,
                &slug,
                &e.to_string(),
                case.terrain,
                case.duration,
            )?;
            let (cmds, att, feet) = read(&rec, case.leg)?;
            scored(&a, &rec)?;
            let each = score(&cmds, &att, cycle_of(&cmds)?);
            let mut s = Score::of(&case.name, method, each);
            s.ground = grounds(&cmds, &feet, case.leg, &terrain);
            scores.push(s);
            runs.push((method.clone(), cmds, att));
            progress.tick();
        }
        let png = a.out.join(format!("{}.png", case.name.replace(' ', "-")));
        plot_case(&png, &case, &runs)?;
    }
    print_scores(&scores);
    let mut csv = String::from("case,method,touchdowns");
    for m in METRICS {
        csv.push_str(&format!(",{0},{0}_lo,{0}_hi", m.0));
    }
    csv.push('\n');
    for s in &scores {
        csv.push_str(&format!("{},{},{}", s.case, s.method, s.touchdowns));
        for (_, _, get) in METRICS {
            let st = get(s);
            csv.push_str(&format!(",{:.4},{:.4},{:.4}", st.median, st.lo, st.hi));
        }
        csv.push('\n');
    }
    std::fs::write(a.out.join(format!("{}.csv", a.which)), csv)?;
    std::fs::write(
        a.out.join(format!("{}.json", a.which)),
        serde_json::to_vec_pretty(&scores)?,
    )?;
    println!(
        "\n{}CSV, JSON and PNG plots in {}",
        if a.keep_recordings {
            "recordings, "
        } else {
            ""
        },
        a.out.display()
    );
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(seq: u64, phase: u64, fr: f64, f: f64) -> Value {
        serde_json::json!({"header": {"seq": seq}, "phase": phase, "force_desired": fr, "force_measured": f})
    }

    /// The studied foot (leg 1) lands three times: on fresh soil, on asphalt, then back in
    /// the soil 0.1 m from where leg 4 left it (inside the 0.15 m radius: a rut); a foot
    /// still in the air at its touch-down is placed where it first touches.
    #[test]
    fn grounds_by_hand() {
        let terrain = Terrain::from_str(
            "t.toml",
            "name = \"t\"\n[ground]\nmaterial = \"hard\"\n\
             [[patch]]\nmaterial = \"soil\"\nx = [0.0, 2.0]\ny = [0.0, 2.0]\n",
        )
        .unwrap();
        let mut cmds = Vec::new();
        let mut feet = Feet::new();
        let mut put = |s: u64, phase: u64, p1: [f64; 2], mask: u32| {
            cmds.push(cmd(s, phase, 0.0, 0.0));
            let mut xy = [[5.0, 5.0]; LEGS];
            xy[1] = p1;
            xy[4] = [1.0, 1.0];
            feet.insert(s, (xy, mask));
        };
        let (one, four) = (1 << 1, 1 << 4);
        // leg 4 stands in the soil at (1, 1), then lifts: a rut
        put(0, 0, [0.5, 0.5], four);
        put(1, 0, [0.5, 0.5], 0);
        // 1: lands on fresh soil at (0.5, 0.5), touching a cycle after the touch-down
        put(2, 1, [0.5, 0.5], 0);
        put(3, 2, [0.5, 0.5], one);
        put(4, 0, [3.0, 0.5], 0);
        // 2: on asphalt
        put(5, 1, [3.0, 0.5], one);
        put(6, 0, [1.1, 1.0], 0);
        // 3: in leg 4's rut
        put(7, 1, [1.1, 1.0], one);
        let g = grounds(&cmds, &feet, 1, &terrain);
        // leg 1 left the soil at (0.5, 0.5) too (cycle 4), a rut for later, not for itself
        assert_eq!(
            g,
            Ground {
                hard: 1,
                foam: 0,
                soil: 2,
                fresh: 2
            }
        );
        assert_eq!(g.label(), "hard 1, foam 0, soil 2; fresh 2 of 3");
    }

    #[test]
    fn settle_time_and_steady_error_by_hand() {
        // swing, then 2000 cycles down: the force ramps to the desired 6000 N over 300 ms and
        // holds it with a 100 N error
        let mut cmds = vec![cmd(0, 0, 0.0, 0.0)];
        for k in 0..2000u64 {
            let f = if k < 300 { 20.0 * k as f64 } else { 5900.0 };
            cmds.push(cmd(k + 1, if k < 500 { 1 } else { 2 }, 6000.0, f));
        }
        let mut att = BTreeMap::new();
        for k in 0..2001u64 {
            att.insert(k, [0.0, if k == 400 { 0.01 } else { 0.0 }]);
        }
        let each = score(&cmds, &att, Cycle::default());
        assert_eq!(each.len(), 1);
        let t = each[0];
        // inside 10 % (600 N) from 5400 N on: k = 270 from the transition; the support
        // starts at k = 500, inside
        assert!((t.settle_transition_s - 0.270).abs() < 1e-9, "{t:?}");
        assert_eq!(t.settle_support_s, 0.0);
        assert!((t.steady_rms_n - 100.0).abs() < 1e-9);
        assert!((t.tilt_deg - 0.01f64.to_degrees()).abs() < 1e-9);
        assert!((t.pitch_err_deg - 0.01f64.to_degrees()).abs() < 1e-9);
        assert_eq!(t.overshoot_pct, 0.0);
    }

    /// An overshoot of 20 % is found; a median's interval holds the median and is the
    /// sample's value for a constant sample.
    #[test]
    fn overshoot_and_intervals_by_hand() {
        let mut cmds = vec![cmd(0, 0, 0.0, 0.0)];
        for k in 0..1000u64 {
            let f = if k == 100 { 7200.0 } else { 6000.0 };
            cmds.push(cmd(k + 1, if k < 500 { 1 } else { 2 }, 6000.0, f));
        }
        let each = score(&cmds, &BTreeMap::new(), Cycle::default());
        assert!((each[0].overshoot_pct - 20.0).abs() < 1e-9);
        assert!(each[0].pitch_err_deg.is_nan());
        let st = Stat::of(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]);
        assert!(
            st.lo <= st.median && st.median <= st.hi && st.lo < st.hi,
            "{st:?}"
        );
        let flat = Stat::of(&[2.5; 12]);
        assert_eq!((flat.lo, flat.median, flat.hi), (2.5, 2.5, 2.5));
        assert!(Stat::of(&[]).median.is_nan());
    }
}

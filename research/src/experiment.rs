//! `hexmesh experiment rig|robot`: the paper's force-tracking comparisons, run as lockstep
//! meshes on the plant, scored from their recordings (the leg's command sample and the plant's
//! ground truth), printed as a table and written as CSV and JSON, with one PNG per case.
//!
//! - `rig` (Fig. 10): `launch-single-leg.toml`, leg LM stepping every 2 s onto hard ground,
//!   foam, soil or sand, with a ramp and an accelerating desired force in support, per method
//!   of LM (the five standing legs keep IC).
//! - `robot` (Fig. 16, Table 4): the four-leg walk of `launch.toml` on hard ground and on the
//!   soft soil hillside, leg RR through swing, the 6000 N transition and support, per method,
//!   once with every leg under the method and once with RR alone under it; and with every leg
//!   on the 14 deg asphalt, flat sand (leg RR) and the foam patch (leg LM).
//!
//! Scores per touch-down of the studied leg, then the median over touch-downs:
//! - settle time: from the start of the transition until the force stays within 10 % of the
//!   desired (at least 300 N) for 100 ms, s;
//! - steady-state error: RMS of F_r - F over the last 0.5 s of support, N;
//! - torso tilt error: the largest change of the torso's pitch and roll (truth) from its value
//!   at touch-down, within 1 s after it, degrees.

use anyhow::{bail, Context, Result};
use hexmesh_config::overrides::LaunchEdit;
use ipc_types::{names, Cycle};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

#[derive(Debug, Clone, clap::Args)]
pub struct ExperimentArgs {
    /// `rig` (single leg, Fig. 10), `robot` (whole robot, Fig. 16 / Table 4) or `posture`
    /// (energy per stride and per step for torso heights and pitches on slopes, Table 3).
    pub which: String,
    /// Methods to compare.
    #[arg(long, value_delimiter = ',', default_value = "ic,ad,af")]
    pub methods: Vec<String>,
    /// Where the recordings, CSV and JSON go.
    #[arg(long, default_value = "experiments")]
    pub out: PathBuf,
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
}

/// A shipped launch text, to be edited as TOML, with the files it names
/// made absolute: the runs' launch files go into `--out`, away from the repository `repo`.
fn absolute_paths(text: &str, repo: &Path) -> Result<LaunchEdit> {
    let mut e = LaunchEdit::parse(text).map_err(anyhow::Error::msg)?;
    e.absolute_paths(repo).map_err(anyhow::Error::msg)?;
    Ok(e)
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

#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct Score {
    pub case: String,
    pub method: String,
    pub touchdowns: usize,
    pub settle_s: f64,
    pub steady_rms_n: f64,
    pub tilt_deg: f64,
}

/// The median by the one quantile rule (nearest rank: the lower middle of an even count).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    hexmesh_stats::quantile(v, 0.5).unwrap_or(f64::NAN)
}

/// Torso roll and pitch from the ground truth, by cycle.
type Attitude = BTreeMap<u64, [f64; 2]>;

/// Reads the studied leg's commands and the truth's attitude by cycle.
fn read(file: &Path, leg: usize) -> Result<(Vec<Value>, Attitude)> {
    let data = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
    let topic = format!("/{}", names::LEG_COMMAND[leg]);
    let mut cmds = Vec::new();
    let mut att = BTreeMap::new();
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
        }
    }
    cmds.sort_by_key(|c| c["header"]["seq"].as_u64().unwrap_or(0));
    Ok((cmds, att))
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

/// Scores one recording of commands every `cycle`.
pub fn score(cmds: &[Value], att: &Attitude, cycle: Cycle) -> (usize, f64, f64, f64) {
    // the band must hold 0.1 s; the steady error is of the last 0.5 s; the tilt within 1 s
    let (hold, tail_n, tilt_n) = (cycle.cycles(0.1), cycle.cycles(0.5), cycle.cycles(1.0));
    let f = |c: &Value, k: &str| c[k].as_f64().unwrap_or(0.0);
    let ph = |c: &Value| c["phase"].as_u64().unwrap_or(99);
    let seq = |c: &Value| c["header"]["seq"].as_u64().unwrap_or(0);
    let (mut settle, mut rms, mut tilt) = (Vec::new(), Vec::new(), Vec::new());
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
        let window = &cmds[start..end];
        // settle: first cycle from which the force stays in the band for 0.1 s
        let inside = |c: &Value| {
            let fr = f(c, "force_desired");
            (fr - f(c, "force_measured")).abs() <= (0.1 * fr).max(300.0)
        };
        let mut run = 0u64;
        let mut settled = None;
        for (k, c) in window.iter().enumerate() {
            if inside(c) {
                run += 1;
                if run >= hold {
                    settled = Some(cycle.time_s(k as u64 + 1 - run));
                    break;
                }
            } else {
                run = 0;
            }
        }
        if let Some(s) = settled {
            settle.push(s);
        } else {
            settle.push(cycle.time_s(window.len() as u64));
        }
        let support: Vec<&Value> = window.iter().filter(|c| ph(c) == 2).collect();
        let tail = &support[support.len().saturating_sub(tail_n as usize)..];
        if !tail.is_empty() {
            let sq: f64 = tail
                .iter()
                .map(|c| (f(c, "force_desired") - f(c, "force_measured")).powi(2))
                .sum();
            rms.push((sq / tail.len() as f64).sqrt());
        }
        let t0 = seq(&cmds[start]);
        if let Some(a0) = att.get(&t0) {
            let worst = att
                .range(t0..t0 + tilt_n)
                .map(|(_, a)| (a[0] - a0[0]).abs().max((a[1] - a0[1]).abs()))
                .fold(0.0f64, f64::max);
            tilt.push(worst.to_degrees());
        }
        i = end.max(i + 1);
    }
    let n = settle.len();
    (n, median(&mut settle), median(&mut rms), median(&mut tilt))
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
                        duration: 16.0,
                        edits: vec![("planner.rig_profile", profile.to_string())],
                    });
                }
            }
        }
        "robot" => {
            // the paper's hard and soft ground, leg RR, with every leg and with RR alone (the
            // others under IC); asphalt and sand with every leg; foam with every leg, leg LM
            // (the patch lies under LM's first footholds)
            for (tname, terrain, leg, alone) in [
                ("hard", "terrain/flat-hard.toml", 5, true),
                ("soft", "terrain/hillside-soil-10.toml", 5, true),
                ("asphalt", "terrain/asphalt-14.toml", 5, false),
                ("foam", "terrain/foam-patch.toml", 1, false),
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
                        duration: 34.0,
                        edits: Vec::new(),
                    });
                }
            }
        }
        w => bail!("unknown experiment `{w}`: rig or robot"),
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
    let base =
        absolute_paths(&std::fs::read_to_string(repo.join("launch.toml"))?, &repo)?.to_string();
    let run =
        |slug: &str, text: &str, terrain: &str| posture_run(a, &exe, &repo, slug, text, terrain);
    // the planner's model first: its optimum roll on each slope gets a grid of its own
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
fn posture_run(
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

/// The launch text without its `[planner.posture]` section (the grid sets height and pitch).
pub fn run(a: ExperimentArgs) -> Result<i32> {
    if a.which == "posture" {
        return posture(&a);
    }
    let repo = std::env::current_dir()?;
    let exe = std::env::current_exe()?;
    std::fs::create_dir_all(&a.out)?;
    let mut scores = Vec::new();
    let cases = cases(&a.which)?;
    let progress = crate::progress::Progress::new("experiment", cases.len() * a.methods.len());
    for case in cases {
        let mut runs: Vec<(String, Vec<Value>, Attitude)> = Vec::new();
        for method in &a.methods {
            let text = std::fs::read_to_string(repo.join(case.launch))
                .with_context(|| format!("reading {}", case.launch))?;
            // the rig compares the stepping leg's method, the other five stand under IC; the
            // robot runs every leg with the method
            let mut e = absolute_paths(&text, &repo)?;
            let all = match case.only {
                Some(name) => {
                    e.set(&format!("leg_ctrl.methods.{name}"), method.as_str())
                        .map_err(anyhow::Error::msg)?;
                    "ic"
                }
                None => method.as_str(),
            };
            e.replace("leg_ctrl.method", all)
                .map_err(anyhow::Error::msg)?;
            for (key, value) in &case.edits {
                e.set(key, value.as_str()).map_err(anyhow::Error::msg)?;
            }
            let text = e.to_string();
            let slug = format!("{}-{method}", case.name.replace(' ', "-"));
            let launch = a.out.join(format!("{slug}.toml"));
            std::fs::write(&launch, text)?;
            let rec = a.out.join(format!("{slug}.mcap"));
            eprintln!("experiment: {} with {method} ...", case.name);
            let status = lockstep(&a, &exe, &launch)
                .args([
                    "--duration",
                    &a.duration.unwrap_or(case.duration).to_string(),
                ])
                .arg("--terrain")
                .arg(repo.join(case.terrain))
                .arg("--record")
                .arg(&rec)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()?;
            if !status.success() {
                bail!("{} with {method} failed: {status}", case.name);
            }
            let (cmds, att) = read(&rec, case.leg)?;
            let (n, settle, rms, tilt) = score(&cmds, &att, cycle_of(&cmds)?);
            scores.push(Score {
                case: case.name.clone(),
                method: method.clone(),
                touchdowns: n,
                settle_s: settle,
                steady_rms_n: rms,
                tilt_deg: tilt,
            });
            runs.push((method.clone(), cmds, att));
            progress.tick();
        }
        let png = a.out.join(format!("{}.png", case.name.replace(' ', "-")));
        plot_case(&png, &case, &runs)?;
    }
    println!(
        "\n{:<26} {:<7} {:>6} {:>10} {:>12} {:>10}",
        "case", "method", "steps", "settle s", "steady N", "tilt deg"
    );
    let mut csv = String::from("case,method,touchdowns,settle_s,steady_rms_n,tilt_deg\n");
    for s in &scores {
        println!(
            "{:<26} {:<7} {:>6} {:>10.3} {:>12.0} {:>10.3}",
            s.case, s.method, s.touchdowns, s.settle_s, s.steady_rms_n, s.tilt_deg
        );
        csv.push_str(&format!(
            "{},{},{},{:.4},{:.1},{:.4}\n",
            s.case, s.method, s.touchdowns, s.settle_s, s.steady_rms_n, s.tilt_deg
        ));
    }
    std::fs::write(a.out.join(format!("{}.csv", a.which)), csv)?;
    std::fs::write(
        a.out.join(format!("{}.json", a.which)),
        serde_json::to_vec_pretty(&scores)?,
    )?;
    println!(
        "\nrecordings, CSV, JSON and PNG plots in {}",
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
        let (n, settle, rms, tilt) = score(&cmds, &att, Cycle::default());
        assert_eq!(n, 1);
        // inside 10 % (600 N) from 5400 N on: k = 270
        assert!((settle - 0.270).abs() < 1e-9, "{settle}");
        assert!((rms - 100.0).abs() < 1e-9);
        assert!((tilt - 0.01f64.to_degrees()).abs() < 1e-9);
    }
}

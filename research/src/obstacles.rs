//! `hexmesh experiment obstacles` (the paper's Fig. 12-13): the same walk over
//! `terrain/obstacle-course.toml` (a boulder, a tree trunk, a 0.25 m step, a soil strip, a
//! parked car) under position control and under the force-position control, one lockstep run
//! per method, scored from the recording:
//!
//! - per gait cycle (9 s windows from the end of the stand-up: the timeline's three 3 s
//!   steps): the torso's roll and pitch (truth) as the paper plots them in Fig. 13c and 13f,
//!   their largest magnitude and their excursion (largest minus smallest), deg; and the RMS of
//!   F_r - F over every foot that is down (transition and support), N (Fig. 13b and 13e);
//! - the gait cycles in which a foot lands on a stone or the step (the ground under it raised
//!   above the base plane) apart from those on level ground: the median of each with its 95 %
//!   bootstrap interval, and the worst cycle; over the run, the torso's lowest clearance, its
//!   cycles touching the ground and the distance walked.
//!
//! Methods: `position` (position control in transition and support: no impedance correction;
//! the walk still answers the feet's forces, `[planner.touchdown]`), `position-open` (the
//! paper's position control: also without `[planner.touchdown]`, the timeline alone), and
//! the force-position laws `ic`, `ad`, `af`.

use crate::experiment::{launch_for, recorded_run, scored, ExperimentArgs, Stat};
use anyhow::{bail, Context, Result};
use hexsim::terrain::Terrain;
use ipc_types::{names, phase, GroundTruth, LEGS};
use std::path::Path;

const LAUNCH: &str = "launch.toml";
const TERRAIN: &str = "terrain/stepping-stones.toml";
/// Robot time of a run: the stand-up, then at about 0.09 m/s over the four stones (x 4.4 to
/// 10.6 m) and onto the step (x 12 m).
const DURATION_S: f64 = 150.0;
/// A gait cycle of the timeline: three steps of 3 s (the paper's), s.
const WINDOW_S: f64 = 9.0;
/// A touch-down counts as on a stone or the step where the ground stands this far above the
/// base plane, m.
const RAISED_M: f64 = 0.05;
/// One plotted point per this many control cycles.
const PLOT_EVERY: usize = 20;

/// One gait cycle's scores.
#[derive(Debug, Default, Clone, Copy, serde::Serialize)]
pub struct Window {
    pub t0_s: f64,
    /// The torso's x at the window's start and end, m.
    pub x0_m: f64,
    pub x1_m: f64,
    /// Touch-downs on a stone or the step in the window.
    pub raised_landings: u32,
    pub max_roll_deg: f64,
    pub max_pitch_deg: f64,
    pub roll_excursion_deg: f64,
    pub pitch_excursion_deg: f64,
    /// RMS of F_r - F over every foot down and every control cycle of the window, N.
    pub force_err_rms_n: f64,
}

/// The medians over a set of gait cycles.
#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct Group {
    pub windows: usize,
    pub max_roll_deg: Stat,
    pub max_pitch_deg: Stat,
    pub roll_excursion_deg: Stat,
    pub pitch_excursion_deg: Stat,
    pub force_err_rms_n: Stat,
}

impl Group {
    fn of<'w>(w: impl Iterator<Item = &'w Window>) -> Group {
        let w: Vec<&Window> = w.collect();
        let stat = |f: fn(&Window) -> f64| {
            let v: Vec<f64> = w.iter().map(|x| f(x)).filter(|x| x.is_finite()).collect();
            Stat::of(&v)
        };
        Group {
            windows: w.len(),
            max_roll_deg: stat(|w| w.max_roll_deg),
            max_pitch_deg: stat(|w| w.max_pitch_deg),
            roll_excursion_deg: stat(|w| w.roll_excursion_deg),
            pitch_excursion_deg: stat(|w| w.pitch_excursion_deg),
            force_err_rms_n: stat(|w| w.force_err_rms_n),
        }
    }
}

/// A method's run, scored.
#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct RunScore {
    pub method: String,
    /// Gait cycles with a foot landing on a stone or the step, and the others.
    pub raised: Group,
    pub level: Group,
    /// The gait cycle with the largest roll or pitch excursion.
    pub worst: Window,
    pub raised_landings: u32,
    pub distance_m: f64,
    pub min_clearance_m: f64,
    pub torso_contact_cycles: u64,
    pub each: Vec<Window>,
}

/// What this experiment reads of one control cycle: the truth, with the feet-down force
/// error of the same cycle.
#[derive(Debug, Default, Clone, Copy)]
struct Sample {
    seq: u64,
    t_s: f64,
    roll: f64,
    pitch: f64,
    x: f64,
    y: f64,
    clearance: f64,
    torso_contact: bool,
    /// The stand-up is over ([`GroundTruth::standing`]).
    standing: bool,
    /// Feet that touched down this cycle on a stone or the step.
    raised_landings: u32,
    /// Sum of (F_r - F)^2 over the feet down, and their count.
    err2: f64,
    down: u32,
}

/// Reads the truth and the six legs' commands of a recording into one sample per cycle.
fn read(file: &Path, terrain: &Terrain) -> Result<Vec<Sample>> {
    let data = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
    let legs: Vec<String> = (0..LEGS)
        .map(|l| format!("/{}", names::LEG_COMMAND[l]))
        .collect();
    let truth = format!("/{}", names::TRUTH);
    let mut samples: Vec<Sample> = Vec::new();
    let mut errs: std::collections::HashMap<u64, (f64, u32)> = Default::default();
    let mut decoder = recorder::decode::Decoder::default();
    let mut mask = None;
    for m in mcap::MessageStream::new(&data)? {
        let m = m?;
        let topic = m.channel.topic.as_str();
        if topic == truth {
            let g: GroundTruth = serde_json::from_value(decoder.value(&m)?)
                .with_context(|| format!("{}: a ground truth sample", file.display()))?;
            let landed = mask.map_or(0, |was: u32| g.contact_mask & !was);
            let raised_landings = (0..LEGS)
                .filter(|l| landed & (1 << l) != 0)
                .filter(|&l| {
                    let p = g.foot_pos[l];
                    terrain.height(p.x, p.y) - terrain.plane_height(p.x, p.y) > RAISED_M
                })
                .count() as u32;
            mask = Some(g.contact_mask);
            samples.push(Sample {
                seq: g.header.seq,
                t_s: g.header.robot_time_ns as f64 * 1e-9,
                roll: g.rpy[0],
                pitch: g.rpy[1],
                x: g.position[0],
                y: g.position[1],
                clearance: g.torso_clearance,
                torso_contact: g.torso_contact != 0,
                standing: g.standing(),
                raised_landings,
                ..Sample::default()
            });
        } else if legs.iter().any(|l| l == topic) {
            let v = decoder.value(&m)?;
            let p = v["phase"].as_u64().unwrap_or(99) as u32;
            if p == phase::TRANSITION || p == phase::SUPPORT {
                let e = v["force_error"].as_f64().unwrap_or(f64::NAN);
                let s = errs
                    .entry(v["header"]["seq"].as_u64().unwrap_or(0))
                    .or_default();
                s.0 += e * e;
                s.1 += 1;
            }
        }
    }
    if samples.is_empty() {
        bail!("{}: no ground truth recorded", file.display());
    }
    samples.sort_by_key(|c| c.seq);
    for c in &mut samples {
        if let Some(&(e2, n)) = errs.get(&c.seq) {
            c.err2 = e2;
            c.down = n;
        }
    }
    Ok(samples)
}

/// The scores of one run's samples: whole gait cycles from the end of the stand-up.
fn score(method: &str, samples: &[Sample]) -> RunScore {
    // the torso starts on the ground: everything counts from the stand-up's end
    let walk = &samples[samples
        .iter()
        .position(|c| c.standing)
        .unwrap_or(samples.len())..];
    let mut each = Vec::new();
    let mut start = 0;
    for i in 0..walk.len() {
        if walk[i].t_s - walk[start].t_s >= WINDOW_S {
            each.push(window(&walk[start..i]));
            start = i;
        }
    }
    let worst = each
        .iter()
        .copied()
        .max_by(|a, b| {
            let k = |s: &Window| s.roll_excursion_deg.max(s.pitch_excursion_deg);
            k(a).total_cmp(&k(b))
        })
        .unwrap_or_default();
    let (first, last) = (walk.first(), walk.last());
    RunScore {
        method: method.into(),
        raised: Group::of(each.iter().filter(|w| w.raised_landings > 0)),
        level: Group::of(each.iter().filter(|w| w.raised_landings == 0)),
        worst,
        raised_landings: walk.iter().map(|c| c.raised_landings).sum(),
        distance_m: match (first, last) {
            (Some(a), Some(b)) => (b.x - a.x).hypot(b.y - a.y),
            _ => f64::NAN,
        },
        min_clearance_m: walk.iter().map(|c| c.clearance).fold(f64::NAN, f64::min),
        torso_contact_cycles: walk.iter().filter(|c| c.torso_contact).count() as u64,
        each,
    }
}

/// One gait cycle's scores from its samples.
fn window(c: &[Sample]) -> Window {
    let (mut rmin, mut rmax, mut pmin, mut pmax) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    let (mut e2, mut n, mut raised) = (0.0, 0u64, 0);
    for k in c {
        let (r, p) = (k.roll.to_degrees(), k.pitch.to_degrees());
        rmin = rmin.min(r);
        rmax = rmax.max(r);
        pmin = pmin.min(p);
        pmax = pmax.max(p);
        e2 += k.err2;
        n += u64::from(k.down);
        raised += k.raised_landings;
    }
    Window {
        t0_s: c.first().map_or(f64::NAN, |k| k.t_s),
        x0_m: c.first().map_or(f64::NAN, |k| k.x),
        x1_m: c.last().map_or(f64::NAN, |k| k.x),
        raised_landings: raised,
        max_roll_deg: rmin.abs().max(rmax.abs()),
        max_pitch_deg: pmin.abs().max(pmax.abs()),
        roll_excursion_deg: rmax - rmin,
        pitch_excursion_deg: pmax - pmin,
        force_err_rms_n: if n > 0 {
            (e2 / n as f64).sqrt()
        } else {
            f64::NAN
        },
    }
}

/// The scores' columns: name, heading, a group's median, one gait cycle's value.
type Metric = (
    &'static str,
    &'static str,
    fn(&Group) -> Stat,
    fn(&Window) -> f64,
);
const METRICS: [Metric; 5] = [
    (
        "max_roll_deg",
        "largest |roll| deg",
        |s| s.max_roll_deg,
        |w| w.max_roll_deg,
    ),
    (
        "max_pitch_deg",
        "largest |pitch| deg",
        |s| s.max_pitch_deg,
        |w| w.max_pitch_deg,
    ),
    (
        "roll_excursion_deg",
        "roll excursion deg",
        |s| s.roll_excursion_deg,
        |w| w.roll_excursion_deg,
    ),
    (
        "pitch_excursion_deg",
        "pitch excursion deg",
        |s| s.pitch_excursion_deg,
        |w| w.pitch_excursion_deg,
    ),
    (
        "force_err_rms_n",
        "feet-down RMS of F_r - F, N",
        |s| s.force_err_rms_n,
        |w| w.force_err_rms_n,
    ),
];

fn print_scores(scores: &[RunScore]) {
    println!(
        "\nper gait cycle of {WINDOW_S} s: median [95 % bootstrap interval] (gait cycles), \
         with a foot landing on a stone or the step, and on level ground; the worst cycle"
    );
    let cell = |st: Stat, n: usize| {
        let p = if st.median.abs() >= 100.0 { 0 } else { 2 };
        format!("{:.p$} [{:.p$}, {:.p$}] ({n})", st.median, st.lo, st.hi)
    };
    for (_, heading, get, of) in METRICS {
        println!("\n{heading}");
        println!(
            "{:<14} {:>30} {:>30} {:>8}",
            "method", "stones or step", "level", "worst"
        );
        for s in scores {
            let worst = s.each.iter().map(of).fold(f64::NAN, f64::max);
            let p = if worst.abs() >= 100.0 { 0 } else { 2 };
            println!(
                "{:<14} {:>30} {:>30} {:>8.p$}",
                s.method,
                cell(get(&s.raised), s.raised.windows),
                cell(get(&s.level), s.level.windows),
                worst
            );
        }
    }
    println!("\nover the run, from the end of the stand-up");
    println!(
        "{:<14} {:>8} {:>9} {:>10} {:>8}  worst gait cycle (x from, to; roll, pitch excursion deg)",
        "method", "walked m", "landings", "clearance", "touches"
    );
    for s in scores {
        let w = &s.worst;
        println!(
            "{:<14} {:>8.2} {:>9} {:>10.3} {:>8}  {:.1} to {:.1} m; {:.2}, {:.2}",
            s.method,
            s.distance_m,
            s.raised_landings,
            s.min_clearance_m,
            s.torso_contact_cycles,
            w.x0_m,
            w.x1_m,
            w.roll_excursion_deg,
            w.pitch_excursion_deg
        );
    }
    println!(
        "(landings: touch-downs on a stone or the step; clearance: the torso's lowest, m; \
         touches: control cycles with the torso on the ground)"
    );
}

/// Roll, pitch, the feet-down force error and the torso's x against time, a series per
/// method; with `around`, the 15 s from 3 s before each run's first landing on a stone, its
/// time taken from that landing.
fn plot(path: &Path, runs: &[(String, Vec<Sample>)], around: bool) -> Result<()> {
    use crate::plot::{figure, Panel, Series};
    let span = |c: &[Sample]| -> (f64, std::ops::Range<usize>) {
        if !around {
            return (0.0, 0..c.len());
        }
        let Some(i) = c.iter().position(|k| k.raised_landings > 0) else {
            return (0.0, 0..0);
        };
        let t = c[i].t_s;
        let from = c.partition_point(|k| k.t_s < t - 3.0);
        let to = c.partition_point(|k| k.t_s < t + 12.0);
        (t, from..to)
    };
    let series = |f: &dyn Fn(&[Sample]) -> f64| -> Vec<Series> {
        runs.iter()
            .enumerate()
            .map(|(i, (m, c))| {
                let (t0, r) = span(c);
                Series {
                    name: m.to_uppercase(),
                    colour: i + 1,
                    points: c[r]
                        .chunks(PLOT_EVERY)
                        .map(|w| (w[0].t_s - t0, f(w)))
                        .collect(),
                }
            })
            .collect()
    };
    let (title, x_label) = if around {
        (
            "stepping stones: the first foot landing on a stone, position against force-position control",
            "time from that landing, s",
        )
    } else {
        (
            "stepping stones: torso attitude and foot forces, position against force-position control",
            "robot time, s",
        )
    };
    figure(
        path,
        title,
        x_label,
        &[
            Panel {
                y_label: "roll, deg".into(),
                series: series(&|w| w[0].roll.to_degrees()),
            },
            Panel {
                y_label: "pitch, deg".into(),
                series: series(&|w| w[0].pitch.to_degrees()),
            },
            Panel {
                y_label: "feet-down RMS of F_r - F, N".into(),
                series: series(&|w| {
                    let (e2, n) = w
                        .iter()
                        .fold((0.0, 0u32), |(e, n), k| (e + k.err2, n + k.down));
                    if n > 0 {
                        (e2 / f64::from(n)).sqrt()
                    } else {
                        0.0
                    }
                }),
            },
            Panel {
                y_label: "torso x, m".into(),
                series: series(&|w| w[0].x),
            },
        ],
    )
}

pub fn run(a: &ExperimentArgs) -> Result<i32> {
    let repo = std::env::current_dir()?;
    let exe = std::env::current_exe()?;
    std::fs::create_dir_all(&a.out)?;
    let methods: Vec<String> = if a.methods.is_empty() {
        ["position-open", "position", "ic", "af"]
            .map(String::from)
            .to_vec()
    } else {
        a.methods.clone()
    };
    let terrain =
        Terrain::load(&repo.join(TERRAIN)).with_context(|| format!("terrain {TERRAIN}"))?;
    let progress = crate::progress::Progress::new("experiment obstacles", methods.len());
    let (mut scores, mut runs) = (Vec::new(), Vec::new());
    for method in &methods {
        let (law, open) = match method.as_str() {
            "position-open" => ("position", true),
            m => (m, false),
        };
        let mut e = launch_for(a, &repo, LAUNCH, law, None)?;
        if open {
            e.remove("planner.touchdown").map_err(anyhow::Error::msg)?;
        }
        eprintln!("experiment: stepping stones with {method} ...");
        let rec = recorded_run(
            a,
            &exe,
            &repo,
            &format!("obstacles-{method}"),
            &e.to_string(),
            TERRAIN,
            DURATION_S,
        )?;
        let samples = read(&rec, &terrain)?;
        scored(a, &rec)?;
        scores.push(score(method, &samples));
        runs.push((method.clone(), samples));
        progress.tick();
    }
    print_scores(&scores);
    plot(&a.out.join("obstacles.png"), &runs, false)?;
    plot(&a.out.join("obstacles-first-stone.png"), &runs, true)?;
    // a row per method and group of gait cycles
    let mut csv = String::from("method,ground,windows");
    for m in METRICS {
        csv.push_str(&format!(",{0},{0}_lo,{0}_hi", m.0));
    }
    csv.push_str(",raised_landings,distance_m,min_clearance_m,torso_contact_cycles\n");
    for s in &scores {
        for (ground, g) in [("raised", &s.raised), ("level", &s.level)] {
            csv.push_str(&format!("{},{ground},{}", s.method, g.windows));
            for (_, _, get, _) in METRICS {
                let st = get(g);
                csv.push_str(&format!(",{:.4},{:.4},{:.4}", st.median, st.lo, st.hi));
            }
            csv.push_str(&format!(
                ",{},{:.3},{:.4},{}\n",
                s.raised_landings, s.distance_m, s.min_clearance_m, s.torso_contact_cycles
            ));
        }
    }
    std::fs::write(a.out.join("obstacles.csv"), csv)?;
    std::fs::write(
        a.out.join("obstacles.json"),
        serde_json::to_vec_pretty(&scores)?,
    )?;
    println!("\nCSV, JSON and the PNG plots in {}", a.out.display());
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seq: u64, roll_deg: f64, pitch_deg: f64, err: f64, raised: u32) -> Sample {
        Sample {
            seq,
            t_s: seq as f64,
            roll: roll_deg.to_radians(),
            pitch: pitch_deg.to_radians(),
            x: seq as f64 * 0.1,
            clearance: 0.3,
            standing: seq >= 2,
            raised_landings: raised,
            err2: 4.0 * err * err,
            down: 4,
            ..Sample::default()
        }
    }

    /// One sample a second: the stand-up ends at 2 s; two whole 9 s gait cycles follow (2-10 s
    /// and 11-19 s), the samples after them make none; a landing on a stone puts the second
    /// in the raised group.
    #[test]
    fn gait_cycles_by_hand() {
        let mut c: Vec<Sample> = (0..2).map(|s| sample(s, 9.0, 9.0, 1e4, 0)).collect();
        // first: roll from -1 to 2 deg, pitch 0.5 throughout, error 100 N
        for s in 2..11 {
            let r = if s == 3 {
                -1.0
            } else if s == 7 {
                2.0
            } else {
                0.0
            };
            c.push(sample(s, r, 0.5, 100.0, 0));
        }
        // second: pitch -3 to 1 deg, roll 0, error 300 N, a landing on a stone at 15 s
        for s in 11..20 {
            let p = if s == 12 { -3.0 } else { 1.0 };
            c.push(sample(s, 0.0, p, 300.0, u32::from(s == 15)));
        }
        c.push(sample(20, 7.0, 7.0, 1e4, 0));
        let s = score("x", &c);
        assert_eq!(s.each.len(), 2);
        let (a, b) = (s.each[0], s.each[1]);
        assert!((a.max_roll_deg - 2.0).abs() < 1e-9);
        assert!((a.roll_excursion_deg - 3.0).abs() < 1e-9);
        assert!(a.pitch_excursion_deg.abs() < 1e-9);
        assert!((a.force_err_rms_n - 100.0).abs() < 1e-9);
        assert_eq!((a.raised_landings, b.raised_landings), (0, 1));
        assert!((b.max_pitch_deg - 3.0).abs() < 1e-9);
        assert!((b.pitch_excursion_deg - 4.0).abs() < 1e-9);
        assert!((b.force_err_rms_n - 300.0).abs() < 1e-9);
        assert_eq!((s.raised.windows, s.level.windows), (1, 1));
        assert!((s.raised.pitch_excursion_deg.median - 4.0).abs() < 1e-9);
        assert!((s.level.roll_excursion_deg.median - 3.0).abs() < 1e-9);
        // the worst is the second (4 deg of pitch against 3 of roll)
        assert!((s.worst.t0_s - 11.0).abs() < 1e-12);
        // from the stand-up's end (2 s) to the last sample (20 s)
        assert!((s.distance_m - 1.8).abs() < 1e-9);
        assert_eq!(s.raised_landings, 1);
        assert_eq!(s.torso_contact_cycles, 0);
    }
}

//! `hexmesh posture-train`: the energy-optimal posture by direct optimisation over a grid of
//! slopes, a small network fitted to it, and the weights file the planner loads.

use anyhow::{bail, Context, Result};
use hexmesh_config::Launch;
use hexmesh_robot::RobotModel;
use planner::posture::{optimise, train, EnergyModel, Net, Posture, Slope, TrainSpec};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Launch file whose `[planner]` and `[planner.posture]` set the gait and the limits.
    #[arg(long, default_value = "launch.toml")]
    pub launch: PathBuf,
    /// Weights file to write (default: the one `[planner.posture] net` names).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Trained slope range, +- deg of pitch and of roll.
    #[arg(long, default_value_t = 20.0, value_parser = crate::args::range_deg)]
    pub pitch_range: f64,
    #[arg(long, default_value_t = 12.0, value_parser = crate::args::range_deg)]
    pub roll_range: f64,
    /// Grid step of the sampled slopes, deg.
    #[arg(long, default_value_t = 2.0, value_parser = crate::args::step_deg)]
    pub step: f64,
    #[arg(long, default_value_t = 24)]
    pub hidden: usize,
    #[arg(long, default_value_t = 40_000)]
    pub epochs: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// The optimum posture of every slope, on two threads; refused when one has none.
fn solve_all(model: &EnergyModel, slopes: &[Slope]) -> Result<Vec<(Slope, Posture)>> {
    let half = slopes.len() / 2;
    let (lo, hi) = slopes.split_at(half);
    let progress = crate::progress::Progress::new("posture-train: optimising", slopes.len());
    let solve = |part: &[Slope]| -> Vec<(Slope, Option<Posture>)> {
        part.iter()
            .map(|s| {
                let p = optimise(model, *s);
                progress.tick();
                (*s, p)
            })
            .collect()
    };
    let solved: Vec<(Slope, Option<Posture>)> = std::thread::scope(|sc| {
        let h = sc.spawn(|| solve(hi));
        let mut v = solve(lo);
        v.extend(h.join().expect("optimiser thread"));
        v
    });
    let infeasible: Vec<String> = solved
        .iter()
        .filter(|(_, p)| p.is_none())
        .map(|(s, _)| format!("{:.0}/{:.0}", s.pitch.to_degrees(), s.roll.to_degrees()))
        .collect();
    if !infeasible.is_empty() {
        bail!(
            "no feasible posture for slopes (pitch/roll deg) {}: narrow the trained range",
            infeasible.join(", ")
        );
    }
    Ok(solved.into_iter().map(|(s, p)| (s, p.unwrap())).collect())
}

/// The network's fit to the optima: RMS and worst height error (m) and tilt error (deg).
fn fit(net: &Net, data: &[(Slope, Posture)]) -> (f64, f64, f64, f64) {
    let (mut eh, mut et, mut worst_h, mut worst_t) = (0.0, 0.0, 0.0f64, 0.0f64);
    for (s, p) in data {
        let q = net.eval(s);
        let dh = q.height - p.height;
        let dt = (q.pitch - p.pitch).hypot(q.roll - p.roll).to_degrees();
        (eh, et) = (eh + dh * dh, et + dt * dt);
        (worst_h, worst_t) = (worst_h.max(dh.abs()), worst_t.max(dt));
    }
    let nd = data.len() as f64;
    let (rms_h, rms_t) = ((eh / nd).sqrt(), (et / nd).sqrt());
    (rms_h, rms_t, worst_h, worst_t)
}

/// The model at one measured point of the plant, and the optimum against the network on the
/// 10 and 14 deg slopes.
fn print_checks(model: &EnergyModel, net: &Net) {
    // the model at one measured point of the plant (docs/results/2026-12-13-posture.md: 0.3 m, 10 deg on the 10 deg slope)
    let (s10, p10) = (
        Slope {
            pitch: -10f64.to_radians(),
            roll: 0.0,
        },
        Posture {
            height: 0.3,
            pitch: -10f64.to_radians(),
            roll: 0.0,
        },
    );
    let e = model.evaluate(&p10, &s10);
    println!(
        "model at 0.3 m, 10 deg nose up on 10 deg: {:.1} kJ a stride, mean pump pressure {:.2} \
         MPa, mean flow {:.3} L/s",
        e.energy / 1e3,
        e.mean_pressure / 1e6,
        e.mean_flow * 1e3
    );
    for s in [10.0f64, 14.0] {
        let slope = Slope {
            pitch: -s.to_radians(),
            roll: 0.0,
        };
        let (p, q) = (optimise(model, slope).unwrap(), net.eval(&slope));
        println!(
            "{s} deg uphill: optimum height {:.3} m pitch {:.1} deg roll {:.1} deg; network {:.3} m \
             {:.1} deg {:.1} deg (pitch nose up)",
            p.height,
            -p.pitch.to_degrees(),
            p.roll.to_degrees(),
            q.height,
            -q.pitch.to_degrees(),
            q.roll.to_degrees()
        );
    }
}

pub fn run(a: TrainArgs) -> Result<i32> {
    let launch = Launch::load(&a.launch)?;
    let robot = RobotModel::load(&launch.robot_path)?;
    if launch.file.planner.gait == hexmesh_config::GaitKind::SingleLeg {
        bail!("{}: the single-leg rig does not walk", a.launch.display());
    }
    let Some(pc) = launch.file.planner.posture.clone() else {
        bail!("{}: no [planner.posture] section", a.launch.display());
    };
    let out = a
        .out
        .clone()
        .or(launch.posture_net_path.clone())
        .context("no --out and no [planner.posture] net")?;
    let model = planner::energy_model(
        &launch.file.planner,
        launch.file.mesh.cycle(),
        &pc,
        &robot,
        0.05,
    );
    let (n, dt) = model.resolution();
    let grid = |range: f64| {
        let k = (range / a.step).round() as i64;
        (-k..=k).map(move |i| (i as f64 * a.step).to_radians())
    };
    let slopes: Vec<Slope> = grid(a.pitch_range)
        .flat_map(|p| grid(a.roll_range).map(move |r| Slope { pitch: p, roll: r }))
        .collect();
    eprintln!(
        "posture-train: {} slopes, stride of {n} samples every {dt} s, 2 threads",
        slopes.len()
    );
    let t0 = Instant::now();
    let data = solve_all(&model, &slopes)?;
    let opt_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let net = train(
        &data,
        &TrainSpec {
            pitch_range: a.pitch_range.to_radians(),
            roll_range: a.roll_range.to_radians(),
            height: [pc.min_height_m, pc.max_height_m],
            tilt_half: pc.max_tilt_deg.to_radians(),
            hidden: a.hidden,
            epochs: a.epochs,
            seed: a.seed,
        },
        launch.file.planner.gait,
    );
    let train_s = t1.elapsed().as_secs_f64();
    let (rms_h, rms_t, worst_h, worst_t) = fit(&net, &data);
    let trained = format!(
        "{} slopes, pitch +-{} deg, roll +-{} deg, step {} deg; model: {} (robot {}), stride \
         every {dt} s; {} hidden, {} epochs, seed {}",
        data.len(),
        a.pitch_range,
        a.roll_range,
        a.step,
        a.launch.display(),
        launch.robot_path.display(),
        a.hidden,
        a.epochs,
        a.seed
    );
    let file = net.to_file(trained, rms_h, rms_t);
    let text = format!(
        "# Posture network: written by `hexmesh posture-train`; retrain when the robot, the gait or\n\
         # [planner.posture] change (planner tests compare it with the direct optimisation).\n{}",
        toml::to_string(&file)?
    );
    std::fs::write(&out, text).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "optimised {} slopes in {opt_s:.1} s, trained in {train_s:.1} s; fit RMS {:.1} mm / {:.2} \
         deg, worst {:.1} mm / {:.2} deg; wrote {}",
        data.len(),
        rms_h * 1e3,
        rms_t,
        worst_h * 1e3,
        worst_t,
        out.display()
    );
    print_checks(&model, &net);
    Ok(0)
}

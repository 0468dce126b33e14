//! The contact stiffness each leg worker estimates online (issue 33 item 1), against the
//! plant's, in one process: the single-leg rig (`launch-single-leg.toml`, leg LM stepping every
//! 2 s) in place on hard ground and the foam patch, and on its footholds on fresh clay,
//! asserted; the walk (`launch.toml`) on the clay hillside and on sand, every foot on soft
//! ground, and the rig's footholds on hard ground and sand, measured.
//!
//! Each touch-down is scored over its loading cycles past 2 kN (the transition, force rising:
//! on the clay the foot overshoots and then unloads along Wong's steeper line, a different
//! stiffness), by the median ratio of the estimate to the plant's k_e. The plant's k_e is the force along z for a push along z with the
//! foot's other two targets held: the leg's compliance at its measured angles
//! (`StructureModel::foot_compliance`, 3 x 3) in series with the ground's tangent stiffness
//! there ([`tangent`]) along z and the stick spring of the friction across it.

use hexmesh_config::{overrides::Set, Launch};
use hexmesh_robot::RobotModel;
use hexmesh_sim::{Sim, SimOptions};
use hexsim::terrain::{MaterialKind, Terrain};
use ipc_types::{phase, SampleRef, LEGS};
use nalgebra::{Matrix3, Vector3};
use std::path::PathBuf;

/// One touch-down: the estimate over the plant's k_e in the loading cycles past 2 kN.
struct Scored {
    median: f64,
    /// Share of those cycles within +-30 %.
    within: f64,
    cycles: usize,
}

/// Every touch-down after the first of every leg; `more` launch edits after the schedule's.
fn run(launch: &str, terrain: &str, seconds: f64, more: &[(&str, &str)]) -> Vec<Scored> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    // the schedule on, with the paper's b_d0 and a zeta its servo model admits
    let sets: Vec<Set> = [
        ("leg_ctrl.zeta", "0.002"),
        ("leg_ctrl.b_d", "2000.0"),
        ("leg_ctrl.method", "af"),
        ("leg_ctrl.schedule.enabled", "true"),
    ]
    .iter()
    .chain(more)
    .map(|(key, value)| Set {
        key: (*key).into(),
        value: (*value).into(),
    })
    .collect();
    let launch = Launch::load_with(&root.join(launch), &sets).unwrap();
    let robot = RobotModel::load(&root.join(&launch.file.mesh.robot)).unwrap();
    let opt = SimOptions {
        duration_s: Some(seconds),
        seed: Some(3),
        terrain: Some(root.join("terrain").join(terrain)),
    };
    let ground = Terrain::load(opt.terrain.as_ref().unwrap()).unwrap();
    let mut sim = Sim::new(&launch, &opt).unwrap();
    let mut q = [[0.0; 3]; LEGS];
    let mut feet = [Vector3::zeros(); LEGS];
    // per leg: this transition's (sinkage, normal force) from the truth, its phase, its peak
    // (force, estimate, plant's k_e) and its touch-downs
    let mut truth: [Vec<(f64, f64)>; LEGS] = Default::default();
    let mut last_phase = [phase::HOLD; LEGS];
    let mut ratios: [Vec<f64>; LEGS] = Default::default();
    let mut last_force = [0.0; LEGS];
    let mut touch_downs = [0; LEGS];
    let mut out = Vec::new();
    sim.run(&mut |p| match p.sample {
        SampleRef::RobotState(s) => q = s.legs.map(|l| l.q),
        SampleRef::GroundTruth(t) => {
            feet = t.foot_pos.map(|f| Vector3::new(f.x, f.y, f.z));
            for l in 0..LEGS {
                if last_phase[l] == phase::TRANSITION {
                    truth[l].push((t.sinkage[l], t.foot_force[l].z));
                }
            }
        }
        SampleRef::LegCommand(c) => {
            let l = c.leg as usize;
            let n = truth[l].len();
            let rising = c.force_measured > last_force[l];
            last_force[l] = c.force_measured;
            if c.phase == phase::TRANSITION
                && c.force_measured > 2000.0
                && rising
                && n >= TRUTH_WINDOW
                && c.stiffness > 0.0
            {
                let k_ground = tangent(&ground, &feet[l], &truth[l][n - TRUTH_WINDOW..]);
                // the leg in series with the ground along z and the stick spring across it:
                // the force along z for a push along z, the foot's other two targets held
                let k_t = ground.materials.stick.stiffness;
                let series = robot.structure.foot_compliance(&robot.legs[l], &q[l])
                    + Matrix3::from_diagonal(&Vector3::new(1.0 / k_t, 1.0 / k_t, 1.0 / k_ground));
                let plant = series.try_inverse().expect("a compliance inverts")[(2, 2)];
                ratios[l].push(c.stiffness / plant);
            }
            if last_phase[l] == phase::TRANSITION && c.phase == phase::SUPPORT {
                touch_downs[l] += 1;
                let r = &mut ratios[l];
                if touch_downs[l] > 1 && r.len() >= 10 {
                    r.sort_by(f64::total_cmp);
                    let within = r.iter().filter(|x| (**x - 1.0).abs() <= 0.3).count();
                    out.push(Scored {
                        median: r[r.len() / 2],
                        within: within as f64 / r.len() as f64,
                        cycles: r.len(),
                    });
                }
                truth[l].clear();
                r.clear();
            }
            last_phase[l] = c.phase;
        }
        _ => {}
    })
    .unwrap();
    out
}

/// Cycles of the truth's force-against-sinkage slope (the estimate's short window).
const TRUTH_WINDOW: usize = 30;

/// The ground's tangent stiffness under a foot at `p`, N/m. Hard ground: its linear law (a
/// slope over the truth's 0.1 mm of sinkage there is the contact damper's noise). Foam and soil:
/// the truth's slope of force against sinkage, which has the soil's memory (loading and
/// reloading differ) and the foam's viscous term (its slope while the foot still sinks is about
/// 25 % above the static plateau's 2e4 N/m).
fn tangent(t: &Terrain, p: &Vector3<f64>, truth: &[(f64, f64)]) -> f64 {
    match t.probe(p).map(|p| p.material) {
        Some(MaterialKind::Hard) => t.materials.hard.stiffness,
        _ => slope(truth),
    }
}

/// Least-squares slope of y on x.
fn slope(xy: &[(f64, f64)]) -> f64 {
    let n = xy.len() as f64;
    let (mx, my) = xy
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (sxy, sxx) = xy.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (y - my), b + (x - mx) * (x - mx))
    });
    sxy / sxx
}

type Case<'a> = (&'a str, &'a str, f64, &'a [(&'a str, &'a str)]);

fn check(cases: &[Case], assert: bool) {
    for (launch, terrain, seconds, more) in cases {
        let got = run(launch, terrain, *seconds, more);
        for g in &got {
            eprintln!(
                "{terrain}: estimate / plant median {:.2} over {} loading cycles, {:.0} % of them \
                 within 30 %",
                g.median,
                g.cycles,
                100.0 * g.within
            );
        }
        assert!(
            got.len() >= 4,
            "{terrain}: {} touch-downs scored",
            got.len()
        );
        if assert {
            for g in got {
                assert!(
                    (g.median - 1.0).abs() <= 0.3,
                    "{terrain}: median {:.2}",
                    g.median
                );
            }
        }
    }
}

/// The rig stepping in place (its stance point, as the paper's rig).
const IN_PLACE: &[(&str, &str)] = &[("planner.rig_footholds", "[]")];

/// Hard ground and foam under the rig's stepping leg in place, and fresh clay under it on its
/// footholds (every step on ground no foot has pressed), the others on asphalt.
#[test]
fn the_estimated_contact_stiffness_matches_the_plant_s_under_the_rig() {
    check(
        &[
            ("launch-single-leg.toml", "flat-hard.toml", 24.0, IN_PLACE),
            ("launch-single-leg.toml", "foam-patch.toml", 24.0, IN_PLACE),
            ("launch-single-leg.toml", "soil-patch.toml", 24.0, &[]),
        ],
        true,
    );
}

/// The rig on its shipped footholds (up to 0.5 m off the stance point, fresh ground at every
/// step) on hard ground and on sand (every foot on it): measured, not asserted
/// (docs/results/2026-12-25-fresh-ground.md).
#[test]
#[ignore = "a measurement: cargo test --release -p hexmesh-sim --test stiffness -- --ignored --nocapture"]
fn the_estimated_contact_stiffness_on_the_rig_s_footholds() {
    check(
        &[
            ("launch-single-leg.toml", "flat-hard.toml", 24.0, &[]),
            ("launch-single-leg.toml", "flat-sand.toml", 24.0, &[]),
        ],
        false,
    );
}

/// The walk on the clay hillside and on sand, every leg: measured, not asserted. The others'
/// compression is taken at the stiffest ground's, so where they stand on soft ground as well
/// the estimate comes out low (docs/results/2026-12-24-damping-schedule.md).
#[test]
#[ignore = "a measurement: cargo test --release -p hexmesh-sim --test stiffness -- --ignored --nocapture"]
fn the_estimated_contact_stiffness_under_the_walk_on_soft_ground() {
    check(
        &[
            ("launch.toml", "hillside-soil-10.toml", 30.0, &[]),
            ("launch.toml", "flat-sand.toml", 30.0, &[]),
        ],
        false,
    );
}

//! The force loops' common mode (issue 33): pushing every support foot down by the same amount
//! raises the torso and changes no foot force, so under AD and AF (no spring) nothing pulls the
//! corrections back. The planner's support-plane spring (`pose_stiffness_n_m`) holds the torso
//! at its planned height; without it the torso rides high and the corrections reach the clamp.

use hexmesh_config::{overrides::Set, Launch};
use hexmesh_sim::{Sim, SimOptions};
use ipc_types::{phase, SampleRef, LEGS, TOPICS};
use std::collections::HashMap;
use std::path::PathBuf;

struct Run {
    /// 95th percentile of |torso height against plan|, m, from 10 s on.
    p95_height_m: f64,
    /// Leg-cycles with the correction at its clamp, from 10 s (the walk; the stand-up under AF
    /// still reaches it, fewer times with the spring than without).
    clamped: u64,
}

fn run(method: &str, terrain: &str, spring: bool) -> Run {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut sets = vec![Set {
        key: "leg_ctrl.method".into(),
        value: method.into(),
    }];
    if !spring {
        for key in ["planner.pose_stiffness_n_m", "planner.pose_damping_n_s_m"] {
            sets.push(Set {
                key: key.into(),
                value: "0.0".into(),
            });
        }
    }
    let launch = Launch::load_with(&root.join("launch.toml"), &sets).unwrap();
    let clamp = launch.file.leg_ctrl.max_correction;
    let opt = SimOptions {
        duration_s: Some(30.0),
        seed: Some(1),
        terrain: Some(root.join("terrain").join(terrain)),
    };
    let mut sim = Sim::new(&launch, &opt).unwrap();
    // the support feet's planned heights (torso frame) by the cycle they are for
    let mut plan: HashMap<u64, [Option<f64>; LEGS]> = HashMap::new();
    let mut rpy = [0.0; 3];
    let mut heights = Vec::new();
    let mut clamped = 0;
    let from = 10_000_000 / launch.file.mesh.cycle_us as u64; // the cycle at 10 s
    sim.run(&mut |p| match p.sample {
        SampleRef::RobotState(s) => rpy = s.imu.rpy,
        SampleRef::LegSetpoint(sp) => {
            let l = TOPICS[p.topic].leg.expect("a leg's topic");
            let z = matches!(sp.phase, phase::SUPPORT | phase::STAND).then_some(sp.foot_pos[2]);
            plan.entry(sp.header.seq).or_default()[l] = z;
        }
        SampleRef::LegCommand(c) if c.header.seq >= from => {
            clamped += u64::from(c.correction_z.abs() >= clamp - 1e-9);
        }
        SampleRef::TerrainEstimate(t) => {
            let Some(planned) = plan.remove(&t.header.seq) else {
                return;
            };
            if t.header.seq < from {
                return;
            }
            let to_torso = hexmesh_robot::geometry::attitude_rpy(&rpy).inverse();
            let d: Vec<f64> = (0..LEGS)
                .filter(|l| t.contact_mask & (1 << l) != 0)
                .filter_map(|l| {
                    let f = t.foot_b[l];
                    let z = (to_torso * nalgebra::Vector3::new(f.x, f.y, f.z)).z;
                    planned[l].map(|p| z - p)
                })
                .collect();
            if d.len() >= 3 {
                heights.push((d.iter().sum::<f64>() / d.len() as f64).abs());
            }
        }
        _ => {}
    })
    .unwrap();
    assert!(heights.len() > 15_000, "{} cycles scored", heights.len());
    heights.sort_by(f64::total_cmp);
    Run {
        p95_height_m: heights[heights.len() * 95 / 100],
        clamped,
    }
}

#[test]
fn every_leg_under_af_on_hard_ground_holds_the_planned_height() {
    let on = run("af", "flat-hard.toml", true);
    let off = run("af", "flat-hard.toml", false);
    eprintln!(
        "af, hard ground: |height against plan| p95 {:.4} m, {} clamped (without the spring \
         {:.4} m, {})",
        on.p95_height_m, on.clamped, off.p95_height_m, off.clamped
    );
    assert!(on.p95_height_m <= 0.01, "{:.4} m", on.p95_height_m);
    assert_eq!(on.clamped, 0);
    // the drift the spring removes: without it the torso rides high against the clamp
    assert!(
        off.p95_height_m > 0.03 && off.clamped > 0,
        "{:.4} m, {}",
        off.p95_height_m,
        off.clamped
    );
}

//! The energy-optimal posture online.

use super::*;

/// The energy-optimal posture on a 10 deg slope: without a network the direct search runs
/// over the cycles and lands on the same posture as the whole optimisation; with the shipped
/// network the target is its answer. The torso moves there at the set rates, the feet stay
/// continuous and reachable, and no step allocates.
#[test]
fn the_posture_moves_to_the_energy_optimum() {
    let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
    let c = PlannerConfig {
        posture: Some(posture_cfg()),
        ..cfg()
    };
    let slope = -10f64.to_radians();
    let est = sloped(slope);
    let net_path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../posture-net.toml");
    let net = posture::Net::load(std::path::Path::new(net_path)).unwrap();
    for with_net in [false, true] {
        let mut p = Planner::new(&c, Cycle::default(), &robot);
        if with_net {
            p.set_posture_net(net).unwrap();
        }
        let mut last = p.step(&PlannerInputs {
            cycle: 0,
            terrain: Some(&est),
            ..Default::default()
        });
        let end = (p.walk_start() * 1000.0) as u64 + 15_000;
        let (n, ()) = alloc_count::count(|| {
            for k in 1..end {
                let sp = p.step(&PlannerInputs {
                    cycle: k,
                    terrain: Some(&est),
                    ..Default::default()
                });
                for l in 0..LEGS {
                    let d = Vector3::from(sp[l].foot_pos) - Vector3::from(last[l].foot_pos);
                    assert!(d.norm() < 2e-3, "leg {l} jumps at {k}");
                }
                last = sp;
            }
        });
        assert_eq!(n, 0, "allocations");
        let r = p.posture_report().unwrap();
        let want = if with_net {
            net.eval(&posture::Slope {
                pitch: slope,
                roll: 0.0,
            })
        } else {
            let m = energy_model(
                &c,
                Cycle::default(),
                &posture_cfg(),
                &robot,
                POSTURE_SEARCH_DT,
            );
            posture::optimise(
                &m,
                posture::Slope {
                    pitch: slope,
                    roll: 0.0,
                },
            )
            .unwrap()
        };
        assert_eq!(r.target, Some(want), "with_net {with_net}");
        assert_eq!(r.current, Some(want), "reached within 15 s");
        assert_eq!((r.searches > 0, r.net_cycles > 0), (!with_net, with_net));
        for sp in last {
            let leg = &robot.legs[sp.leg as usize];
            let q = leg.ik(&Vector3::from(sp.foot_pos)).unwrap();
            assert!(leg.in_range(&q));
        }
    }
}

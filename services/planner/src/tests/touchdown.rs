//! The walk answering the measured foot forces: touch-down, search, lift-off.

use super::*;

/// The first group's feet measure their asked force through a first-order lag `tau` s
/// (slow soft ground; infinite: they never unload), the others what they were asked: at
/// the walk's first lift-off the group stays in support, planned nothing, and every foot
/// holds still while the step waits; it lifts off once both carry less than 500 N, or
/// after the 1 s limit. Returns the cycle of lift-off past the planned one, the counts.
fn lift_off_over(tau: f64) -> (u64, Touchdowns) {
    let mut p = reacting();
    let start = p.cycle.cycles(p.walk_start());
    let g = PAIRS[0];
    let mut f = [0.0; LEGS];
    let mut last: Option<[LegSetpoint; LEGS]> = None;
    let mut lifted = None;
    for k in 0..start + 2000 {
        let sp = p.step(&PlannerInputs {
            cycle: k,
            foot_force: Some(f),
            ..Default::default()
        });
        let loaded = g.iter().any(|&l| f[l] > 500.0);
        if k >= start && lifted.is_none() {
            if g.iter().all(|&l| sp[l].phase == phase::SWING) {
                lifted = Some(k - start);
            } else {
                assert!(loaded, "{k}: waits only for a loaded foot");
                for l in g {
                    assert_eq!(sp[l].phase, phase::SUPPORT, "{k}");
                    assert_eq!(sp[l].force_desired, 0.0, "{k}");
                }
                // the others hold still, the group rises at the search speed
                let l = last.unwrap();
                for j in 0..LEGS {
                    let mut want = l[j].foot_pos;
                    if g.contains(&j) && k > start {
                        want[2] += 0.05e-3;
                    }
                    for (got, want) in sp[j].foot_pos.iter().zip(want) {
                        assert!((got - want).abs() < 1e-9, "{k} leg {j}");
                    }
                }
            }
        }
        if lifted == Some(k - start) {
            // the swing starts from where the wait left the foot
            let l = last.unwrap();
            for j in g {
                assert!((sp[j].foot_pos[2] - l[j].foot_pos[2]).abs() < 1e-4, "{k}");
            }
        }
        for l in 0..LEGS {
            let asked = sp[l].force_desired;
            f[l] = if sp[l].phase == phase::SWING {
                0.0
            } else if !g.contains(&l) {
                asked
            } else if k < start - 250 {
                3000.0
            } else {
                // the handover and after: the force follows the asked one, lagging
                f[l] + (asked - f[l]) * (1e-3 / tau)
            };
        }
        last = Some(sp);
    }
    (lifted.expect("lifted off"), p.touchdowns)
}

#[test]
fn a_foot_still_loaded_at_lift_off_stays_in_support_while_the_step_waits() {
    // 3 kN from the handover's start, lagging 0.5 s: below 500 N after about 0.5 ln 6
    // = 0.9 s, 0.65 s past the planned lift-off, within the 1 s limit
    let (waited, n) = lift_off_over(0.5);
    assert!((600..1000).contains(&waited), "waited {waited}");
    assert_eq!((n.lift_waits, n.lift_exhausted), (2, 0));
    // never unloading: the step goes on after the limit
    let (waited, n) = lift_off_over(f64::INFINITY);
    assert!(waited.abs_diff(1000) <= 2, "waited {waited}");
    assert_eq!((n.lift_waits, n.lift_exhausted), (2, 2));
    // unloaded in time: no wait
    let (waited, n) = lift_off_over(0.005);
    assert!(waited <= 1, "waited {waited}");
    assert_eq!((n.lift_waits, n.lift_exhausted), (0, 0));
}

/// The walk's first `n` cycles over ground of 1e6 N/m: a swinging LF meets it at torso z
/// `lf_ground`, the other swinging feet 2 mm above their planned touch-down (the torso's
/// sag); feet down measure what they were asked. `each` sees every cycle's setpoints.
fn walk_over(
    p: &mut Planner,
    lf_ground: f64,
    n: u64,
    mut each: impl FnMut(u64, &[LegSetpoint; LEGS]),
) {
    let mut f = [0.0; LEGS];
    for k in 0..n {
        let sp = p.step(&PlannerInputs {
            cycle: k,
            foot_force: Some(f),
            ..Default::default()
        });
        for l in 0..LEGS {
            let ground = if l == 0 { lf_ground } else { -0.398 };
            f[l] = if sp[l].phase == phase::SWING {
                (1e6 * (ground - sp[l].foot_pos[2])).max(0.0)
            } else {
                sp[l].force_desired
            };
        }
        let total: f64 = sp.iter().map(|s| s.force_desired).sum();
        if k > p.cycle.cycles(p.stand_end()) {
            assert!((total - p.weight).abs() < 1e-6, "{k}: {total}");
        }
        each(k, &sp);
    }
}

/// LF meets a 0.1 m block on its way down: it lands there, stops descending and moving
/// along the ground (a ground point from then on), expects the transition force, and the
/// next step goes on from where it stands; its height returns to the plan over that step.
#[test]
fn a_foot_meeting_the_ground_early_is_taken_into_support() {
    let mut p = reacting();
    let start = p.cycle.cycles(p.walk_start());
    let planned = start + p.cycle.cycles(p.walk.gait.swing_time);
    let step = p.cycle.cycles(p.cfg.step_time_s);
    let (mut landed, mut held, mut prev) = (None, None::<[f64; 3]>, None::<LegSetpoint>);
    walk_over(&mut p, -0.3, start + 2 * step, |k, sp| {
        let lf = sp[0];
        if k >= start && landed.is_none() && lf.phase == phase::TRANSITION {
            landed = Some(k);
            assert!(
                (-0.305..=-0.3).contains(&lf.foot_pos[2]),
                "{:?}",
                lf.foot_pos
            );
        }
        if landed.is_some() && k < start + step {
            // the transition, then the handover (the last 0.25 s) in support
            let want = if k < start + step - 250 {
                phase::TRANSITION
            } else {
                phase::SUPPORT
            };
            assert_eq!(lf.phase, want, "{k}");
            if want == phase::TRANSITION {
                assert_eq!(lf.force_desired, 6000.0);
            }
            // a ground point: it moves back at the body speed, at the height it landed
            if let Some(h) = held {
                let dx = lf.foot_pos[0] - h[0];
                assert!((dx + 1e-3 * 0.8 / 6.5).abs() < 1e-9, "{k}: {dx}");
                assert_eq!(lf.foot_pos[2], h[2]);
            }
            held = Some(lf.foot_pos);
        }
        if let Some(q) = prev {
            let d = Vector3::from(lf.foot_pos) - Vector3::from(q.foot_pos);
            assert!(d.norm() < 2e-3, "LF jumps at {k}");
        }
        prev = Some(lf);
    });
    let landed = landed.expect("LF landed");
    assert!(landed + 200 < planned, "{landed} vs {planned}");
    assert_eq!(p.touchdowns.searched, 0);
    assert!(p.touchdowns.early >= 1);
    // one step later it stands at the planned height again
    assert!((prev.unwrap().foot_pos[2] + 0.4).abs() < 1e-9);
}

/// LF finds no ground at its planned touch-down: the step waits with every other foot
/// still while LF searches down at the set speed; found 5 cm lower, it lands there and the
/// walk goes on a second later. A hole deeper than the search depth: the step goes on
/// after the search, the foot held at the limit.
#[test]
fn a_foot_finding_no_ground_searches_down_while_the_step_waits() {
    for (ground, depth, exhausted) in [(-0.45, 0.05, 0), (-0.7, 0.1, 1)] {
        let mut p = reacting();
        let start = p.cycle.cycles(p.walk_start());
        let planned = start + p.cycle.cycles(p.walk.gait.swing_time);
        let step = p.cycle.cycles(p.cfg.step_time_s);
        let (mut found, mut lr_lifts, mut last) = (None, None, None::<[LegSetpoint; LEGS]>);
        walk_over(&mut p, ground, start + 2 * step + 2500, |k, sp| {
            if k > planned && found.is_none() {
                if sp[0].phase == phase::SWING {
                    // searching: LF descends at 0.05 m/s, every other foot holds still
                    let l = last.unwrap();
                    let dz = sp[0].foot_pos[2] - l[0].foot_pos[2];
                    assert!((dz + 0.05e-3).abs() < 1e-9, "{k}: {dz}");
                    for j in 1..LEGS {
                        assert_eq!(sp[j].foot_pos, l[j].foot_pos, "{k} leg {j}");
                        assert_eq!(sp[j].foot_vel, [0.0; 3]);
                    }
                } else {
                    found = Some(k);
                    let z = sp[0].foot_pos[2];
                    let want = (ground - 1e-3).max(-0.5);
                    assert!((z - want).abs() < 2e-4, "{k}: {z} vs {want}");
                }
            }
            if lr_lifts.is_none() && k > start && sp[2].phase == phase::SWING {
                lr_lifts = Some(k);
            }
            last = Some(*sp);
        });
        let waited = found.unwrap() - planned;
        let want = (depth / 0.05 * 1000.0) as u64;
        assert!(
            waited.abs_diff(want) <= 25,
            "waited {waited} cycles, {want}"
        );
        // the next group lifts off a transition after LF's landing
        let lifts = lr_lifts.unwrap();
        assert!(lifts.abs_diff(found.unwrap() + 500) <= 2, "{lifts}");
        assert_eq!(
            (p.touchdowns.searched, p.touchdowns.exhausted),
            (1, exhausted)
        );
    }
}

/// The swing lands on the ground before it sinks: with the support feet estimated 3 cm
/// sunk, the first group's planned touch-down is 3 cm above the plane they stand on, and
/// its plan stays continuous.
#[test]
fn the_swing_lands_above_the_sunk_support_feet() {
    let touchdown_z = |sink: f64| {
        let mut p = reacting();
        let mut est = sloped(0.0);
        est.sinkage = [sink; LEGS];
        let start = p.cycle.cycles(p.walk_start());
        let planned = start + p.cycle.cycles(p.walk.gait.swing_time);
        let (mut last, mut z) = (None::<[f64; 3]>, 0.0);
        for k in 0..planned {
            let sp = p.step(&PlannerInputs {
                cycle: k,
                terrain: Some(&est),
                ..Default::default()
            });
            let lf = sp[PAIRS[0][0]].foot_pos;
            if let Some(q) = last.filter(|_| k > start) {
                let d = Vector3::from(lf) - Vector3::from(q);
                assert!(d.norm() < 2e-3, "{k}: jumps {d:?}");
            }
            (last, z) = (Some(lf), lf[2]);
        }
        z
    };
    let dz = touchdown_z(0.03) - touchdown_z(0.0);
    assert!((dz - 0.03).abs() < 1e-4, "{dz}");
}

/// Repositioning on soft ground: a stepping foot loaded by the torso settling onto it as
/// it lifts stands, planned nothing, until it carries under 500 N; then it steps on.
#[test]
fn a_stepping_foot_loaded_while_repositioning_stands_until_unloaded() {
    let mut p = reacting();
    let (stepping, unloads) = (0, 300);
    let mut phases = Vec::new();
    for k in 0..600u64 {
        let mut f = [0.0; LEGS];
        f[stepping] = if (20..unloads).contains(&k) {
            3000.0
        } else {
            0.0
        };
        let sp = p.step(&PlannerInputs {
            cycle: k,
            foot_force: Some(f),
            ..Default::default()
        });
        phases.push((sp[stepping].phase, sp[stepping].force_desired));
    }
    assert!(phases[..20].iter().all(|&(ph, _)| ph == phase::SWING));
    assert!(phases[20..unloads as usize]
        .iter()
        .all(|&(ph, f)| ph == phase::STAND && f == 0.0));
    assert!(phases[unloads as usize..]
        .iter()
        .all(|&(ph, _)| ph == phase::SWING));
    assert_eq!(p.touchdowns.lift_waits, 1);
}

/// The last quarter second of the co-support hands the next group's load to the other
/// legs: its forces fall to nearly nothing by lift-off while the weight stays carried.
#[test]
fn the_group_about_to_swing_hands_its_load_over() {
    let mut p = reacting();
    let start = p.cycle.cycles(p.walk_start());
    let step = p.cycle.cycles(p.cfg.step_time_s);
    let window = start + step - 250..start + step;
    let mut last = [f64::INFINITY; 2];
    walk_over(&mut p, -0.398, start + step + 10, |k, sp| {
        // the first group's share before the walk, the second's at step 0's end
        let g = if k < start { 0 } else { 1 };
        if (start - 250..start).contains(&k) || window.contains(&k) {
            for (i, &l) in PAIRS[g].iter().enumerate() {
                assert!(sp[l].force_desired < last[i], "{k} leg {l}");
                last[i] = sp[l].force_desired;
            }
        } else {
            last = [f64::INFINITY; 2];
        }
        if k == start - 1 || k == start + step - 1 {
            for l in PAIRS[g] {
                assert!(
                    sp[l].force_desired < 60.0,
                    "{k} leg {l}: {}",
                    sp[l].force_desired
                );
            }
        }
    });
}

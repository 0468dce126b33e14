use super::*;
use hexmesh_config::{NoiseConfig, VisionConfig};
use ipc_types::GroundTruth;

pub fn config() -> PlantConfig {
    PlantConfig {
        bind: "127.0.0.1:0".into(),
        host: "127.0.0.1:0".into(),
        lockstep_timeout_ms: 100,
        substeps: 5,
        terrain: String::new(),
        noise: NoiseConfig {
            imu_angle: 5e-4,
            imu_angle_bias: 1e-3,
            gyro: 2e-3,
            gyro_bias: 1e-3,
            accel: 0.02,
            cylinder: 2e-5,
            foot_force: 20.0,
            pressure: 2e4,
        },
        vision: VisionConfig {
            range_m: 10.0,
            fov_deg: 120.0,
            error_m: 0.003,
            rate_hz: 10.0,
        },
    }
}

fn robot() -> RobotModel {
    RobotModel::from_str("robot.toml", hexmesh_robot::DEFAULT_ROBOT_TOML).unwrap()
}

fn terrain(text: &str) -> Terrain {
    Terrain::from_str("test.toml", text).unwrap()
}

fn flat(material: &str) -> Terrain {
    terrain(&format!(
        "name = \"t\"\n[ground]\nmaterial = \"{material}\"\n"
    ))
}

fn stand_command(plant: &Plant, height: f64) -> CommandFrame {
    let mut c = CommandFrame::default();
    for l in 0..LEGS {
        let s = plant.robot.stance[l];
        let q = plant.robot.legs[l]
            .ik(&Vector3::new(s[0], s[1], -height))
            .unwrap();
        c.legs[l] = [q[0] as f32, q[1] as f32, q[2] as f32];
    }
    c
}

/// The robot stood up to 0.4 m on hard ground and settled (6 s).
fn standing_on_hard_ground() -> Plant {
    let mut p = Plant::new(config(), Cycle::default(), robot(), flat("hard"), 1);
    let cmd = stand_command(&p, 0.4);
    p.apply(&cmd);
    run(&mut p, 6000);
    p
}

fn run(p: &mut Plant, cycles: usize) {
    for _ in 0..cycles {
        p.step();
    }
}

fn vertical_sum(t: &GroundTruth) -> f64 {
    t.foot_force.iter().map(|f| f.z).sum::<f64>()
}

#[test]
fn resting_torso_carries_the_weight() {
    let mut p = Plant::new(config(), Cycle::default(), robot(), flat("hard"), 1);
    run(&mut p, 2000);
    let t = p.truth();
    let total = t.torso_ground_force + vertical_sum(&t);
    assert!((total / p.robot.weight() - 1.0).abs() < 0.005, "{total}");
}

#[test]
fn standing_on_hard_ground_carries_m_g_and_settles() {
    let p = standing_on_hard_ground();
    let t = p.truth();
    assert!((t.position[2] - 0.4).abs() < 0.02, "{:?}", t.position);
    assert_eq!(t.torso_ground_force, 0.0);
    let feet = vertical_sum(&t);
    assert!((feet / p.robot.weight() - 1.0).abs() < 0.005, "{feet}");
    // settled: no motion left
    let speed = Vector3::from(t.velocity).norm();
    assert!(speed < 1e-3, "{speed}");
    assert!(Vector3::from(t.rate).norm() < 1e-3);
    assert!(t.rpy[0].abs() < 0.01 && t.rpy[1].abs() < 0.01);
}

#[test]
fn standing_on_soil_sinks_as_bekker_says() {
    let mut p = Plant::new(config(), Cycle::default(), robot(), flat("soil"), 1);
    // stand up slowly, as the planner does, so every foot is loaded monotonically
    let rest = p.robot.size.z / 2.0;
    let normal = p.terrain.normal;
    let mut peak = [0.0f64; LEGS];
    for i in 0..15000 {
        let h = rest + (0.4 - rest) * (i.min(12000)) as f64 / 12000.0;
        let cmd = stand_command(&p, h);
        p.apply(&cmd);
        p.step();
        let t = p.truth();
        for l in 0..LEGS {
            peak[l] = peak[l].max(Vector3::from(t.foot_force[l]).dot(&normal));
        }
    }
    let t = p.truth();
    let soil = p.terrain.materials.soil;
    for l in 0..LEGS {
        // a foot of a six-legged stance is not loaded monotonically (the load shifts between
        // legs as they sink): its sinkage is Bekker's for the largest load it carried, and the
        // load it settles to sits on the steeper unloading line above Bekker's curve
        let f = Vector3::from(t.foot_force[l]).dot(&normal);
        // (the plate-load test in terrain.rs checks Bekker's law itself within 2 %)
        let deepest = p.feet[l].z_max();
        assert!(
            deepest <= soil.bekker_sinkage(peak[l]) * 1.001,
            "leg {l}: peak {:.0} N sank {deepest:.5} m",
            peak[l]
        );
        let now = t.sinkage[l];
        assert!(
            now >= soil.bekker_sinkage(f) && now <= deepest && now > 0.005,
            "leg {l}: {f:.0} N, {now} m"
        );
        // at rest the foot force is the soil's static force at its sinkage
        let stat = soil.force(now, deepest);
        assert!(
            (f / stat - 1.0).abs() < 0.01,
            "leg {l}: {f:.0} N vs {stat:.0} N"
        );
        assert!((now / soil.bekker_sinkage(f) - 1.0).abs() < 0.05, "leg {l}");
    }
}

#[test]
fn standing_on_a_14_degree_asphalt_slope_does_not_slide() {
    let t = terrain(
        "name = \"r\"\n[ground]\nmaterial = \"hard\"\nslope_deg = 14.0\nuphill_deg = 90.0\n",
    );
    let mut p = Plant::new(config(), Cycle::default(), robot(), t, 3);
    let cmd = stand_command(&p, 0.4);
    p.apply(&cmd);
    run(&mut p, 5000);
    let a = p.truth();
    run(&mut p, 2000);
    let b = p.truth();
    for l in 0..LEGS {
        let slide = (Vector3::from(a.foot_pos[l]) - Vector3::from(b.foot_pos[l])).norm();
        assert!(slide < 1e-3, "leg {l} slid {slide} m");
    }
    // parallel to the slope: a plane rising towards +y has normal (0, -sin, cos) = Rx(+14) z
    assert!((b.rpy[0].to_degrees() - 14.0).abs() < 0.3, "{:?}", b.rpy);
    assert!(
        (b.slope_roll.to_degrees() - 14.0).abs() < 1e-6,
        "{}",
        b.slope_roll
    );
    assert!(b.slope_pitch.abs() < 1e-9);
    let feet = vertical_sum(&b);
    assert!((feet / p.robot.weight() - 1.0).abs() < 0.005, "{feet}");
}

#[test]
fn raising_the_torso_costs_at_least_its_potential_energy() {
    let mut p = Plant::new(config(), Cycle::default(), robot(), flat("hard"), 1);
    let low = stand_command(&p, 0.3);
    p.apply(&low);
    let mut last = 0.0;
    for _ in 0..6000 {
        p.step();
        let e = p.truth().energy;
        assert!(e >= last, "energy meter went down: {last} -> {e}");
        last = e;
    }
    let a = p.truth();
    let high = stand_command(&p, 0.4);
    p.apply(&high);
    for _ in 0..4000 {
        p.step();
        let e = p.truth().energy;
        assert!(e >= last);
        last = e;
    }
    let b = p.truth();
    let lift = b.position[2] - a.position[2];
    assert!((lift - 0.1).abs() < 0.01, "{lift}");
    let work = p.robot.weight() * lift;
    let spent = b.energy - a.energy;
    assert!(spent >= work, "spent {spent:.0} J for {work:.0} J of lift");
}

/// The energy budget accounts for every joule of the meter both ways (by flow and by
/// pressure), no term negative; a stand-up with every foot down has no swing motion, and its
/// pressure is made of load and margin, the rest being the pump's lag and standby floor.
#[test]
fn the_energy_budget_sums_to_the_meter_both_ways() {
    use ipc_types::budget::*;
    let p = standing_on_hard_ground();
    let t = p.truth();
    let b = t.energy_budget;
    assert!(t.energy > 1e4, "{}", t.energy);
    assert!(b.iter().all(|v| *v >= 0.0), "{b:?}");
    let by_flow = b[SWING_MOTION] + b[STANCE_MOTION] + b[LEAKAGE_COMPRESSION];
    let by_pressure = b[LOAD] + b[MARGIN] + b[EXCESS];
    assert!(
        (by_flow / t.energy - 1.0).abs() < 1e-9,
        "{b:?} {}",
        t.energy
    );
    assert!(
        (by_pressure / t.energy - 1.0).abs() < 1e-9,
        "{b:?} {}",
        t.energy
    );
    assert!(
        b[STANCE_MOTION] > 0.5 * t.energy,
        "lifting the torso: {b:?}"
    );
    // the legs lift the torso from the ground: the feet are on it throughout
    assert!(b[SWING_MOTION] < 0.01 * t.energy, "{b:?}");
    assert!(b[LOAD] > b[MARGIN] && b[MARGIN] > 0.0, "{b:?}");
}

#[test]
fn a_stride_s_energy_per_step_and_cost_of_transport_by_hand() {
    // 90 kJ over 9 s and 0.9 m, 3 s steps, 3.55 t: 10 kW, 30 kJ a step, P / (m g v) = 2.87
    let e = crate::stats::StrideEnergy::new(90e3, 9.0, 0.9, 3550.0 * 9.81, 3.0).unwrap();
    assert_eq!((e.mean_power_w, e.step_j), (1e4, 3e4));
    assert!((e.cost_of_transport - 1e4 / (3550.0 * 9.81 * 0.1)).abs() < 1e-12);
    assert!(crate::stats::StrideEnergy::new(0.0, 0.0, 0.0, 1.0, 3.0).is_none());
}

#[test]
fn same_seed_same_frames() {
    let run = |seed| {
        let t = terrain(
            "name = \"c\"\n[ground]\nmaterial = \"soil\"\n\
             [[obstacle]]\nclass = \"boulder\"\ncenter = [4.0, 0.0]\nsize = [0.8, 0.8, 0.5]\n",
        );
        let mut p = Plant::new(config(), Cycle::default(), robot(), t, seed);
        let cmd = stand_command(&p, 0.3);
        p.apply(&cmd);
        (0..300).map(|_| (p.step(), p.detect())).collect::<Vec<_>>()
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7), run(8));
}

#[test]
fn the_detector_reports_obstacles_ahead_within_millimetres() {
    let t = terrain(
        "name = \"c\"\n[ground]\nmaterial = \"hard\"\n\
         [[obstacle]]\nclass = \"boulder\"\ncenter = [5.0, 1.0]\nsize = [0.8, 0.8, 0.5]\n\
         [[obstacle]]\nclass = \"trunk\"\ncenter = [3.0, 0.0]\nsize = [0.5, 0.5, 2.0]\n\
         [[obstacle]]\nclass = \"car\"\ncenter = [-5.0, 0.0]\nsize = [4.0, 2.0, 1.5]\n",
    );
    let mut p = Plant::new(config(), Cycle::default(), robot(), t, 1);
    let f = p.detect();
    assert_eq!(f.count, 2, "the car behind is not seen");
    let o = f.obstacles;
    assert_eq!(o[0].class, terrain::ObstacleClass::Trunk.code());
    let z = -p.truth().position[2];
    for (got, want) in o[0].position.iter().zip([3.0, 0.0, z]) {
        assert!((*got as f64 - want).abs() < 0.015, "{:?}", o[0].position);
    }
    assert_eq!(o[1].size, [0.8, 0.8, 0.5]);
}

#[test]
fn valve_commands_drive_the_cylinders() {
    let mut p = Plant::new(config(), Cycle::default(), robot(), flat("hard"), 1);
    let mut c = CommandFrame {
        target_kind: TARGET_VALVES,
        ..Default::default()
    };
    c.legs[1] = [0.5, 0.0, 0.0]; // LM hip extends: theta1 grows
    p.apply(&c);
    let q0 = p.q[1][0];
    run(&mut p, 200);
    assert!(p.q[1][0] > q0 + 0.01, "{} -> {}", q0, p.q[1][0]);
    assert!(p.truth().energy > 0.0);
}

/// The robot's own valve loop (`servo_gain`, `pressure_feedback`) answering a step of one
/// joint target, in swing (LM's foot lifted) or in stance (all six down, the torso's weight on
/// the legs): the time to 63 % of the cylinder's final travel (a first-order lag's time
/// constant), its 10-90 % rise, overshoot, the steady error against the target, and that error
/// as leakage predicts it. What docs/plant.md reports as the servo's lag.
struct Step {
    lag_s: f64,
    rise_s: f64,
    overshoot: f64,
    /// Cylinder length, target minus final, m.
    error_m: f64,
    /// The spool that feeds the leakage at the final pressures, over the loop's gain, m: with
    /// the piston at rest, k u sqrt(p_s - p_A) = C_leak (p_A - p_B) (and the same out of B).
    leak_error_m: f64,
    /// The loop's velocity gain K_v at the step, 1/s.
    k_v: f64,
}

fn servo_step(lifted: bool, joint: usize, dq: f64) -> Step {
    let mut p = Plant::new(config(), Cycle::default(), robot(), flat("hard"), 1);
    let mut cmd = stand_command(&p, 0.4);
    p.apply(&cmd);
    run(&mut p, 6000);
    let leg = 1;
    if lifted {
        let s = p.robot.stance[leg];
        let q = p.robot.legs[leg]
            .ik(&Vector3::new(s[0], s[1], -0.4 + 0.15))
            .unwrap();
        cmd.legs[leg] = [q[0] as f32, q[1] as f32, q[2] as f32];
        p.apply(&cmd);
        run(&mut p, 2000);
    }
    let c = p.robot.cylinders[joint];
    let x0 = c.length(p.q[leg][joint]).0;
    // the loop's velocity gain before the step (Merritt 1967, 7.2): K_v = K_p K_q / A, the
    // flow gain K_q = k sqrt(p_s - p_A) of the edge that feeds A (an extension)
    let h = p.robot.hydraulics;
    let k = h.valve_coefficient();
    let k_v =
        h.servo_gain * k * (p.pump.pressure - p.cyl[leg][joint].p_a).max(0.0).sqrt() / c.area_a;
    cmd.legs[leg][joint] += dq as f32;
    p.apply(&cmd);
    let mut x = Vec::new();
    for _ in 0..2000 {
        p.step();
        x.push(c.length(p.q[leg][joint]).0 - x0);
    }
    let target = c.length(cmd.legs[leg][joint] as f64).0 - x0;
    let last = x[x.len() - 1];
    let reached = |share: f64| {
        x.iter()
            .position(|v| v / last >= share)
            .map_or(f64::INFINITY, |k| (k + 1) as f64 * 1e-3)
    };
    let cyl = p.cyl[leg][joint];
    // the spool feeds the chamber at the higher pressure, which leaks into the other
    let (fed, other, sign) = if cyl.p_a >= cyl.p_b {
        (cyl.p_a, cyl.p_b, 1.0)
    } else {
        (cyl.p_b, cyl.p_a, -1.0)
    };
    let u = sign * h.leakage * (fed - other) / (k * (p.pump.pressure - fed).max(1.0).sqrt());
    let st = Step {
        lag_s: reached(0.632),
        rise_s: reached(0.9) - reached(0.1),
        overshoot: x.iter().map(|v| v / last).fold(0.0, f64::max) - 1.0,
        error_m: target - last,
        leak_error_m: u / h.servo_gain,
        k_v,
    };
    eprintln!(
        "{} joint {joint}, step {:.1} mm: 63 % at {:.0} ms (1 / K_v {:.0} ms), 10-90 % {:.0} ms, overshoot {:.0} %, steady error {:.2} mm (leakage predicts {:.2} mm)",
        if lifted { "swing" } else { "stance" },
        target * 1e3,
        st.lag_s * 1e3,
        1e3 / k_v,
        st.rise_s * 1e3,
        st.overshoot * 100.0,
        st.error_m * 1e3,
        st.leak_error_m * 1e3
    );
    st
}

#[test]
fn the_valve_loop_answers_a_joint_step_in_swing_and_in_stance() {
    for (lifted, joint, dq) in [
        (true, 1, 0.02),
        (true, 2, 0.02),
        (false, 1, 0.02),
        (false, 2, 0.02),
    ] {
        let s = servo_step(lifted, joint, dq);
        // stable: no ringing past 25 % of the travel, settled within 2 s
        assert!(
            s.lag_s < 0.5 && s.overshoot < 0.25,
            "lag {} overshoot {}",
            s.lag_s,
            s.overshoot
        );
        if lifted {
            // free of load, the loop is first order with the time constant 1 / K_v, to 30 %
            assert!(
                (s.lag_s * s.k_v - 1.0).abs() < 0.3,
                "lag {} against 1 / K_v {}",
                s.lag_s,
                1.0 / s.k_v
            );
        }
        // a proportional loop holds the spool that feeds the leakage: its steady error is
        // that spool over the gain, to 30 % (the rest: friction, the pressure feedback's tail)
        assert!(
            (s.error_m - s.leak_error_m).abs() <= 0.3 * s.leak_error_m.abs() + 5e-5,
            "error {} against {} by leakage",
            s.error_m,
            s.leak_error_m
        );
    }
}

/// The thigh's oil column under the torso, for the valve loop's derivation (docs/plant.md):
/// a quarter of the robot's weight on LM's foot, standing at 0.4 m. The torso's mass reflected
/// onto the piston is m (dz_foot / dx_piston)^2 with dz_foot / dq from the leg's Jacobian and
/// dx_piston / dq the cylinder's lever arm; w_h = sqrt(k_h / m_eff) (Merritt 1967, 5.2).
#[test]
fn the_thigh_s_oil_column_under_the_torso() {
    let r = robot();
    let leg = 1;
    let s = r.stance[leg];
    let q = r.legs[leg].ik(&Vector3::new(s[0], s[1], -0.4)).unwrap();
    let (_, jac) = r.legs[leg].fk_jacobian(&q);
    let c = r.cylinders[1];
    let (len, lever) = c.length(q[1]);
    let ratio = jac[(2, 1)].abs() / lever.abs();
    let m_eff = r.mass / 4.0 * ratio * ratio;
    let x = len - c.length_min;
    let w_h = c.natural_frequency(r.hydraulics.bulk_modulus, x, m_eff);
    let k = r.hydraulics.valve_coefficient();
    let k_v = r.hydraulics.servo_gain * k * r.hydraulics.load_sensing_margin.sqrt() / c.area_a;
    eprintln!(
        "thigh: lever {lever:.3} m, foot {:.2} m per rad, ratio {ratio:.2}, reflected mass {m_eff:.0} kg, piston at {x:.3} m, w_h {w_h:.1} rad/s ({:.1} Hz), K_v at the margin {k_v:.1} 1/s, K_v / w_h {:.2}",
        jac[(2, 1)].abs(),
        w_h / std::f64::consts::TAU,
        k_v / w_h
    );
    // by hand from the same figures: k_h / m_eff
    let (v_a, v_b) = c.volumes(x);
    let k_h = r.hydraulics.bulk_modulus * (c.area_a.powi(2) / v_a + c.area_b.powi(2) / v_b);
    assert!((w_h - (k_h / m_eff).sqrt()).abs() < 1e-9);
    assert!(ratio > 1.0 && w_h > 0.0);
}

/// The same quarter of the robot on LM's foot with every oil column and the leg's structure:
/// each joint's column is a torsional spring k_h r^2 (r its lever arm), so the joints give the
/// foot the compliance J diag(1 / k_h r^2) J^T, in series with the structure's C
/// (`foot_compliance`); the heave mode is sqrt(k_z / m), k_z along z with the foot free across
/// (1 / C_zz) or held across by the friction's stick (K_zz). The thigh alone is the test above.
#[test]
fn the_heave_mode_with_the_knee_and_the_legs() {
    let r = robot();
    let leg = 1;
    let s = r.stance[leg];
    let q = r.legs[leg].ik(&Vector3::new(s[0], s[1], -0.4)).unwrap();
    let (_, jac) = r.legs[leg].fk_jacobian(&q);
    let m = r.mass / 4.0;
    let beta = r.hydraulics.bulk_modulus;
    let torsion: [f64; 3] = core::array::from_fn(|j| {
        let c = r.cylinders[j];
        let (len, lever) = c.length(q[j]);
        let (v_a, v_b) = c.volumes(len - c.length_min);
        beta * (c.area_a.powi(2) / v_a + c.area_b.powi(2) / v_b) * lever * lever
    });
    let joints = |which: &[usize]| {
        let mut d = Matrix3::zeros();
        for &j in which {
            d[(j, j)] = 1.0 / torsion[j];
        }
        jac * d * jac.transpose()
    };
    let w = |k: f64| (k / m).sqrt();
    let thigh = w(1.0 / joints(&[1])[(2, 2)]);
    let oil = joints(&[0, 1, 2]);
    let all = oil + r.structure.foot_compliance(&r.legs[leg], &q);
    let free = w(1.0 / all[(2, 2)]);
    let held = w(all.try_inverse().unwrap()[(2, 2)]);
    let oil_free = w(1.0 / oil[(2, 2)]);
    eprintln!(
        "LM heave under {m:.0} kg: thigh's column {thigh:.1} rad/s, every column {oil_free:.1}, \
         with the structure {free:.1} (foot free across) to {held:.1} rad/s (held across)"
    );
    // more springs in series can only soften it; held across it is stiffer than free
    assert!(oil_free <= thigh + 1e-9 && free < oil_free && held >= free);
    assert!(free > 10.0 && held < thigh * 1.5, "{free} {held} {thigh}");
}

/// Load sensing (issue 19): the load signal takes only the valves open beyond the
/// deadband. Standing with every valve closed the pump sits at standby although the thighs
/// carry the torso; opening one hip valve towards its working chamber makes that hip's load,
/// lower than the closed thighs', the one the pump follows.
#[test]
fn a_closed_valve_does_not_set_the_pump_pressure() {
    let mut p = standing_on_hard_ground();
    let h = p.robot.hydraulics;
    let mut valves = CommandFrame {
        target_kind: TARGET_VALVES,
        ..Default::default()
    };
    p.apply(&valves);
    run(&mut p, 300);
    assert_eq!(p.pressure.last_target, h.standby_pressure);
    assert!(
        (p.pump.pressure - h.standby_pressure).abs() < 1e3,
        "{}",
        p.pump.pressure
    );
    let (leg, hip) = (1, 0);
    let c = p.robot.cylinders;
    let thigh_load = |p: &Plant| {
        (0..LEGS)
            .map(|l| p.cyl[l][1].force(&c[1]).abs() / c[1].area_a)
            .fold(f64::INFINITY, f64::min)
    };
    let towards = p.cyl[leg][hip].force(&c[hip]).signum();
    valves.legs[leg][hip] = (0.3 * towards) as f32;
    p.apply(&valves);
    run(&mut p, 30);
    let open = p.cyl[leg][hip];
    assert!(open.spool.abs() > h.load_sensing_deadband, "{}", open.spool);
    let hip_load = open.load_pressure(&c[hip], h.load_sensing_deadband);
    assert!(
        hip_load > 0.0 && hip_load < thigh_load(&p),
        "{hip_load} {}",
        thigh_load(&p)
    );
    let want = Pump::target(&h, hip_load);
    assert!(
        (p.pressure.last_target - want).abs() < 2e4,
        "{} vs {want}",
        p.pressure.last_target
    );
}

/// The margin moves the pump pressure one to one: the same stand-up (every stance valve open
/// towards its working chamber while the torso rises) with the margin 1 MPa higher runs with
/// the pump 1 MPa higher, and outside transients the pump sits within 0.3 MPa of the sensed
/// load plus the margin at p99.
#[test]
fn the_margin_moves_the_pump_pressure_one_to_one() {
    let rise = |margin: f64| {
        let mut r = robot();
        r.hydraulics.load_sensing_margin = margin;
        let mut p = Plant::new(config(), Cycle::default(), r, flat("hard"), 1);
        let rest = p.robot.size.z / 2.0;
        let mut trace = Vec::new();
        // 0.25 m to 0.55 m over 6 s, after 1 s to get up to 0.25 m
        for i in 0..8000 {
            let t = i as f64 * 1e-3;
            let h = rest + (t - 1.0).clamp(0.0, 6.0) / 6.0 * (0.55 - rest);
            p.apply(&stand_command(&p, h));
            p.step();
            trace.push((p.pump.pressure, p.pressure.last_target));
        }
        (trace, p.pressure.tracking_quantile(0.99))
    };
    let (a, qa) = rise(2.0e6);
    let (b, qb) = rise(3.0e6);
    let mut shift: Vec<f64> = a[2000..7000]
        .iter()
        .zip(&b[2000..7000])
        .map(|(x, y)| y.0 - x.0)
        .collect();
    shift.sort_by(f64::total_cmp);
    let median = shift[shift.len() / 2];
    assert!((median - 1.0e6).abs() < 0.1e6, "median shift {median}");
    for q in [qa, qb] {
        let (p99, n) = q.expect("steady cycles");
        assert!(n > 1000 && p99 <= 0.3e6, "{p99} over {n}");
    }
}

/// The leg structure's spring: standing settled, each foot sits off the rigid leg's tip by
/// the structure's compliance times the force it carries (the ground's, less the foot's
/// weight), a few millimetres down.
#[test]
fn the_feet_deflect_the_legs_by_their_compliance() {
    let p = standing_on_hard_ground();
    let r = p.att.to_rotation_matrix();
    let s = p.robot.structure;
    for l in 0..LEGS {
        let leg = p.robot.legs[l];
        let tip = p.p + r * (leg.fk(&p.q[l]) - p.robot.com);
        let offset = r.transpose() * (p.foot[l].0 - tip);
        let carried =
            r.transpose() * (p.foot_force[l] - Vector3::new(0.0, 0.0, s.foot_mass * GRAVITY));
        let want = s.foot_compliance(&leg, &p.q[l]) * carried;
        assert!(
            (offset - want).norm() < 0.01 * want.norm(),
            "{l}: {offset} vs {want}"
        );
        assert!(want.z > 5e-4 && want.z < 1e-2, "{l}: {want}");
        // three stiffnesses along z: the secant F_z / d_z under the foot's whole force (its
        // inward part bends the leg up too), 1 / C_zz (the foot free across), K_zz (held
        // across, as the friction's stick spring holds it; K = C^-1)
        let c = s.foot_compliance(&leg, &p.q[l]);
        let k = s.foot_stiffness(&leg, &p.q[l]);
        println!(
            "{}: carries {:.0} N ({:.0} N across), deflects {:.2} mm up: secant {:.3e}, \
             1/C_zz {:.3e}, K_zz {:.3e} N/m",
            hexmesh_robot::LEG_NAMES[l],
            carried.z,
            carried.xy().norm(),
            offset.z * 1e3,
            carried.z / offset.z,
            1.0 / c[(2, 2)],
            k[(2, 2)]
        );
    }
}

/// The closed-form square root squares back to its matrix and equals the eigen-decomposition's,
/// on every leg's structure stiffness over its joint ranges (axial and bending stiffness
/// differ by about 1e3), on repeated and zero eigenvalues, and on random SPD matrices.
#[test]
fn spd_sqrt_matches_the_eigen_decomposition() {
    let by_eigen = |c: &Matrix3<f64>| {
        let eig = c.symmetric_eigen();
        let s = eig.eigenvalues.map(|l| l.max(0.0).sqrt());
        eig.eigenvectors * Matrix3::from_diagonal(&s) * eig.eigenvectors.transpose()
    };
    let r = robot();
    let mut cases = Vec::new();
    for (l, leg) in r.legs.iter().enumerate() {
        for i in 0..=10 {
            let f = i as f64 / 10.0;
            let q: [f64; 3] =
                core::array::from_fn(|k| leg.q_min[k] + f * (leg.q_max[k] - leg.q_min[k]));
            let q = if l % 2 == 0 {
                q
            } else {
                [q[0], q[2].min(leg.q_max[1]), q[1].max(leg.q_min[2])]
            };
            cases.push(r.structure.foot_stiffness(leg, &q));
        }
    }
    cases.push(Matrix3::identity() * 4.0e8);
    cases.push(Matrix3::from_diagonal(&Vector3::new(1.0e9, 2.0e7, 2.0e7)));
    cases.push(Matrix3::zeros());
    let v = Vector3::new(1.0, 2.0, -0.5);
    cases.push(v * v.transpose() * 1e8);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..200 {
        let m = Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
        cases.push(m * m.transpose() * 1e8);
    }
    for c in &cases {
        let u = spd_sqrt(c);
        let scale = c.abs().max().max(1.0);
        let back = (u * u - c).abs().max() / scale;
        assert!(back < 1e-9, "U^2 - C off by {back} of {c}");
        let diff = (u - by_eigen(c)).abs().max() / scale.sqrt();
        assert!(
            diff < 1e-6,
            "U off the eigen-decomposition's by {diff} for {c}"
        );
    }
}

/// The shipped launch files' sub-step resolves the plant's stiffest modes with margin for
/// semi-implicit Euler (an undamped oscillator is stable below omega dt = 2, a decay below
/// lambda dt = 2): the foot mass between the structure's spring and hard ground over every
/// leg's joint ranges, and a chamber at its dead volume through a fully open valve's linear
/// orifice core. docs/results/2026-12-24-plant-step.md has the convergence runs.
#[test]
fn the_shipped_sub_step_resolves_the_stiffest_modes() {
    let r = robot();
    let m_f = r.structure.foot_mass;
    let k_ground = Terrain::default().materials.hard.stiffness;
    let mut omega = 0f64;
    let n = 8;
    for leg in &r.legs {
        for i in 0..=n {
            for j in 0..=n {
                for k in 0..=n {
                    let f = [i, j, k].map(|v| v as f64 / n as f64);
                    let q = core::array::from_fn(|a| {
                        leg.q_min[a] + f[a] * (leg.q_max[a] - leg.q_min[a])
                    });
                    let k_max = r
                        .structure
                        .foot_stiffness(leg, &q)
                        .symmetric_eigen()
                        .eigenvalues
                        .max();
                    omega = omega.max(((k_max + k_ground) / m_f).sqrt());
                }
            }
        }
    }
    let h = r.hydraulics;
    let v_min = r
        .cylinders
        .iter()
        .flat_map(|c| c.dead_volume)
        .fold(f64::INFINITY, f64::min);
    let lambda =
        h.bulk_modulus / v_min * h.valve_coefficient() / hydraulics::ORIFICE_LINEAR_PA.sqrt();
    for file in ["launch.toml", "launch-can.toml", "launch-single-leg.toml"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(file);
        let launch = hexmesh_config::Launch::load_with(&path, &[]).unwrap();
        let plant = launch.file.plant.expect("a plant section");
        let dt = launch.file.mesh.cycle().s() / plant.substeps as f64;
        println!(
            "{file}: dt {:.0} us, stiffest foot mode {:.0} Hz (omega dt {:.2}), chamber lambda dt {:.2}",
            dt * 1e6,
            omega / std::f64::consts::TAU,
            omega * dt,
            lambda * dt
        );
        assert!(omega * dt <= 1.0, "{file}: omega dt {}", omega * dt);
        assert!(lambda * dt <= 1.0, "{file}: lambda dt {}", lambda * dt);
    }
}

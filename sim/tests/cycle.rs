//! The one-process cycle: no allocation once warmed up, and the mesh's pipeline (each leg
//! steps on the setpoint planned PLAN_LEAD cycles before, the planner on the estimate of the
//! cycle before).

use hexmesh_config::Launch;
use hexmesh_sim::{Sim, SimOptions};
use ipc_types::topics::at;
use ipc_types::SampleRef;
use ipc_types::PLAN_LEAD;
use std::path::PathBuf;

#[global_allocator]
static A: alloc_count::Counting = alloc_count::Counting;

fn launch() -> Launch {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    Launch::load(&root.join("launch.toml")).unwrap()
}

fn sim(seconds: f64) -> Sim {
    let opt = SimOptions {
        duration_s: Some(seconds),
        seed: Some(3),
        ..Default::default()
    };
    Sim::new(&launch(), &opt).unwrap()
}

#[test]
fn a_warm_cycle_allocates_nothing() {
    let mut s = sim(12.0);
    let mut samples = 0u64;
    // the stand-up and the first steps of the walk
    for _ in 0..6000 {
        s.step(&mut |_| samples += 1).unwrap();
    }
    let n = alloc_count::count(|| {
        for _ in 0..4000 {
            s.step(&mut |_| samples += 1).unwrap();
        }
    })
    .0;
    assert_eq!(n, 0, "allocations in 4000 cycles of the walk");
    assert!(samples > 10_000 * 16, "{samples} samples");
}

#[test]
fn each_leg_steps_on_the_setpoint_planned_for_its_cycle() {
    let mut s = sim(0.5);
    let mut planned: Vec<(u64, u64)> = Vec::new(); // (planned at state, for cycle)
    let mut used: Vec<(u64, u64)> = Vec::new(); // (command of cycle, setpoint cycle)
    let mut state_seq = 0;
    s.run(&mut |p| match p.sample {
        SampleRef::RobotState(st) => state_seq = st.header.seq,
        SampleRef::LegSetpoint(sp) if p.topic == at::PLAN_LEG[0] => {
            planned.push((state_seq, sp.header.seq))
        }
        SampleRef::LegCommand(c) if p.topic == at::LEG_COMMAND[0] => {
            used.push((c.header.seq, c.setpoint_seq))
        }
        _ => {}
    })
    .unwrap();
    assert_eq!(s.cycle(), 501, "N cycles answer N + 1 state frames");
    assert!(planned.iter().all(|(at, of)| *of == at + PLAN_LEAD));
    for (n, sp) in used.iter().filter(|(n, _)| *n >= PLAN_LEAD) {
        assert_eq!(sp, n, "cycle {n} stepped on the setpoint of {sp}");
    }
}

//! Subscribes to `hexmesh/robot/state` of a running mesh and prints what arrives, in plain
//! iceoryx2: a node, the service, a subscriber, a listener on the state event, a loop.
//!
//! `cargo run --release --example subscribe_state -- [DOMAIN] [SAMPLES]`

use hexmesh_mesh::domain_config;
use iceoryx2::prelude::*;
use ipc_types::{names, RobotState, SampleCount};
use std::time::Duration;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let domain = args.next().unwrap_or_default();
    let samples: u64 = args.next().map_or(Ok(1000), |n| n.parse())?;
    let node = NodeBuilder::new()
        .config(&domain_config(&domain)?)
        .create::<ipc::Service>()?;
    let state = node
        .service_builder(&names::ROBOT_STATE.try_into()?)
        .publish_subscribe::<RobotState>()
        .user_header::<SampleCount>()
        .open()?;
    let subscriber = state.subscriber_builder().create()?;
    let event = node
        .service_builder(&names::EV_STATE.try_into()?)
        .event()
        .open()?;
    let listener = event.listener_builder().create()?;
    let (mut got, mut first, mut last) = (0, None, RobotState::default());
    let mut heard = std::time::Instant::now();
    // a mesh that sends nothing for 5 s has ended
    while got < samples && heard.elapsed() < Duration::from_secs(5) {
        // what the listener holds first: a pending notification does not always wake a wait
        let mut woke = false;
        listener.try_wait(|_| woke = true)?;
        if !woke {
            listener.timed_wait(|_| {}, Duration::from_millis(100))?;
        }
        while let Some(sample) = subscriber.receive()? {
            first.get_or_insert(sample.header.seq);
            last = *sample;
            got += 1;
            heard = std::time::Instant::now();
        }
    }
    println!(
        "{got} states, cycles {}..={}, session {}, torso roll {:.4} pitch {:.4} rad",
        first.unwrap_or(0),
        last.header.seq,
        last.session,
        last.imu.rpy[0],
        last.imu.rpy[1]
    );
    Ok(())
}

//! `hexmesh nodes`: the iceoryx2 nodes of a domain (what `iox2 node list` shows), with pids.

use anyhow::{anyhow, Result};
use hexmesh_mesh::domain_config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

pub fn run(domain: &str) -> Result<i32> {
    for (name, pid, kind) in list(domain)? {
        println!("{name}\t{pid}\t{kind}");
    }
    Ok(0)
}

/// (name, pid, state) of every node of the domain, sorted.
pub fn list(domain: &str) -> Result<Vec<(String, String, &'static str)>> {
    set_log_level(LogLevel::Error);
    let cfg = domain_config(domain)?;
    let mut rows = Vec::new();
    Node::<ipc::Service>::list(&cfg, |state| {
        let (kind, view) = match &state {
            NodeState::Alive(v) => ("alive", v.details().clone()),
            NodeState::Dead(v) => ("dead", v.details().clone()),
            NodeState::Inaccessible(_) => ("inaccessible", None),
            NodeState::Undefined(_) => ("undefined", None),
        };
        let (name, pid) = view
            .map(|d| (d.name().to_string(), d.process_id().value().to_string()))
            .unwrap_or_default();
        rows.push((name, pid, kind));
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow!("listing nodes: {e:?}"))?;
    rows.sort();
    Ok(rows)
}

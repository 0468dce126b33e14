//! `hexmesh nodes`: the iceoryx2 nodes of a domain (what `iox2 node list` shows), with pids;
//! with `--services` its services and the nodes attached to each (what a base station's
//! tunnel mirrored, say).

use anyhow::{anyhow, Result};
use hexmesh_mesh::domain_config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

pub fn run(domain: &str, services: bool) -> Result<i32> {
    if services {
        for (name, pattern, nodes) in list_services(domain)? {
            println!("{name}\t{pattern}\t{nodes}");
        }
        return Ok(0);
    }
    for (name, pid, kind) in list(domain)? {
        println!("{name}\t{pid}\t{kind}");
    }
    Ok(0)
}

/// (name, messaging pattern, nodes attached) of every service of the domain, sorted.
pub fn list_services(domain: &str) -> Result<Vec<(String, String, usize)>> {
    set_log_level(LogLevel::Error);
    let cfg = domain_config(domain)?;
    let mut rows = Vec::new();
    ipc::Service::list(&cfg, |d| {
        let nodes = d.dynamic_details.as_ref().map_or(0, |x| x.nodes.len());
        let pattern = format!("{:?}", d.static_details.messaging_pattern());
        let pattern = pattern.split('(').next().unwrap_or("").to_string();
        rows.push((d.static_details.name().to_string(), pattern, nodes));
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow!("listing services: {e:?}"))?;
    rows.sort();
    Ok(rows)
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

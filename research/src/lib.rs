//! The research tools: `hexmesh bench` (with its step and recorder benches), `hexmesh
//! experiment` (the paper's experiments as predictions), `hexmesh posture-train` and the plots.
//! They run the mesh through the launcher; nothing of the control path depends on them.

pub mod attitude;
pub mod bench;
pub mod drive_force;
pub mod envelope;
pub mod experiment;
pub mod obstacles;
pub mod plot;
pub mod posture_train;
pub mod recbench;
pub mod stepbench;

use hexmesh_launcher::{args, launch, nodes, progress, summary};

//! The launcher and what it reports: `hexmesh launch` (start, watch and stop the mesh from a
//! launch file), `hexmesh nodes`, the run summary read back from every process's statistics,
//! and the command-line number checks and progress line the other commands share.

pub mod args;
pub mod launch;
pub mod nodes;
pub mod progress;
pub mod summary;

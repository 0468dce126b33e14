//! The planner's statistics file.

use crate::{posture, PostureReport};

/// The planner's statistics file (`planner.json`).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunStats {
    pub cycles: u64,
    pub stale_terrain: u64,
    pub obstacle_reports: u64,
    /// Steps begun with no safe heading (all feet kept down).
    pub stopped_steps: u64,
    /// Steps begun with all feet down on a support plane steeper than `max_slope_deg`.
    #[serde(default)]
    pub steep_steps: u64,
    /// The touch-down reaction's counts.
    #[serde(default)]
    pub touchdowns: crate::Touchdowns,
    /// The friction cones' counts.
    #[serde(default)]
    pub cones: crate::ConeStats,
    pub mapped_obstacles: usize,
    /// The energy-optimal posture at the end, its target, and how it was chosen.
    pub posture: Option<PostureStats>,
}

/// A posture in a statistics file: height m, pitch (nose up) and roll deg.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PostureValue {
    pub height_m: f64,
    pub pitch_up_deg: f64,
    pub roll_deg: f64,
}

/// [`PostureReport`] in a statistics file.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PostureStats {
    pub current: Option<PostureValue>,
    pub target: Option<PostureValue>,
    pub net_cycles: u64,
    pub searches: u64,
    pub infeasible: bool,
    pub lift_m: f64,
}

impl From<PostureReport> for PostureStats {
    fn from(r: PostureReport) -> Self {
        let show = |p: Option<posture::Posture>| {
            p.map(|p| PostureValue {
                height_m: p.height,
                pitch_up_deg: -p.pitch.to_degrees(),
                roll_deg: p.roll.to_degrees(),
            })
        };
        PostureStats {
            current: show(r.current),
            target: show(r.target),
            net_cycles: r.net_cycles,
            searches: r.searches,
            infeasible: r.infeasible,
            lift_m: r.lift,
        }
    }
}

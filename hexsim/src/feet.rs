//! How the feet met the ground, from the ground truth and each leg's planned phase: loads
//! carried by feet the plan still swings, feet dragged or slipping on the ground, and support
//! feet at the friction limit (issue 20's measures, `hexmesh review` prints them).

use crate::terrain::Terrain;
use ipc_types::{phase, GroundTruth, LEGS};
use nalgebra::Vector3;

/// A foot carrying more than this is loaded, N.
pub const LOADED_N: f64 = 2000.0;
/// A stance whose foot travelled further than this on the ground was dragged, m.
pub const DRAGGED_M: f64 = 0.02;
/// A foot whose tangential force is this share of mu F_n or more is at the friction limit.
pub const AT_LIMIT: f64 = 0.98;
/// A contact broken for fewer cycles than this is the same stance (20 ms at 1 kHz): a foot
/// resting at the ground's surface flickers on and off without leaving its place.
pub const BREAK_CYCLES: u32 = 20;

#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FootStats {
    /// Foot-cycles observed with a known phase.
    pub foot_cycles: u64,
    /// Foot-cycles in the plan's swing with more than `LOADED_N` on the foot.
    pub swing_loaded: u64,
    /// Foot-cycles of loaded feet in support (transition, support, stand).
    pub support_loaded: u64,
    /// Of those, at the friction limit (`AT_LIMIT` of the ground's limit under the foot, [`Terrain::friction_limit`]).
    pub at_friction_limit: u64,
    /// Contacts (touch-down to lift-off, from the truth; a break of under `BREAK_CYCLES`
    /// does not end one) ended, and the largest horizontal travel of a foot from where it
    /// touched down within one, m.
    pub stances: u64,
    pub max_travel_m: f64,
    /// Stances whose foot travelled more than `DRAGGED_M`.
    pub dragged: u64,
    #[serde(skip)]
    touchdown: [Option<[f64; 2]>; LEGS],
    #[serde(skip)]
    travel: [f64; LEGS],
    /// Cycles since the contact broke, in an open stance.
    #[serde(skip)]
    off: [u32; LEGS],
}

impl FootStats {
    /// One cycle of truth with each leg's phase (`phase::*`, `None` before its first command).
    pub fn observe(&mut self, t: &GroundTruth, phases: &[Option<u32>; LEGS], terrain: &Terrain) {
        for l in 0..LEGS {
            let p = t.foot_pos[l];
            let f = Vector3::new(t.foot_force[l].x, t.foot_force[l].y, t.foot_force[l].z);
            let on = t.contact_mask & (1 << l) != 0;
            if on {
                self.off[l] = 0;
                let at = *self.touchdown[l].get_or_insert([p.x, p.y]);
                let d = ((p.x - at[0]).powi(2) + (p.y - at[1]).powi(2)).sqrt();
                self.travel[l] = self.travel[l].max(d);
            } else if self.touchdown[l].is_some() {
                self.off[l] += 1;
                if self.off[l] >= BREAK_CYCLES {
                    self.touchdown[l] = None;
                    self.end_stance(l);
                }
            }
            let Some(ph) = phases[l] else { continue };
            self.foot_cycles += 1;
            let Some(probe) = terrain.probe(&Vector3::new(p.x, p.y, p.z)) else {
                continue;
            };
            let f_n = f.dot(&probe.normal);
            if f_n <= LOADED_N {
                continue;
            }
            if ph == phase::SWING {
                self.swing_loaded += 1;
            } else if ph != phase::HOLD {
                self.support_loaded += 1;
                let f_t = (f - probe.normal * f_n).norm();
                if f_t >= AT_LIMIT * terrain.friction_limit(probe.material, f_n) {
                    self.at_friction_limit += 1;
                }
            }
        }
    }

    fn end_stance(&mut self, l: usize) {
        self.stances += 1;
        self.max_travel_m = self.max_travel_m.max(self.travel[l]);
        if self.travel[l] > DRAGGED_M {
            self.dragged += 1;
        }
        self.travel[l] = 0.0;
    }

    /// Ends the stances still open (at the end of a run).
    pub fn finish(&mut self) {
        for l in 0..LEGS {
            if self.touchdown[l].take().is_some() {
                self.end_stance(l);
            }
        }
    }

    /// Share of loaded support foot-cycles at the friction limit.
    pub fn at_limit_share(&self) -> f64 {
        if self.support_loaded == 0 {
            0.0
        } else {
            self.at_friction_limit as f64 / self.support_loaded as f64
        }
    }

    pub fn human(&self) -> String {
        format!(
            "{} swing foot-cycles over {:.0} kN, {} of {} loaded support foot-cycles at the friction limit ({:.2} %), {} of {} stances dragged over {:.0} cm (largest {:.1} cm)",
            self.swing_loaded,
            LOADED_N / 1e3,
            self.at_friction_limit,
            self.support_loaded,
            100.0 * self.at_limit_share(),
            self.dragged,
            self.stances,
            DRAGGED_M * 100.0,
            self.max_travel_m * 100.0
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::Vec3;

    const FLAT: &str = "name = \"flat\"\n[ground]\nmaterial = \"hard\"\n";

    fn truth(foot: [f64; 3], force: [f64; 3], on: bool) -> GroundTruth {
        let mut t = GroundTruth::default();
        t.foot_pos[0] = Vec3 {
            x: foot[0],
            y: foot[1],
            z: foot[2],
        };
        t.foot_force[0] = Vec3 {
            x: force[0],
            y: force[1],
            z: force[2],
        };
        t.contact_mask = on as u32;
        t
    }

    /// Worked by hand on flat hard ground (mu 0.6): a loaded swing foot, a support foot below,
    /// at and above the limit, a stance that travels 3 cm, one that stays.
    #[test]
    fn feet_counted_by_hand() {
        let terrain = Terrain::from_str("flat.toml", FLAT).unwrap();
        let mu = terrain.friction(terrain.base);
        let mut s = FootStats::default();
        let (swing, support) = ([Some(phase::SWING); LEGS], [Some(phase::SUPPORT); LEGS]);
        let below = -0.001;
        // swing, 3 kN: one event; 1 kN: none
        s.observe(
            &truth([0.0, 0.0, below], [0.0, 0.0, 3000.0], true),
            &swing,
            &terrain,
        );
        s.observe(
            &truth([0.0, 0.0, below], [0.0, 0.0, 1000.0], true),
            &swing,
            &terrain,
        );
        // support at 0.5 mu, at mu, sliding on 3 cm in all
        let fz = 5000.0;
        for (x, share) in [(0.01, 0.5), (0.02, 1.0), (0.03, 1.0)] {
            s.observe(
                &truth([x, 0.0, below], [share * mu * fz, 0.0, fz], true),
                &support,
                &terrain,
            );
        }
        // lift-off ends the stance, a second one stays put
        for _ in 0..BREAK_CYCLES {
            s.observe(
                &truth([0.03, 0.0, 0.1], [0.0; 3], false),
                &support,
                &terrain,
            );
        }
        s.observe(
            &truth([0.5, 0.0, below], [0.0, 0.0, fz], true),
            &support,
            &terrain,
        );
        s.finish();
        assert_eq!(s.swing_loaded, 1);
        assert_eq!(s.support_loaded, 4);
        assert_eq!(s.at_friction_limit, 2);
        assert_eq!((s.stances, s.dragged), (2, 1));
        assert!((s.max_travel_m - 0.03).abs() < 1e-12, "{}", s.max_travel_m);
        // every foot's cycles: 6 on the ground or in swing, BREAK_CYCLES in the air
        assert_eq!(s.foot_cycles, (6 + BREAK_CYCLES as u64) * LEGS as u64);
    }

    /// A foot resting at the surface that loses contact for a few cycles is one stance; one
    /// off the ground for `BREAK_CYCLES` has ended its stance.
    #[test]
    fn a_flickering_contact_is_one_stance() {
        let terrain = Terrain::from_str("flat.toml", FLAT).unwrap();
        let mut s = FootStats::default();
        let stand = [Some(phase::STAND); LEGS];
        let mut step = |on: bool, n: u32| {
            for _ in 0..n {
                s.observe(
                    &truth([0.0, 0.0, 0.0], [0.0, 0.0, 300.0], on),
                    &stand,
                    &terrain,
                );
            }
        };
        for _ in 0..10 {
            step(true, 3);
            step(false, BREAK_CYCLES - 1);
        }
        step(true, 1);
        step(false, BREAK_CYCLES);
        step(true, 1);
        s.finish();
        assert_eq!(s.stances, 2);
    }
}

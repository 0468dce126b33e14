//! The hexapod's model, shared by the estimator, planner, leg workers and the plant: torso
//! mass and inertia, leg mounts on an ellipse, link lengths and leg kinematics (paper eq. 1).
//!
//! One robot file (`robot.toml`) holds every figure, each with its source.
// `!(x > 0.0)` on purpose: a NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod declared;
pub mod geometry;
pub mod hydraulics;
pub mod kinematics;
pub mod structure;
pub mod tomlfile;
pub mod urdf;

pub use hydraulics::{CylinderModel, HydraulicsModel};
pub use kinematics::{IkError, Leg};
pub use structure::StructureModel;
pub use tomlfile::ConfigError;

use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;
use std::path::Path;

/// Number of legs; leg `i` is 0 LF, 1 LM, 2 LR, 3 RF, 4 RM, 5 RR ([`LEG_NAMES`]).
pub const LEGS: usize = 6;
/// The control cycle's default: 1 ms (1 kHz), the paper's robot and `[mesh] cycle_us`'s default.
pub const DEFAULT_CYCLE_US: u32 = 1000;

/// The control cycle: the robot protocol, the mesh and every controller step once per cycle
/// (`[mesh] cycle_us`, 1 ms by default). Its length divides 10 ms, so every rate the mesh
/// derives from it (the 3D view's 50 Hz, vision's 10 Hz, 1 s counters) is whole cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cycle {
    ns: u64,
}

impl Default for Cycle {
    fn default() -> Self {
        Cycle {
            ns: DEFAULT_CYCLE_US as u64 * 1000,
        }
    }
}

impl Cycle {
    /// Shortest cycle, us (10 kHz).
    pub const MIN_US: u32 = 100;
    /// Longest cycle, us (100 Hz).
    pub const MAX_US: u32 = 10_000;

    /// A cycle of `us` microseconds: within [MIN_US, MAX_US] and dividing 10 ms.
    pub fn from_us(us: u32) -> Result<Cycle, String> {
        if !(Self::MIN_US..=Self::MAX_US).contains(&us) || 10_000 % us != 0 {
            return Err(format!(
                "{us} us is not a cycle: it must divide 10000 us, from {} to {} us (10 kHz to 100 Hz; 1000 is 1 kHz, 500 is 2 kHz, 250 is 4 kHz)",
                Self::MIN_US,
                Self::MAX_US
            ));
        }
        Ok(Cycle {
            ns: us as u64 * 1000,
        })
    }

    pub fn ns(self) -> u64 {
        self.ns
    }

    pub fn us(self) -> u32 {
        (self.ns / 1000) as u32
    }

    /// The cycle in s (dt of every discretisation; correctly rounded: 1 ms is `1e-3` exactly).
    pub fn s(self) -> f64 {
        self.ns as f64 / 1e9
    }

    /// Cycles per s (multiplying by it is exact where dividing by [`Cycle::s`] is not).
    pub fn hz(self) -> f64 {
        (1_000_000_000 / self.ns) as f64
    }

    /// Robot time of cycle `seq`, ns.
    pub fn time_ns(self, seq: u64) -> u64 {
        seq * self.ns
    }

    /// Robot time of cycle `seq`, s.
    pub fn time_s(self, seq: u64) -> f64 {
        seq as f64 / self.hz()
    }

    /// The whole number of cycles nearest to `t` s.
    pub fn cycles(self, t: f64) -> u64 {
        (t * self.hz()).round() as u64
    }
}

pub const GRAVITY: f64 = 9.81;

/// The fastest foot mode on the leg structure the plant integrates, Hz: at the shipped 0.2 ms
/// physics step (5 sub-steps at 1 kHz), omega dt = 0.63 (semi-implicit Euler is stable below 2).
pub const MAX_FOOT_MODE_HZ: f64 = 500.0;

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BodyFile {
    /// Total mass, kg (paper: 3.55 t).
    #[schemars(range(max = 1e5), extend("exclusiveMinimum" = 0, "x-unit" = "kg"))]
    pub mass: f64,
    /// Principal moments of inertia about the torso axes, kg m^2.
    #[schemars(extend("items" = {"type": "number", "exclusiveMinimum": 0.0, "maximum": 10000000.0, "x-unit": "kg m^2"}))]
    pub inertia: [f64; 3],
    /// Torso box length (x), width (y), height (z), m.
    #[schemars(extend("items" = {"type": "number", "exclusiveMinimum": 0.0, "maximum": 20.0, "x-unit": "m"}))]
    pub size: [f64; 3],
    /// Centre of mass in the torso frame, m.
    #[schemars(extend("items" = {"type": "number", "minimum": -10.0, "maximum": 10.0, "x-unit": "m"}))]
    pub com: [f64; 3],
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LinksFile {
    /// Hip, thigh and shin lengths l1, l2, l3 (paper Table 1), m.
    #[schemars(range(max = 10), extend("exclusiveMinimum" = 0, "x-unit" = "m"))]
    pub l1: f64,
    #[schemars(range(max = 10), extend("exclusiveMinimum" = 0, "x-unit" = "m"))]
    pub l2: f64,
    #[schemars(range(max = 10), extend("exclusiveMinimum" = 0, "x-unit" = "m"))]
    pub l3: f64,
    /// Joint limits, rad.
    #[schemars(extend("items" = {"type": "number", "minimum": -std::f64::consts::TAU, "maximum": std::f64::consts::TAU, "x-unit": "rad"}))]
    pub q_min: [f64; 3],
    #[schemars(extend("items" = {"type": "number", "minimum": -std::f64::consts::TAU, "maximum": std::f64::consts::TAU, "x-unit": "rad"}))]
    pub q_max: [f64; 3],
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MountFile {
    pub name: String,
    /// Mount position (l_j0, b_j0, z_j0) in the torso frame, m.
    #[schemars(extend("items" = {"type": "number", "minimum": -10.0, "maximum": 10.0, "x-unit": "m"}))]
    pub pos: [f64; 3],
    /// Direction the leg points at theta1 = 0, degrees about z.
    #[schemars(range(min = -360, max = 360), extend("x-unit" = "deg"))]
    pub yaw_deg: f64,
    /// Nominal standing foot position in the torso frame at the design height (x, y), m.
    #[schemars(extend("items" = {"type": "number", "minimum": -10.0, "maximum": 10.0, "x-unit": "m"}))]
    pub stance: [f64; 2],
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RobotFile {
    pub body: BodyFile,
    pub links: LinksFile,
    pub mount: Vec<MountFile>,
    pub hydraulics: HydraulicsModel,
    pub structure: StructureModel,
    /// The three joints' cylinders, hip, thigh, knee (the same on every leg).
    pub(crate) cylinder: Vec<hydraulics::CylinderFile>,
}

/// The validated robot model.
#[derive(Debug, Clone)]
pub struct RobotModel {
    pub mass: f64,
    pub inertia: Matrix3<f64>,
    pub size: Vector3<f64>,
    pub com: Vector3<f64>,
    pub legs: [Leg; LEGS],
    /// Nominal standing foot (x, y) per leg, torso frame.
    pub stance: [[f64; 2]; LEGS],
    pub hydraulics: HydraulicsModel,
    /// The links' elasticity and the foot's mass.
    pub structure: StructureModel,
    /// Cylinder of joint k (hip, thigh, knee), the same on every leg.
    pub cylinders: [CylinderModel; 3],
}

/// Joint names of the robot file's `[[cylinder]]` tables, in order.
pub const JOINT_NAMES: [&str; 3] = ["hip", "thigh", "knee"];

/// Leg order of every array in the project (and of the robot file's `[[mount]]` tables).
pub const LEG_NAMES: [&str; LEGS] = ["LF", "LM", "LR", "RF", "RM", "RR"];

impl RobotModel {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let (file, text) = tomlfile::load::<RobotFile>(path)?;
        Self::from_file(&path.display().to_string(), &text, file)
    }

    pub fn from_str(name: &str, text: &str) -> Result<Self, ConfigError> {
        let file = tomlfile::parse::<RobotFile>(name, text)?;
        Self::from_file(name, text, file)
    }

    fn from_file(name: &str, text: &str, f: RobotFile) -> Result<Self, ConfigError> {
        let bad = |key: &str, msg: &str| ConfigError::key(name, text, key, msg);
        declared::check(name, text, &f, schema())?;
        check_links(&f.links, &bad)?;
        check_mounts(&f, &bad)?;
        let cylinders = cylinders(&f, name, text, &bad)?;
        check_hydraulics(&f.hydraulics, &bad)?;
        check_structure(&f, &bad)?;
        let l = &f.links;
        let legs = core::array::from_fn(|i| {
            let m = &f.mount[i];
            Leg {
                mount: Vector3::from(m.pos),
                yaw: m.yaw_deg.to_radians(),
                l1: l.l1,
                l2: l.l2,
                l3: l.l3,
                q_min: l.q_min,
                q_max: l.q_max,
            }
        });
        check_whole_structure(&legs[0], &f, &bad)?;
        Ok(RobotModel {
            mass: f.body.mass,
            inertia: Matrix3::from_diagonal(&Vector3::from(f.body.inertia)),
            size: Vector3::from(f.body.size),
            com: Vector3::from(f.body.com),
            legs,
            stance: core::array::from_fn(|i| f.mount[i].stance),
            hydraulics: f.hydraulics,
            structure: f.structure,
            cylinders,
        })
    }

    /// Weight m g, N.
    pub fn weight(&self) -> f64 {
        self.mass * GRAVITY
    }
}

/// The robot file's JSON Schema, made once: its ranges ([`declared`]) and its keys.
pub fn schema() -> &'static serde_json::Value {
    static SCHEMA: std::sync::OnceLock<serde_json::Value> = std::sync::OnceLock::new();
    SCHEMA.get_or_init(declared::schema_of::<RobotFile>)
}

/// The repository's robot file, for tests.
pub const DEFAULT_ROBOT_TOML: &str = include_str!("../../robot.toml");

/// Each joint's limits in order.
fn check_links(l: &LinksFile, bad: &dyn Fn(&str, &str) -> ConfigError) -> Result<(), ConfigError> {
    if (0..3).any(|i| !(l.q_min[i] < l.q_max[i])) {
        return Err(bad("links.q_min", "each q_min must be below q_max"));
    }
    Ok(())
}

/// Six mounts, in order.
fn check_mounts(f: &RobotFile, bad: &dyn Fn(&str, &str) -> ConfigError) -> Result<(), ConfigError> {
    if f.mount.len() != LEGS {
        return Err(bad("mount", "exactly six [[mount]] tables are required"));
    }
    for (m, want) in f.mount.iter().zip(LEG_NAMES) {
        if m.name != want {
            let msg = format!(
                "mount `{}` out of order: the six mounts are {LEG_NAMES:?} in this order",
                m.name
            );
            return Err(bad("mount.name", &msg));
        }
    }
    Ok(())
}

/// The three cylinders (hip, thigh, knee), in order, each on its joint's range.
fn cylinders(
    f: &RobotFile,
    name: &str,
    text: &str,
    bad: &dyn Fn(&str, &str) -> ConfigError,
) -> Result<[CylinderModel; 3], ConfigError> {
    let l = &f.links;
    if f.cylinder.len() != 3 {
        return Err(bad(
            "cylinder",
            "exactly three [[cylinder]] tables (hip, thigh, knee)",
        ));
    }
    let mut cylinders = [CylinderModel::new(1.0, 1.0, 1.0, [1.0; 2]); 3];
    for (k, c) in f.cylinder.iter().enumerate() {
        if c.name != JOINT_NAMES[k] {
            let msg = format!("cylinder `{}` out of order: {JOINT_NAMES:?}", c.name);
            return Err(bad("cylinder.name", &msg));
        }
        cylinders[k] = hydraulics::cylinder(c, l.q_min[k], l.q_max[k]).map_err(|m| {
            let (key, msg) = m.split_once(": ").unwrap_or(("cylinder", &m));
            ConfigError::key_in(name, text, "cylinder", k, &format!("cylinder.{key}"), msg)
        })?;
    }
    Ok(cylinders)
}

/// The pump's standby pressure between the tank's and the largest.
fn check_hydraulics(
    h: &HydraulicsModel,
    bad: &dyn Fn(&str, &str) -> ConfigError,
) -> Result<(), ConfigError> {
    if !(h.standby_pressure > h.tank_pressure && h.standby_pressure <= h.supply_max) {
        return Err(bad(
            "hydraulics.standby_pressure",
            "must lie between tank pressure and supply_max",
        ));
    }
    Ok(())
}

/// Six feet lighter than the robot.
fn check_structure(
    f: &RobotFile,
    bad: &dyn Fn(&str, &str) -> ConfigError,
) -> Result<(), ConfigError> {
    let st = &f.structure;
    if !(6.0 * st.foot_mass < f.body.mass) {
        return Err(bad(
            "structure.foot_mass",
            "six feet must weigh less than the whole robot (body.mass)",
        ));
    }
    Ok(())
}

/// The structure as a whole: a leg that bends more than 5 cm under a sixth of the weight is
/// no walking machine, and a foot mode above MAX_FOOT_MODE_HZ is faster than the plant's
/// sub-steps integrate (checked at mid-range and the range's corners).
fn check_whole_structure(
    leg: &Leg,
    f: &RobotFile,
    bad: &dyn Fn(&str, &str) -> ConfigError,
) -> Result<(), ConfigError> {
    let (l, st) = (&f.links, &f.structure);
    let mid: [f64; 3] = core::array::from_fn(|k| 0.5 * (l.q_min[k] + l.q_max[k]));
    let sag = st.foot_compliance(leg, &mid)[(2, 2)] * f.body.mass * GRAVITY / 6.0;
    if !(sag <= 0.05) {
        return Err(bad(
            "structure",
            &format!(
                "the legs would bend {sag:.3e} m under a sixth of the weight (at most 0.05 m): \
                 check youngs_modulus, shear_modulus, area, second_moment, torsion_constant"
            ),
        ));
    }
    let corners = (0..8).map(|c| {
        core::array::from_fn(|k| {
            if c >> k & 1 == 0 {
                l.q_min[k]
            } else {
                l.q_max[k]
            }
        })
    });
    let mode_hz = corners
        .chain([mid])
        .map(|q: [f64; 3]| {
            let k_max = st.foot_stiffness(leg, &q).symmetric_eigenvalues().max();
            (k_max / st.foot_mass).sqrt() / std::f64::consts::TAU
        })
        .fold(0.0, f64::max);
    if !(mode_hz <= MAX_FOOT_MODE_HZ) {
        return Err(bad(
            "structure.foot_mass",
            &format!(
                "the foot on the leg structure would ring at {mode_hz:.0} Hz (at most \
                 {MAX_FOOT_MODE_HZ} Hz): a lighter foot or stiffer links than the plant integrates"
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cycle_divides_10_ms_and_its_dt_is_exact() {
        for (us, hz) in [
            (1000, 1000.0),
            (500, 2000.0),
            (250, 4000.0),
            (10_000, 100.0),
        ] {
            let c = Cycle::from_us(us).unwrap();
            assert_eq!((c.hz(), c.ns()), (hz, us as u64 * 1000));
            assert_eq!(c.s(), 1.0 / hz);
            assert_eq!(c.cycles(1.0), hz as u64);
            assert_eq!(c.time_ns(c.cycles(0.02)) % 20_000_000, 0);
        }
        assert_eq!(Cycle::default().s(), 1e-3);
        for us in [0, 99, 300, 3000, 20_000] {
            assert!(Cycle::from_us(us).is_err(), "{us}");
        }
    }

    /// Each range declared on the robot file's fields is enforced: a value just outside it
    /// is refused naming its key and the range.
    #[test]
    fn every_declared_range_is_enforced_by_the_loader() {
        let load = |text: &str| {
            RobotModel::from_str("robot.toml", text)
                .map(|_| ())
                .map_err(|e| e.to_string())
        };
        let (n, wrong) = declared::unenforced(schema(), DEFAULT_ROBOT_TOML, load);
        assert!(n > 35, "{n} leaves");
        assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    }

    /// docs/configuration.md's robot file table: every key exists, its range and unit are
    /// the declared ones, and every declared range has a row.
    #[test]
    fn docs_configuration_matches_the_robot_files_declared_ranges() {
        let page = include_str!("../../docs/configuration.md");
        let rows = declared::doc::rows(page, "## The robot file");
        assert!(rows.len() > 40, "{} rows found", rows.len());
        let wrong = declared::doc::problems(&rows, schema());
        assert!(
            wrong.is_empty(),
            "docs/configuration.md against the robot file:\n{}",
            wrong.join("\n")
        );
    }

    #[test]
    fn shipped_robot_file_loads() {
        let r = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        assert_eq!(r.mass, 3550.0);
        // known answer 6: raising 3550 kg by 0.1 m takes 3.483 kJ
        assert!((r.weight() * 0.1 - 3482.55).abs() < 0.01);
    }

    /// Links too soft to carry the robot, or a foot too light for the plant's sub-steps, are
    /// refused at load, naming the key.
    #[test]
    fn a_structure_too_soft_or_too_fast_is_refused() {
        for (from, to, says) in [
            (
                "youngs_modulus = 207.0e9",
                "youngs_modulus = 1e-308",
                "would bend",
            ),
            (
                "area = [4.03e-3, 4.03e-3, 4.03e-3]",
                "area = [1e-300, 1e-300, 1e-300]",
                "would bend",
            ),
            ("foot_mass = 20.8", "foot_mass = 1e-6", "would ring at"),
        ] {
            assert!(DEFAULT_ROBOT_TOML.contains(from), "{from}");
            let text = DEFAULT_ROBOT_TOML.replacen(from, to, 1);
            let e = RobotModel::from_str("robot.toml", &text)
                .unwrap_err()
                .to_string();
            assert!(e.contains(says) && e.contains("structure"), "{to}: {e}");
        }
    }

    #[test]
    fn mounts_must_follow_the_leg_order() {
        let text = DEFAULT_ROBOT_TOML.replacen("name = \"LM\"", "name = \"XX\"", 1);
        let e = RobotModel::from_str("robot.toml", &text)
            .unwrap_err()
            .to_string();
        assert!(e.contains("mount `XX` out of order"), "{e}");
    }

    #[test]
    fn cylinder_geometry_outside_the_joint_range_is_refused_at_its_line() {
        let text = DEFAULT_ROBOT_TOML.replace("phi0_deg = -24.6", "phi0_deg = 80.0");
        let e = RobotModel::from_str("robot.toml", &text)
            .unwrap_err()
            .to_string();
        let line = DEFAULT_ROBOT_TOML
            .lines()
            .position(|l| l.starts_with("phi0_deg = -24.6"))
            .unwrap()
            + 1;
        assert!(
            e.contains(&format!("robot.toml:{line}:")) && e.contains("cylinder.phi0_deg"),
            "{e}"
        );
    }

    #[test]
    fn bad_value_names_the_key() {
        let text = DEFAULT_ROBOT_TOML.replace("mass = 3550.0", "mass = -1.0");
        let e = RobotModel::from_str("robot.toml", &text)
            .unwrap_err()
            .to_string();
        assert!(e.contains("body.mass") && e.contains("robot.toml:"), "{e}");
    }
}

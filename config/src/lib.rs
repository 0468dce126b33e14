//! The launch file (`launch.toml`): the mesh's settings, one section per service, and the
//! processes to start. Parsed and validated in one go so that a bad file is refused before
//! anything starts; every service reads its own section from the same file.
//!
//! Each section lives in its own module with its `validate` beside its struct; this file keeps
//! the file as a whole and the rules that join sections.

mod can;
#[cfg(test)]
mod doc_tables;
mod estimator;
mod leg_ctrl;
mod mesh;
pub mod overrides;
mod planner;
mod plant;
mod process;
mod ranges;
mod sensor_io;
mod tunnel;

pub use can::*;
pub use estimator::*;
pub use leg_ctrl::*;
pub use mesh::*;
pub use planner::*;
pub use plant::*;
pub use process::*;
pub use sensor_io::*;
pub use tunnel::*;

use hexmesh_robot::tomlfile::{self, ConfigError};
use serde::Deserialize;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// Where a section's check reports: the file's name and text; keys by table path.
pub(crate) struct Check<'a> {
    pub(crate) file: &'a str,
    pub(crate) text: &'a str,
}

impl Check<'_> {
    pub(crate) fn key(&self, key: &str, msg: impl Into<String>) -> ConfigError {
        ConfigError::key(self.file, self.text, key, msg)
    }

    pub(crate) fn key_in(&self, array: &str, index: usize, key: &str, msg: &str) -> ConfigError {
        ConfigError::key_in(self.file, self.text, array, index, key, msg)
    }

    pub(crate) fn at(&self, span: std::ops::Range<usize>, key: &str, msg: &str) -> ConfigError {
        ConfigError::at(self.file, self.text, span.start, key, msg)
    }
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    pub mesh: MeshSection,
    pub services: ServicesSection,
    pub plant: Option<PlantConfig>,
    pub sensor_io: SensorIoConfig,
    pub leg_ctrl: LegCtrlConfig,
    pub estimator: EstimatorConfig,
    pub planner: PlannerConfig,
    #[serde(default)]
    pub process: Vec<ProcessConfig>,
    /// The robot's CAN buses, if some of its devices are on CAN.
    pub can: Option<CanConfig>,
    /// What the Zenoh tunnel offers to other hosts (`hexmesh-tunnel`).
    pub tunnel: Option<TunnelConfig>,
}

impl LaunchFile {
    /// The launch file's JSON Schema (draft 2020-12), generated from these types: every
    /// section, key, type, default and doc comment (editors complete and check with it).
    pub fn json_schema() -> serde_json::Value {
        serde_json::to_value(schemars::schema_for!(LaunchFile)).unwrap_or_default()
    }
}

/// `*` matches any run of characters, everything else itself.
pub fn glob_match(glob: &str, s: &str) -> bool {
    match glob.split_once('*') {
        None => glob == s,
        Some((head, rest)) => {
            let Some(tail) = s.strip_prefix(head) else {
                return false;
            };
            (0..=tail.len())
                .filter(|i| tail.is_char_boundary(*i))
                .any(|i| glob_match(rest, &tail[i..]))
        }
    }
}

/// A parsed and validated launch file with the paths it refers to.
#[derive(Debug, Clone)]
pub struct Launch {
    pub file: LaunchFile,
    pub path: PathBuf,
    pub text: String,
    pub robot_path: PathBuf,
    /// The plant's terrain file, if the launch file has a plant.
    pub terrain_path: Option<PathBuf>,
    /// The CAN DBC file, if the launch file has a `[can]` section.
    pub dbc_path: Option<PathBuf>,
    /// The posture network's weights file, if `[planner.posture]` names one.
    pub posture_net_path: Option<PathBuf>,
}

/// Longest time a lockstep publisher waits for a full subscriber before it discards, ms.
pub const LOCKSTEP_BACKPRESSURE_MAX_MS: u64 = 2000;

impl Launch {
    /// Clock, seed and iceoryx2 domain: the command line's where given, else the file's.
    pub fn resolve(
        &self,
        clock: Option<ClockMode>,
        seed: Option<u64>,
        domain: Option<&str>,
    ) -> (ClockMode, u64, String) {
        let m = &self.file.mesh;
        (
            clock.unwrap_or(m.clock),
            seed.unwrap_or(m.seed),
            domain.unwrap_or(&m.domain).to_string(),
        )
    }

    /// Loads and checks a launch file, with the overrides of `HEXMESH_SET` (the launcher's
    /// `--set`) applied.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let sets = overrides::from_env().map_err(|message| ConfigError::Invalid {
            file: path.display().to_string(),
            line: 0,
            key: overrides::ENV.into(),
            message,
        })?;
        Self::load_with(path, &sets)
    }

    /// Loads and checks a launch file with `sets` applied one by one; an override that makes
    /// the file invalid is named in the error, which is located in the edited text.
    pub fn load_with(path: &Path, sets: &[overrides::Set]) -> Result<Self, ConfigError> {
        let mut text = tomlfile::read(path)?;
        let mut name = path.display().to_string();
        for (i, set) in sets.iter().enumerate() {
            let bad = |message: String| ConfigError::Invalid {
                file: path.display().to_string(),
                line: 0,
                key: set.key.clone(),
                message: format!("--set {set}: {message}"),
            };
            text = overrides::apply(&text, set).map_err(bad)?;
            name = format!("{} (with --set {set})", path.display());
            // each override checked as it comes, so the one that breaks the file is named
            if i + 1 < sets.len() {
                Self::from_text(path, &name, text.clone())?;
            }
        }
        Self::from_text(path, &name, text)
    }

    fn from_text(path: &Path, name: &str, text: String) -> Result<Self, ConfigError> {
        let (file, text) = tomlfile::load_text::<LaunchFile>(name, text)?;
        let name = name.to_string();
        let dir = path.parent().unwrap_or(Path::new("."));
        let launch = Launch {
            robot_path: dir.join(&file.mesh.robot),
            terrain_path: file.plant.as_ref().map(|p| dir.join(&p.terrain)),
            dbc_path: file.can.as_ref().map(|c| dir.join(&c.dbc)),
            posture_net_path: file
                .planner
                .posture
                .as_ref()
                .and_then(|p| p.net.as_ref())
                .map(|n| dir.join(n)),
            file,
            path: path.to_path_buf(),
            text,
        };
        launch.validate(&name)?;
        let mut launch = launch;
        // the launcher's choice of the simulated robot's ports for this run (its configured
        // ones were taken by another mesh): `plant,sensor_io`
        if let Ok(v) = std::env::var("HEXMESH_SIM_PORTS") {
            let ports: Vec<u16> = v.split(',').filter_map(|p| p.parse().ok()).collect();
            if let [plant, io] = ports[..] {
                launch.set_sim_ports(plant, io);
            }
        }
        Ok(launch)
    }

    /// The simulated robot's link on other ports: the plant binds `plant` and sends to
    /// `io`, sensor-io binds `io` and takes frames from `plant`. Only for the usual pairing
    /// (plant.host is sensor_io.bind, sensor_io.robot is plant.bind); false otherwise.
    pub fn set_sim_ports(&mut self, plant: u16, io: u16) -> bool {
        let f = &mut self.file;
        let Some(p) = &mut f.plant else {
            return false;
        };
        if p.host != f.sensor_io.bind || f.sensor_io.robot != p.bind {
            return false;
        }
        let with = |a: &str, port: u16| match a.parse::<std::net::SocketAddr>() {
            Ok(mut s) => {
                s.set_port(port);
                s.to_string()
            }
            Err(_) => a.to_string(),
        };
        p.bind = with(&p.bind, plant);
        p.host = with(&p.host, io);
        f.sensor_io.bind = p.host.clone();
        f.sensor_io.robot = p.bind.clone();
        true
    }
    fn validate(&self, name: &str) -> Result<(), ConfigError> {
        let f = &self.file;
        let c = Check {
            file: name,
            text: &self.text,
        };
        ranges::check(f, &c)?;
        f.mesh.validate(&c)?;
        if let Some(p) = &f.plant {
            p.validate(&c)?;
        }
        f.sensor_io.validate(&c)?;
        f.leg_ctrl.validate(&c)?;
        f.estimator.validate(&c)?;
        f.planner.validate(&c)?;
        if let Some(can) = &f.can {
            can.validate(&c)?;
        }
        if let Some(t) = &f.tunnel {
            t.validate(&c)?;
        }
        let cycle = f.mesh.cycle();
        if f.sensor_io.deadline_us >= cycle.us() as u64 {
            return Err(c.key(
                "sensor_io.deadline_us",
                format!(
                    "must be shorter than the cycle (mesh.cycle_us = {}): the commands go out before the next state frame",
                    cycle.us()
                ),
            ));
        }
        let mut seen = HashSet::new();
        for (i, p) in f.process.iter().enumerate() {
            p.validate(i, &c)?;
            if p.pin_instances && p.cpus.is_empty() && f.mesh.cpus.is_empty() {
                return Err(c.key_in(
                    "process",
                    i,
                    "process.pin_instances",
                    "needs a CPU list: the process's `cpus` or the mesh's",
                ));
            }
            if !seen.insert(p.name.get_ref().clone()) {
                return Err(c.at(
                    p.name.span(),
                    "process.name",
                    &format!("duplicate process name `{}`", p.name.get_ref()),
                ));
            }
        }
        // lockstep waits nest: each consumer must wait longer than the producer it waits for
        let waits = [
            (
                "planner.lockstep_input_timeout_ms",
                f.planner.lockstep_input_timeout_ms,
            ),
            (
                "leg_ctrl.lockstep_plan_timeout_ms",
                f.leg_ctrl.lockstep_plan_timeout_ms,
            ),
            (
                "sensor_io.lockstep_deadline_ms",
                f.sensor_io.lockstep_deadline_ms,
            ),
        ];
        for w in waits.windows(2) {
            if w[1].1 <= w[0].1 {
                return Err(c.key(
                    w[1].0,
                    format!("must be longer than {} ({} ms)", w[0].0, w[0].1),
                ));
            }
        }
        if let Some(p) = &f.plant {
            if p.lockstep_timeout_ms
                <= f.sensor_io.lockstep_deadline_ms + LOCKSTEP_BACKPRESSURE_MAX_MS
            {
                return Err(c.key(
                    "plant.lockstep_timeout_ms",
                    format!(
                        "must exceed sensor_io.lockstep_deadline_ms plus the {LOCKSTEP_BACKPRESSURE_MAX_MS} ms a \
                         publisher may wait for a full subscriber"
                    ),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hexmesh-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // one file per call: the tests run in parallel threads
        static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let p = dir.join(format!("launch-{n}.toml"));
        std::fs::write(&p, text).unwrap();
        p
    }

    const SHIPPED: &str = include_str!("../../launch.toml");

    #[test]
    fn shipped_launch_file_is_valid() {
        let l = Launch::load(&write(SHIPPED)).unwrap();
        assert_eq!(l.file.mesh.clock, ClockMode::Realtime);
        assert!(l.file.process.iter().any(|p| *p.instances.get_ref() == 6));
    }

    /// The cycle is one setting; one that does not divide 10 ms, or a deadline that
    /// does not end inside the cycle, is refused.
    #[test]
    fn the_cycle_is_one_setting_and_is_checked() {
        let at = |us: &str, deadline: &str| {
            SHIPPED
                .replacen("cycle_us = 1000 ", &format!("cycle_us = {us} "), 1)
                .replacen("deadline_us = 800", &format!("deadline_us = {deadline}"), 1)
        };
        let l = Launch::load(&write(&at("500", "400"))).unwrap();
        let f = &l.file;
        // one setting, handed to each library's new() (no section holds a copy)
        assert_eq!(f.mesh.cycle().s(), 5e-4);
        for us in ["300", "0", "20000", "-1"] {
            let e = Launch::load(&write(&at(us, "100")))
                .unwrap_err()
                .to_string();
            assert!(e.contains("cycle_us"), "{us}: {e}");
        }
        let e = Launch::load(&write(&at("500", "500")))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sensor_io.deadline_us") && e.contains("500"),
            "{e}"
        );
        // without the key: 1 kHz
        let l = Launch::load(&write(&SHIPPED.replacen("cycle_us = 1000 ", "# ", 1))).unwrap();
        assert_eq!(l.file.mesh.cycle().s(), 1e-3);
    }

    #[test]
    fn zeta_outside_eq_37_is_refused() {
        let with = |method: &str, zeta: &str| {
            SHIPPED.replace("method = \"ic\"", method).replacen(
                "zeta = 0.01 ",
                &format!("zeta = {zeta} "),
                1,
            )
        };
        // af with b_d 3e4 and Delta b down to -5000: bound 0.001 x 25000 / (100 + 25) = 0.2
        Launch::load(&write(&with("method = \"af\"", "0.19"))).unwrap();
        let text = with("methods = { RR = \"ad\" }", "0.3");
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(
            e.contains("leg_ctrl.zeta") && e.contains("eq. 37") && e.contains("RR"),
            "{e}"
        );
        let line = text.lines().position(|l| l.starts_with("zeta")).unwrap() + 1;
        assert!(e.contains(&format!(":{line}:")), "{e}");
        // without an adapting leg any zeta is accepted
        Launch::load(&write(&with("method = \"ic\"", "0.3"))).unwrap();
        let text = with("methods = { XX = \"af\" }", "0.01");
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(e.contains("`XX` is not a leg"), "{e}");
    }

    /// With the damping schedule on, the servo's lag bounds zeta too: inside eq. 37 but at
    /// k / tau or above (no damping stabilises the adaptation) is refused at its line.
    #[test]
    fn zeta_past_the_servo_s_lag_is_refused_with_the_schedule() {
        let with = |method: &str, zeta: &str| {
            SHIPPED
                .replace("method = \"ic\"", method)
                .replacen("zeta = 0.01 ", &format!("zeta = {zeta} "), 1)
                .replacen("b_d = 30000.0 ", "b_d = 2000.0 ", 1)
                .replacen("enabled = false ", "enabled = true ", 1)
        };
        Launch::load(&write(&with("methods = { RR = \"ad\" }", "0.002"))).unwrap();
        // ad at b_d 2000: eq. 37 allows 0.0196, the lag (0.18 s) k / tau = 0.00556
        let text = with("methods = { RR = \"ad\" }", "0.01");
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(e.contains("servo") && e.contains("RR"), "{e}");
        let line = text.lines().position(|l| l.starts_with("zeta")).unwrap() + 1;
        assert!(e.contains(&format!(":{line}:")), "{e}");
        // af: the fuzzy floor 500 N s/m gives eq. 37's 0.004975 first
        let e = Launch::load(&write(&with("method = \"af\"", "0.0051")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("eq. 37"), "{e}");
        // the schedule off: eq. 37 alone decides
        let off = with("methods = { RR = \"ad\" }", "0.01").replacen(
            "enabled = true ",
            "enabled = false ",
            1,
        );
        Launch::load(&write(&off)).unwrap();
    }

    /// `[planner.friction]`: the commented-out block of launch.toml loads; a margin past the
    /// cone or a NaN friction is refused at its line.
    #[test]
    fn friction_cones_are_checked() {
        let with = |mu: &str, margin: &str| {
            SHIPPED
                .replacen("# [planner.friction]", "[planner.friction]", 1)
                .replacen("# mu_min = 0.5 ", &format!("mu_min = {mu} "), 1)
                .replacen("# margin = 0.6", &format!("margin = {margin}"), 1)
        };
        let l = Launch::load(&write(&with("0.5", "0.6"))).unwrap();
        let f = l.file.planner.friction.unwrap();
        assert_eq!((f.mu_min, f.margin), (0.5, 0.6));
        for (mu, margin, key, at) in [
            ("0.5", "1.7", "planner.friction.margin", "margin = 1.7"),
            ("0.5", "0.0", "planner.friction.margin", "margin = 0.0"),
            ("nan", "0.6", "planner.friction.mu_min", "mu_min = nan"),
        ] {
            let text = with(mu, margin);
            let e = Launch::load(&write(&text)).unwrap_err().to_string();
            let line = text.lines().position(|l| l.starts_with(at)).unwrap() + 1;
            assert!(
                e.contains(key) && e.contains(&format!(":{line}:")),
                "{at}: {e}"
            );
        }
    }

    /// A fixed attitude and the posture chooser exclude each other; the contact ratio is a
    /// fraction of the vertical force, two of them.
    #[test]
    fn posture_settings_are_checked() {
        let roll = SHIPPED.replacen("[planner]\n", "[planner]\ntorso_roll_deg = 4.0\n", 1);
        let e = Launch::load(&write(&roll)).unwrap_err().to_string();
        assert!(e.contains("planner.torso_roll_deg"), "{e}");
        let fixed = without_posture(&roll);
        assert_eq!(
            Launch::load(&write(&fixed))
                .unwrap()
                .file
                .planner
                .torso_roll_deg,
            Some(4.0)
        );
        let e = Launch::load(&write(&fixed.replace("= 4.0", "= 45.0")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("must be in [-30, 30] deg"), "{e}");
        let e = Launch::load(&write(
            &SHIPPED.replace("sinkage_memory_s = 1.0", "sinkage_memory_s = -1"),
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("estimator.sinkage_memory_s"), "{e}");
        for bad in ["[0.08, -0.1]", "[1.5, 0.1]", "[0.08]", "[nan, 0.1]"] {
            let text = SHIPPED.replace(
                "contact_ratio = [0.08, 0.12]",
                &format!("contact_ratio = {bad}"),
            );
            let e = Launch::load(&write(&text)).unwrap_err().to_string();
            assert!(e.contains("contact_ratio"), "{bad}: {e}");
        }
    }

    fn without_posture(text: &str) -> String {
        let mut skip = false;
        text.lines()
            .filter(|l| {
                if l.starts_with('[') {
                    skip = l.starts_with("[planner.posture]");
                }
                !skip
            })
            .map(|l| format!("{l}\n"))
            .collect()
    }

    #[test]
    fn unknown_key_names_line_and_key() {
        let text = SHIPPED.replacen("seed = ", "sede = 3\nseed = ", 1);
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(e.contains("`sede`"), "{e}");
        let line = text.lines().position(|l| l.starts_with("sede")).unwrap() + 1;
        assert!(e.contains(&format!(":{line}:")), "{e}");
    }

    /// `bind` is a key of `[plant]` and of `[sensor_io]`; `nice` of every `[[process]]`.
    #[test]
    fn a_key_of_several_tables_is_reported_at_its_own_line() {
        let line_of = |text: &str, e: &str, needle: &str| {
            let line = text.lines().position(|l| l.contains(needle)).unwrap() + 1;
            assert!(
                e.contains(&format!(":{line}:")),
                "{e} (expected line {line})"
            );
        };
        let text = SHIPPED.replacen(
            "[sensor_io]\nbind = \"127.0.0.1:47101\"",
            "[sensor_io]\nbind = \"nowhere\"",
            1,
        );
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        line_of(&text, &e, "\"nowhere\"");
        let text = SHIPPED.replacen("name = \"planner\"", "name = \"planner\"\nnice = 40", 1);
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(e.contains("process.nice"), "{e}");
        line_of(&text, &e, "nice = 40");
    }

    /// Every key the shipped files set, or could set with its default, is documented.
    #[test]
    fn docs_configuration_names_every_key() {
        let doc = include_str!("../../docs/configuration.md");
        fn keys(v: &toml::Value, path: &str, out: &mut Vec<String>) {
            match v {
                toml::Value::Table(t) => {
                    for (k, v) in t {
                        out.push(k.clone());
                        keys(v, &format!("{path}.{k}"), out);
                    }
                }
                toml::Value::Array(a) => a.iter().for_each(|v| keys(v, path, out)),
                _ => {}
            }
        }
        let mut all = Vec::new();
        for text in [
            SHIPPED,
            include_str!("../../launch-robot.toml"),
            include_str!("../../launch-can.toml"),
            include_str!("../../launch-single-leg.toml"),
        ] {
            let l = Launch::load(&write(text)).unwrap();
            keys(&toml::Value::try_from(&l.file).unwrap(), "", &mut all);
        }
        let robot: toml::Value = toml::from_str(include_str!("../../robot.toml")).unwrap();
        keys(&robot, "", &mut all);
        all.sort();
        all.dedup();
        let missing: Vec<_> = all
            .iter()
            .filter(|k| {
                // a key `k`, a dotted `t.k`, a table `[t.k]` or `[[k]]`, or `k.x` under it
                ![
                    format!("`{k}`"),
                    format!(".{k}`"),
                    format!("{k}]`"),
                    format!("{k}]]`"),
                    format!("`{k}."),
                ]
                .iter()
                .any(|f| doc.contains(f.as_str()))
            })
            .collect();
        assert!(
            missing.is_empty(),
            "not in docs/configuration.md: {missing:?}"
        );
    }

    /// Every number has a physical range; a value outside it names its key.
    #[test]
    fn numbers_outside_their_physical_range_are_refused() {
        for (from, to, key) in [
            (
                "max_correction = 0.15",
                "max_correction = 5.0",
                "leg_ctrl.max_correction",
            ),
            ("m_d = 100.0 ", "m_d = 1e9 ", "leg_ctrl.m_d"),
            ("kappa = 1.0", "kappa = 1e9", "leg_ctrl.fuzzy.kappa"),
            ("u_max = 0.05", "u_max = 3.0", "leg_ctrl.inner.u_max"),
            (
                "step_length = 0.8",
                "step_length = 80.0",
                "planner.step_length",
            ),
            (
                "lift_height = 0.3",
                "lift_height = -0.3",
                "planner.lift_height",
            ),
            (
                "contact_on_n = 1500.0",
                "contact_on_n = 1e9",
                "estimator.contact_on_n",
            ),
            (
                "contact_planned_n = 600.0",
                "contact_planned_n = nan",
                "estimator.contact_planned_n",
            ),
            (
                "bind = \"127.0.0.1:47100\"",
                "bind = \"plant\"",
                "plant.bind",
            ),
            (
                "foot_force = 20.0",
                "foot_force = 1e9",
                "plant.noise.foot_force",
            ),
        ] {
            assert!(SHIPPED.contains(from), "{from}");
            let e = Launch::load(&write(&SHIPPED.replacen(from, to, 1)))
                .unwrap_err()
                .to_string();
            assert!(e.contains(&format!("`{key}`")), "{to}: {e}");
        }
    }

    /// The rig's footholds: a NaN, one past a metre, or more than sixteen are refused at
    /// `planner.rig_footholds`; twelve in range load.
    #[test]
    fn rig_footholds_are_checked() {
        let with = |list: &str| {
            let text = SHIPPED.replacen(
                "lift_height = 0.3",
                &format!("lift_height = 0.3\nrig_footholds = {list}"),
                1,
            );
            assert_ne!(text, SHIPPED);
            Launch::load(&write(&text))
        };
        let twelve = format!("[{}]", ["[0.3, -0.3]"; 12].join(", "));
        assert_eq!(with(&twelve).unwrap().file.planner.rig_footholds.len(), 12);
        let seventeen = format!("[{}]", ["[0.0, 0.0]"; 17].join(", "));
        for bad in ["[[nan, 0.0]]", "[[0.0, 1.5]]", seventeen.as_str()] {
            let e = with(bad).unwrap_err().to_string();
            assert!(e.contains("`planner.rig_footholds`"), "{bad}: {e}");
        }
    }

    /// The shipped file with every optional section, so that every declared key is there.
    fn every_section() -> String {
        let text = format!(
            "{SHIPPED}\n[planner.friction]\nmu_min = 0.5\nmargin = 0.8\n\n\
             [can]\ndbc = \"hexapod.dbc\"\n[[can.bus]]\nname = \"a\"\nhost = \"slcan:/dev/ttyX\"\nlegs = [\"LF\"]\n\n\
             [tunnel]\nlisten = [\"tcp/127.0.0.1:7447\"]\n[[tunnel.topic]]\nservices = \"hexmesh/*\"\n"
        );
        let l = Launch::load(&write(&text)).unwrap();
        assert!(
            l.file.can.is_some() && l.file.tunnel.is_some() && l.file.planner.friction.is_some()
        );
        text
    }

    /// Each range declared on a field (ranges.rs) is enforced: a value just outside it, set
    /// in a file that has every section, is refused naming its key and the range.
    #[test]
    fn every_declared_range_is_enforced_by_the_loader() {
        let base = every_section();
        let load = |text: &str| {
            Launch::load(&write(text))
                .map(|_| ())
                .map_err(|e| e.to_string())
        };
        let (n, wrong) = hexmesh_robot::declared::unenforced(ranges::schema(), &base, load);
        assert!(n > 90, "{n} leaves");
        assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    }

    #[test]
    fn duplicate_process_is_refused() {
        let text = format!("{SHIPPED}\n[[process]]\nname = \"plant\"\nbinary = \"hexsim\"\n");
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(e.contains("duplicate process name `plant`"), "{e}");
    }

    #[test]
    fn lockstep_waits_must_nest() {
        let text = SHIPPED.replacen(
            "lockstep_plan_timeout_ms = 1500",
            "lockstep_plan_timeout_ms = 900",
            1,
        );
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(
            e.contains("leg_ctrl.lockstep_plan_timeout_ms") && e.contains("longer than"),
            "{e}"
        );
    }

    #[test]
    fn impossible_capacity_is_refused() {
        let text = SHIPPED.replacen("max_subscribers = 12", "max_subscribers = 2", 1);
        let e = Launch::load(&write(&text)).unwrap_err().to_string();
        assert!(
            e.contains("services.max_subscribers") && e.contains("must be in [10, 4096]"),
            "{e}"
        );
    }
}

/// Property tests of the loaders on edited copies of the shipped files
/// (`hexmesh_testkit::config`: a fixed seed): a launch or robot file is taken or refused with
/// a located error, never a panic, and what is taken passes its own checks again.
#[cfg(test)]
mod fuzz {
    use super::*;
    use hexmesh_testkit::{config, edits, mutated};
    use proptest::prelude::*;

    fn write(name: &str, text: &str) -> PathBuf {
        static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("hexmesh-config-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(format!("{n}-{name}"));
        std::fs::write(&p, text).unwrap();
        p
    }

    const LAUNCH_FILES: [&str; 4] = [
        include_str!("../../launch.toml"),
        include_str!("../../launch-robot.toml"),
        include_str!("../../launch-can.toml"),
        include_str!("../../launch-single-leg.toml"),
    ];
    const ROBOT: &str = include_str!("../../robot.toml");

    proptest! {
        #![proptest_config(config(400, 4))]
        #[test]
        fn an_edited_launch_file_is_taken_or_refused_with_its_place(
            which in 0..LAUNCH_FILES.len(),
            edits in edits(4),
        ) {
            let p = write("launch.toml", &mutated(LAUNCH_FILES[which], &edits));
            match Launch::load_with(&p, &[]) {
                Ok(l) => {
                    // taken: a cycle and a deadline it can run
                    prop_assert!(l.file.sensor_io.deadline_us < l.file.mesh.cycle().us() as u64);
                }
                Err(e) => prop_assert!(e.to_string().contains("launch.toml"), "{e}"),
            }
        }

        #[test]
        fn an_edited_robot_file_is_taken_or_refused_with_its_place(edits in edits(4)) {
            let p = write("robot.toml", &mutated(ROBOT, &edits));
            match hexmesh_robot::RobotModel::load(&p) {
                Ok(m) => prop_assert!(m.mass > 0.0 && m.mass.is_finite()),
                Err(e) => prop_assert!(e.to_string().contains("robot.toml"), "{e}"),
            }
        }
    }
}

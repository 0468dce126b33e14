//! A plant as a launch file sets it up: the one set-up of the plant process and of
//! `hexmesh sim`.

use crate::stats::Meter;
use crate::terrain::Terrain;
use crate::Plant;
use hexmesh_config::{ClockMode, Launch, PlantConfig};
use hexmesh_robot::tomlfile::ConfigError;
use hexmesh_robot::RobotModel;
use std::path::{Path, PathBuf};

/// Why a launch file's plant cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error("{0}: the launch file has no [plant] section")]
    NoPlant(String),
    #[error("{0}: no terrain file (plant.terrain, or --terrain)")]
    NoTerrain(String),
    #[error(transparent)]
    Config(#[from] ConfigError),
}

/// The plant of a launch file, seeded, with its meter.
pub struct Setup {
    pub cfg: PlantConfig,
    /// The robot file the plant is built on (the services' model in one process).
    pub robot: RobotModel,
    pub plant: Plant,
    pub meter: Meter,
    pub terrain_path: PathBuf,
    /// Cycles between two obstacle frames (`plant.vision.rate_hz`).
    pub vision_period: u64,
}

impl Setup {
    /// The plant of `launch` on `terrain` (else the file's `plant.terrain`) with `seed`, its
    /// meter counting `cycles` cycles under `clock`.
    pub fn of(
        launch: &Launch,
        terrain: Option<&Path>,
        seed: u64,
        clock: ClockMode,
        cycles: u64,
    ) -> Result<Self, SetupError> {
        let at = || launch.path.display().to_string();
        let cfg = launch
            .file
            .plant
            .clone()
            .ok_or_else(|| SetupError::NoPlant(at()))?;
        let robot = RobotModel::load(&launch.robot_path)?;
        let terrain_path = terrain
            .map(Path::to_path_buf)
            .or(launch.terrain_path.clone())
            .ok_or_else(|| SetupError::NoTerrain(at()))?;
        let terrain = Terrain::load(&terrain_path)?;
        let cycle = launch.file.mesh.cycle();
        let vision_period = cfg.vision.period_cycles(cycle);
        let terrain_name = terrain.name.clone();
        let plant = Plant::new(cfg.clone(), cycle, robot.clone(), terrain, seed);
        let clock = format!("{clock:?}").to_lowercase();
        let meter = Meter::new(&clock, &terrain_name, &plant.truth(), cycles);
        Ok(Setup {
            cfg,
            robot,
            plant,
            meter,
            terrain_path,
            vision_period,
        })
    }
}

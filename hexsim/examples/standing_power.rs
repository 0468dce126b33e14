//! Hydraulic power of the robot standing still at 0.4 m on flat hard ground.
use hexmesh_config::Launch;
use hexmesh_protocol::CommandFrame;
use hexmesh_robot::RobotModel;
use hexsim::{terrain::Terrain, Plant};
use nalgebra::Vector3;

fn main() {
    let launch = Launch::load(std::path::Path::new("launch.toml")).unwrap();
    let robot = RobotModel::load(&launch.robot_path).unwrap();
    let terrain = Terrain::load(launch.terrain_path.as_ref().unwrap()).unwrap();
    let mut p = Plant::new(
        launch.file.plant.clone().unwrap(),
        launch.file.mesh.cycle(),
        robot.clone(),
        terrain,
        1,
    );
    let mut c = CommandFrame::default();
    for l in 0..6 {
        let s = robot.stance[l];
        let q = robot.legs[l].ik(&Vector3::new(s[0], s[1], -0.4)).unwrap();
        c.legs[l] = q.map(|v| v as f32);
    }
    p.apply(&c);
    for _ in 0..5000 {
        p.step();
    }
    let (e0, t0) = (p.truth().energy, p.truth());
    for _ in 0..5000 {
        p.step();
    }
    let t = p.truth();
    println!(
        "standing: {:.2} kW, supply {:.1} MPa, flow {:.2} L/min, z {:.3} (was {:.3})",
        (t.energy - e0) / 5.0 / 1e3,
        t.supply_pressure / 1e6,
        t.pump_flow * 60e3,
        t.position[2],
        t0.position[2]
    );
}

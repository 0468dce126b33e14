//! Steps the plant on the default terrain for a while (for `perf record`).
use hexmesh_config::Launch;
use hexmesh_robot::RobotModel;
use hexsim::{terrain::Terrain, Plant};

fn main() {
    let launch = Launch::load(std::path::Path::new("launch.toml")).unwrap();
    let robot = RobotModel::load(&launch.robot_path).unwrap();
    let terrain = Terrain::load(launch.terrain_path.as_ref().unwrap()).unwrap();
    let mut p = Plant::new(
        launch.file.plant.clone().unwrap(),
        launch.file.mesh.cycle(),
        robot,
        terrain,
        1,
    );
    let t = std::time::Instant::now();
    for _ in 0..20000 {
        std::hint::black_box(p.step());
    }
    println!("{:.2} us/cycle", t.elapsed().as_secs_f64() / 20000.0 * 1e6);
}

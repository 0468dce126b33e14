//! Channels for Foxglove's 3D panel, derived from the recorded samples: the frame tree
//! (`foxglove.FrameTransforms`: world, B, torso, each leg's hip, thigh, shank and foot) and a
//! scene (`foxglove.SceneUpdate`: the foot forces, the fitted terrain plane,
//! the support polygon, the centre of mass and its projection, the NESM, the obstacles). The
//! messages are the `foxglove` crate's own well-known schemas (protobuf), as is `foxglove.Log`.
//! The robot's body is its URDF on `/robot_description` (`hexmesh urdf`, links named as these
//! frames), drawn by Foxglove on them: one description of the robot's geometry, not two.
//!
//! Frames: `B` is the estimator's frame (torso origin, world-aligned axes, eq. 3); `world -> B`
//! is the plant's true torso position when there is ground truth (a real robot has none, and B
//! is then the root); `B -> torso` is the IMU attitude R = Rz(yaw) Ry(pitch) Rx(roll) (eq. 2).

use foxglove::schemas::{
    line_primitive, ArrowPrimitive, Color, CubePrimitive, FrameTransform, FrameTransforms,
    LinePrimitive, Point3, Pose, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive,
    TextPrimitive, Timestamp, Vector3,
};
use hexmesh_robot::geometry::{self, plane};
use hexmesh_robot::{RobotModel, LEG_NAMES};
use ipc_types::{GroundTruth, Obstacles, RobotState, TerrainEstimate, LEGS};
use nalgebra::{UnitQuaternion, Vector3 as V3};

/// A stamp of ns since the epoch.
pub fn time(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn vec3(v: V3<f64>) -> Vector3 {
    Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn point(v: V3<f64>) -> Point3 {
    Point3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn quaternion(q: UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn pose(p: V3<f64>, q: UnitQuaternion<f64>) -> Option<Pose> {
    Some(Pose {
        position: Some(vec3(p)),
        orientation: Some(quaternion(q)),
    })
}

fn at(p: V3<f64>) -> Option<Pose> {
    pose(p, UnitQuaternion::identity())
}

fn size(x: f64, y: f64, z: f64) -> Option<Vector3> {
    Some(Vector3 { x, y, z })
}

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

/// An entity that stays until replaced, drawn in `frame`.
fn entity(t: Timestamp, frame: &str, id: &str) -> SceneEntity {
    SceneEntity {
        timestamp: Some(t),
        frame_id: frame.into(),
        id: id.into(),
        frame_locked: true,
        ..Default::default()
    }
}

fn tf(
    t: Timestamp,
    parent: &str,
    child: &str,
    p: V3<f64>,
    q: UnitQuaternion<f64>,
) -> FrameTransform {
    FrameTransform {
        timestamp: Some(t),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(vec3(p)),
        rotation: Some(quaternion(q)),
    }
}

/// The frame tree of one cycle (eq. 1-3), stamped `stamp_ns` (the recording's time of the
/// cycle).
pub fn transforms(
    robot: &RobotModel,
    s: &RobotState,
    truth: Option<&GroundTruth>,
    stamp_ns: u64,
) -> FrameTransforms {
    let t = time(stamp_ns);
    let mut v = Vec::with_capacity(2 + 4 * LEGS);
    if let Some(g) = truth {
        v.push(tf(
            t,
            "world",
            "B",
            V3::from(g.position),
            UnitQuaternion::identity(),
        ));
    }
    let [r, p, y] = s.imu.rpy;
    v.push(tf(
        t,
        "B",
        "torso",
        V3::zeros(),
        UnitQuaternion::from_euler_angles(r, p, y),
    ));
    for (l, leg) in robot.legs.iter().enumerate() {
        let n = LEG_NAMES[l];
        let q = s.legs[l].q;
        let ry = |a: f64| UnitQuaternion::from_axis_angle(&V3::y_axis(), a);
        let x = |d: f64| V3::new(d, 0.0, 0.0);
        v.push(tf(
            t,
            "torso",
            &format!("{n}_hip"),
            leg.mount,
            UnitQuaternion::from_axis_angle(&V3::z_axis(), leg.yaw + q[0]),
        ));
        // theta2 > 0 turns the thigh down: a rotation about +y (eq. 1)
        v.push(tf(
            t,
            &format!("{n}_hip"),
            &format!("{n}_thigh"),
            x(leg.l1),
            ry(q[1]),
        ));
        v.push(tf(
            t,
            &format!("{n}_thigh"),
            &format!("{n}_shank"),
            x(leg.l2),
            ry(q[2]),
        ));
        v.push(tf(
            t,
            &format!("{n}_shank"),
            &format!("{n}_foot"),
            x(leg.l3),
            UnitQuaternion::identity(),
        ));
    }
    FrameTransforms { transforms: v }
}

/// The frames and the scene of one joined cycle, stamped `stamp_ns`.
pub fn view(
    robot: &RobotModel,
    v: &crate::join::Snapshot,
    stamp_ns: u64,
) -> (FrameTransforms, SceneUpdate) {
    let s = &v.state;
    (
        transforms(robot, s, v.truth.as_ref(), stamp_ns),
        scene(robot, s, Some(&v.estimate), v.obstacles.as_ref(), stamp_ns),
    )
}

/// Foot force arrows: 0.08 m per kN.
const ARROW_M_PER_N: f64 = 0.08e-3;

/// Each foot's measured force as an arrow at the foot, in the torso frame.
fn foot_forces(robot: &RobotModel, s: &RobotState, t: Timestamp) -> SceneEntity {
    let mut forces = entity(t, "torso", "foot_forces");
    for (l, leg) in robot.legs.iter().enumerate() {
        let f = V3::from(s.legs[l].foot_force_xyz);
        if f.norm() > 50.0 {
            let dir = UnitQuaternion::rotation_between(&V3::x(), &f).unwrap_or_else(|| {
                UnitQuaternion::from_axis_angle(&V3::y_axis(), -core::f64::consts::FRAC_PI_2)
            });
            let length = f.norm() * ARROW_M_PER_N;
            forces.arrows.push(ArrowPrimitive {
                pose: pose(leg.fk(&s.legs[l].q), dir),
                shaft_length: length,
                // wider than the leg's tube (168 mm), which it runs along
                shaft_diameter: 0.2,
                head_length: 0.12,
                head_diameter: 0.3,
                color: rgba(0.9, 0.2, 0.6, 1.0),
            });
        }
    }
    forces
}

/// Convex hull of points in the xy-plane (gift wrapping), counter-clockwise.
fn hull(p: &[V3<f64>]) -> Vec<V3<f64>> {
    if p.len() < 3 {
        return p.to_vec();
    }
    let start = (0..p.len())
        .min_by(|&a, &b| p[a].x.total_cmp(&p[b].x).then(p[a].y.total_cmp(&p[b].y)))
        .expect("not empty");
    let mut out = Vec::new();
    let mut i = start;
    loop {
        out.push(p[i]);
        let mut next = (i + 1) % p.len();
        for j in 0..p.len() {
            let (a, b) = (p[next] - p[i], p[j] - p[i]);
            if a.x * b.y - a.y * b.x < 0.0 {
                next = j;
            }
        }
        i = next;
        if i == start || out.len() > p.len() {
            break;
        }
    }
    out
}

/// The scene of one cycle, in frame B (terrain) and the torso frame (obstacles), stamped
/// `stamp_ns`.
pub fn scene(
    robot: &RobotModel,
    s: &RobotState,
    est: Option<&TerrainEstimate>,
    obstacles: Option<&Obstacles>,
    stamp_ns: u64,
) -> SceneUpdate {
    let t = time(stamp_ns);
    let mut entities = Vec::new();
    let r = geometry::attitude_rpy(&s.imu.rpy);
    let com = r * robot.com;
    if let Some(e) = est {
        let support: Vec<V3<f64>> = (0..LEGS)
            .filter(|l| e.contact_mask & (1 << l) != 0)
            .map(|l| V3::from(e.foot_b[l]))
            .collect();
        let mut poly = entity(t, "B", "support");
        let ok = e.nesm_valid == 1 && e.nesm > 0.0;
        let colour = if ok {
            rgba(0.1, 0.7, 0.2, 1.0)
        } else {
            rgba(0.9, 0.1, 0.1, 1.0)
        };
        poly.lines.push(LinePrimitive {
            r#type: line_primitive::Type::LineLoop as i32,
            pose: at(V3::zeros()),
            thickness: 0.03,
            scale_invariant: false,
            points: hull(&support).into_iter().map(point).collect(),
            color: colour,
            ..Default::default()
        });
        poly.spheres.push(SpherePrimitive {
            pose: at(com),
            size: size(0.12, 0.12, 0.12),
            color: rgba(0.1, 0.3, 0.9, 1.0),
        });
        if e.plane_valid == 1 {
            let a = e.plane;
            let n = V3::new(-a[1], -a[2], 1.0).normalize();
            let c = if support.is_empty() {
                V3::zeros()
            } else {
                support.iter().sum::<V3<f64>>() / support.len() as f64
            };
            let centre = V3::new(c.x, c.y, plane::z_at(&a, c.x, c.y));
            let tilt = UnitQuaternion::rotation_between(&V3::z(), &n)
                .unwrap_or_else(UnitQuaternion::identity);
            let mut plane = entity(t, "B", "terrain_plane");
            plane.cubes.push(CubePrimitive {
                pose: pose(centre, tilt),
                size: size(4.0, 3.0, 0.005),
                color: rgba(0.55, 0.45, 0.3, 0.45),
            });
            entities.push(plane);
            // the centre of mass projected along gravity onto the plane
            poly.spheres.push(SpherePrimitive {
                pose: at(V3::new(com.x, com.y, plane::z_at(&a, com.x, com.y))),
                size: size(0.08, 0.08, 0.08),
                color: rgba(0.1, 0.3, 0.9, 0.6),
            });
        }
        poly.texts.push(TextPrimitive {
            pose: at(com + V3::new(0.0, 0.0, 0.5)),
            billboard: true,
            font_size: 14.0,
            scale_invariant: true,
            color: colour,
            text: if e.nesm_valid == 1 {
                format!("NESM {:.3} m", e.nesm)
            } else {
                "NESM n/a".into()
            },
        });
        entities.push(poly);
    }
    entities.push(foot_forces(robot, s, t));
    if let Some(o) = obstacles {
        let mut ent = entity(t, "torso", "obstacles");
        for ob in o.obstacles.iter().take(o.count as usize) {
            let size = V3::from(ob.size);
            let p = V3::from(ob.position) + V3::new(0.0, 0.0, size.z / 2.0);
            ent.cubes.push(CubePrimitive {
                pose: at(p),
                size: Some(vec3(size)),
                color: rgba(0.9, 0.5, 0.1, 0.7),
            });
        }
        entities.push(ent);
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot() -> RobotModel {
        RobotModel::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robot.toml"))
            .unwrap()
    }

    /// Chaining the leg's transforms puts the foot where eq. 1 does.
    #[test]
    fn the_frame_chain_reaches_the_forward_kinematics() {
        let robot = robot();
        let mut s = RobotState::default();
        s.legs[4].q = [0.2, -0.4, 1.9];
        let tfs = transforms(&robot, &s, None, s.header.robot_time_ns);
        let get = |c: &str| {
            tfs.transforms
                .iter()
                .find(|t| t.child_frame_id == c)
                .unwrap()
        };
        let iso = |t: &FrameTransform| {
            let (r, p) = (t.rotation.unwrap(), t.translation.unwrap());
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z));
            nalgebra::Isometry3::from_parts(V3::new(p.x, p.y, p.z).into(), q)
        };
        let chain =
            iso(get("RM_hip")) * iso(get("RM_thigh")) * iso(get("RM_shank")) * iso(get("RM_foot"));
        let foot = chain.translation.vector;
        let fk = robot.legs[4].fk(&s.legs[4].q);
        assert!((foot - fk).norm() < 1e-12, "{foot} vs {fk}");
    }

    /// Foxglove draws the URDF on the recorded frames: its links are exactly the frames below
    /// `B`, each with the same parent as its joint has, and the joints at zero angle sit where
    /// the frames at zero angle do.
    #[test]
    fn the_urdf_links_are_the_recorded_frames() {
        let robot = robot();
        let u = hexmesh_robot::urdf::urdf(&robot, "hexmesh");
        let attr = |l: &str, key: &str| -> String {
            let k = format!("{key}=\"");
            let i = l.find(&k).unwrap() + k.len();
            l[i..i + l[i..].find('"').unwrap()].to_string()
        };
        let mut links: Vec<String> = u
            .lines()
            .filter(|l| l.contains("<link name="))
            .map(|l| attr(l, "name"))
            .collect();
        let mut joints: Vec<(String, String, String)> = u
            .lines()
            .filter(|l| l.contains("<joint name="))
            .map(|l| {
                (
                    attr(l, "parent link"),
                    attr(l, "child link"),
                    attr(l, "xyz"),
                )
            })
            .collect();
        let tfs = transforms(&robot, &RobotState::default(), None, 0);
        let mut frames: Vec<String> = tfs
            .transforms
            .iter()
            .map(|t| t.child_frame_id.clone())
            .collect();
        let mut edges: Vec<(String, String, String)> = tfs
            .transforms
            .iter()
            .filter(|t| t.parent_frame_id != "B")
            .map(|t| {
                let p = t.translation.unwrap();
                (
                    t.parent_frame_id.clone(),
                    t.child_frame_id.clone(),
                    format!("{} {} {}", p.x, p.y, p.z),
                )
            })
            .collect();
        for v in [&mut links, &mut frames] {
            v.sort();
        }
        joints.sort();
        edges.sort();
        assert_eq!(links, frames);
        assert_eq!(joints, edges);
    }

    #[test]
    fn the_support_polygon_is_the_hull_of_the_support_feet() {
        let p = [
            V3::new(0.0, 0.0, 0.0),
            V3::new(2.0, 0.0, 0.0),
            V3::new(1.0, 0.5, 0.0),
            V3::new(2.0, 2.0, 0.0),
            V3::new(0.0, 2.0, 0.0),
        ];
        let h = hull(&p);
        assert_eq!(h.len(), 4, "{h:?}");
        assert!(!h.contains(&p[2]));
    }

    #[test]
    fn the_scene_shows_plane_polygon_com_and_margin() {
        let robot = robot();
        let s = RobotState::default();
        let mut e = TerrainEstimate::default();
        for l in 0..LEGS {
            e.foot_b[l] = [robot.stance[l][0], robot.stance[l][1], -0.5].into();
        }
        e.contact_mask = 0b11_1111;
        e.plane = [-0.5, 0.0, 0.0];
        (e.plane_valid, e.nesm_valid, e.nesm) = (1, 1, 0.3);
        let u = scene(&robot, &s, Some(&e), None, s.header.robot_time_ns);
        let ids: Vec<&str> = u.entities.iter().map(|e| e.id.as_str()).collect();
        // the robot's body is its URDF: the plane, the support polygon, the foot forces
        assert_eq!(ids, ["terrain_plane", "support", "foot_forces"]);
        let sup = &u.entities[1];
        assert_eq!(sup.lines[0].points.len(), 6);
        assert_eq!(
            sup.spheres[1].pose.unwrap().position.unwrap().z,
            -0.5,
            "the CoM's projection on the plane"
        );
        assert_eq!(sup.texts[0].text, "NESM 0.300 m");
        assert_eq!(sup.lines[0].r#type, line_primitive::Type::LineLoop as i32);
    }
}

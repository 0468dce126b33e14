//! Channels for Foxglove's 3D panel, derived from the recorded samples: the frame tree
//! (`foxglove.FrameTransforms`: world, B, torso, each leg's hip, thigh, shank and foot) and a
//! scene (`foxglove.SceneUpdate`: the fitted terrain plane, the support polygon, the centre of
//! mass and its projection, the NESM, the obstacles), plus `foxglove.Log` for service logs.
//! The types follow Foxglove's well-known schemas; their JSON Schemas come from the structs.
//!
//! Frames: `B` is the estimator's frame (torso origin, world-aligned axes, eq. 3); `world -> B`
//! is the plant's true torso position when there is ground truth (a real robot has none, and B
//! is then the root); `B -> torso` is the IMU attitude R = Rz(yaw) Ry(pitch) Rx(roll) (eq. 2).

use hexmesh_robot::geometry::{self, plane};
use hexmesh_robot::{RobotModel, LEG_NAMES};
use ipc_types::{GroundTruth, Obstacles, RobotState, TerrainEstimate, LEGS};
use nalgebra::{UnitQuaternion, Vector3 as V3};
use schemars::JsonSchema;
use serde::Serialize;

#[derive(Debug, Clone, Copy, Default, Serialize, JsonSchema)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    pub fn from_ns(ns: u64) -> Self {
        Time {
            sec: (ns / 1_000_000_000) as u32,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

#[derive(Debug, Clone, Copy, Default, Serialize, JsonSchema)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl From<V3<f64>> for Vector3 {
    fn from(v: V3<f64>) -> Self {
        Vector3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, JsonSchema)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl From<UnitQuaternion<f64>> for Quaternion {
    fn from(q: UnitQuaternion<f64>) -> Self {
        Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }
    }
}

const IDENTITY: Quaternion = Quaternion {
    x: 0.0,
    y: 0.0,
    z: 0.0,
    w: 1.0,
};

#[derive(Debug, Clone, Copy, Serialize, JsonSchema)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

impl Pose {
    fn at(p: Vector3) -> Self {
        Pose {
            position: p,
            orientation: IDENTITY,
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, JsonSchema)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct FrameTransform {
    pub timestamp: Time,
    pub parent_frame_id: String,
    pub child_frame_id: String,
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `foxglove.FrameTransforms`
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct FrameTransforms {
    pub transforms: Vec<FrameTransform>,
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct LinePrimitive {
    /// 0 line strip, 1 line loop, 2 line list.
    #[serde(rename = "type")]
    pub kind: u8,
    pub pose: Pose,
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Vector3>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct CubePrimitive {
    pub pose: Pose,
    pub size: Vector3,
    pub color: Color,
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct SpherePrimitive {
    pub pose: Pose,
    pub size: Vector3,
    pub color: Color,
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct TextPrimitive {
    pub pose: Pose,
    pub billboard: bool,
    pub font_size: f64,
    pub scale_invariant: bool,
    pub color: Color,
    pub text: String,
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct ArrowPrimitive {
    /// The arrow points along the pose's +x.
    pub pose: Pose,
    pub shaft_length: f64,
    pub shaft_diameter: f64,
    pub head_length: f64,
    pub head_diameter: f64,
    pub color: Color,
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct CylinderPrimitive {
    pub pose: Pose,
    pub size: Vector3,
    pub bottom_scale: f64,
    pub top_scale: f64,
    pub color: Color,
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct TriangleListPrimitive {
    pub pose: Pose,
    pub points: Vec<Vector3>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct ModelPrimitive {
    pub pose: Pose,
    pub scale: Vector3,
    pub color: Color,
    pub override_color: bool,
    pub url: String,
    pub media_type: String,
    /// Base64 (MCAP JSON encodes bytes so).
    pub data: String,
}

/// `foxglove.SceneEntityDeletion`
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct SceneEntityDeletion {
    pub timestamp: Time,
    /// 0 the entity `id`, 1 every entity.
    #[serde(rename = "type")]
    pub kind: u8,
    pub id: String,
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct KeyValuePair {
    pub key: String,
    pub value: String,
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: String,
    pub id: String,
    /// Zero: until replaced.
    pub lifetime: Time,
    pub frame_locked: bool,
    pub metadata: Vec<KeyValuePair>,
    pub arrows: Vec<ArrowPrimitive>,
    pub cubes: Vec<CubePrimitive>,
    pub spheres: Vec<SpherePrimitive>,
    pub cylinders: Vec<CylinderPrimitive>,
    pub lines: Vec<LinePrimitive>,
    pub triangles: Vec<TriangleListPrimitive>,
    pub texts: Vec<TextPrimitive>,
    pub models: Vec<ModelPrimitive>,
}

impl SceneEntity {
    fn new(t: Time, frame: &str, id: &str) -> Self {
        SceneEntity {
            timestamp: t,
            frame_id: frame.into(),
            id: id.into(),
            lifetime: Time::default(),
            frame_locked: true,
            metadata: Vec::new(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }
    }
}

/// `foxglove.SceneUpdate`
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct SceneUpdate {
    pub deletions: Vec<SceneEntityDeletion>,
    pub entities: Vec<SceneEntity>,
}

/// `foxglove.Log`
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Log {
    pub timestamp: Time,
    /// 1 debug, 2 info, 3 warning, 4 error, 5 fatal.
    pub level: u8,
    pub message: String,
    pub name: String,
    pub file: String,
    pub line: u32,
}

fn tf(t: Time, parent: &str, child: &str, p: V3<f64>, q: UnitQuaternion<f64>) -> FrameTransform {
    FrameTransform {
        timestamp: t,
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: p.into(),
        rotation: q.into(),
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
    let t = Time::from_ns(stamp_ns);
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

/// Foot force arrows: 0.08 m per kN.
const ARROW_M_PER_N: f64 = 0.08e-3;

/// The robot as bodies on the frames of [`transforms`]: the torso box of robot.toml, each
/// leg's three links as boxes along their frames' +x (eq. 1), and each foot's measured force
/// as an arrow at the foot. Scene primitives rather than a URDF: they follow the same frames
/// as the rest of the scene, need no file beside the recording, and Foxglove 1.48 reads them
/// from the MCAP alone.
fn robot_bodies(robot: &RobotModel, s: &RobotState, t: Time) -> Vec<SceneEntity> {
    let cube = |centre: V3<f64>, size: V3<f64>, color: Color| CubePrimitive {
        pose: Pose::at(centre.into()),
        size: size.into(),
        color,
    };
    let mut torso = SceneEntity::new(t, "torso", "torso_body");
    torso
        .cubes
        .push(cube(V3::zeros(), robot.size, rgba(0.55, 0.58, 0.62, 0.85)));
    let mut out = vec![torso];
    let mut forces = SceneEntity::new(t, "torso", "foot_forces");
    for (l, leg) in robot.legs.iter().enumerate() {
        let n = LEG_NAMES[l];
        for (link, len, w) in [
            ("hip", leg.l1, 0.16),
            ("thigh", leg.l2, 0.14),
            ("shank", leg.l3, 0.1),
        ] {
            let mut e = SceneEntity::new(t, &format!("{n}_{link}"), &format!("{n}_{link}_body"));
            e.cubes.push(cube(
                V3::new(len / 2.0, 0.0, 0.0),
                V3::new(len, w, w),
                rgba(0.95, 0.75, 0.15, 1.0),
            ));
            out.push(e);
        }
        let f = V3::from(s.legs[l].foot_force_xyz);
        if f.norm() > 50.0 {
            let dir = UnitQuaternion::rotation_between(&V3::x(), &f).unwrap_or_else(|| {
                UnitQuaternion::from_axis_angle(&V3::y_axis(), -core::f64::consts::FRAC_PI_2)
            });
            let length = f.norm() * ARROW_M_PER_N;
            forces.arrows.push(ArrowPrimitive {
                pose: Pose {
                    position: leg.fk(&s.legs[l].q).into(),
                    orientation: dir.into(),
                },
                shaft_length: length,
                shaft_diameter: 0.05,
                head_length: 0.1,
                head_diameter: 0.13,
                color: rgba(0.9, 0.2, 0.6, 1.0),
            });
        }
    }
    out.push(forces);
    out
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
    let t = Time::from_ns(stamp_ns);
    let mut entities = Vec::new();
    let r = geometry::attitude_rpy(&s.imu.rpy);
    let com = r * robot.com;
    if let Some(e) = est {
        let support: Vec<V3<f64>> = (0..LEGS)
            .filter(|l| e.contact_mask & (1 << l) != 0)
            .map(|l| V3::from(e.foot_b[l]))
            .collect();
        let mut poly = SceneEntity::new(t, "B", "support");
        let ok = e.nesm_valid == 1 && e.nesm > 0.0;
        let colour = if ok {
            rgba(0.1, 0.7, 0.2, 1.0)
        } else {
            rgba(0.9, 0.1, 0.1, 1.0)
        };
        poly.lines.push(LinePrimitive {
            kind: 1,
            pose: Pose::at(Vector3::default()),
            thickness: 0.03,
            scale_invariant: false,
            points: hull(&support).into_iter().map(Vector3::from).collect(),
            color: colour,
            colors: Vec::new(),
            indices: Vec::new(),
        });
        poly.spheres.push(SpherePrimitive {
            pose: Pose::at(com.into()),
            size: Vector3 {
                x: 0.12,
                y: 0.12,
                z: 0.12,
            },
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
            let mut plane = SceneEntity::new(t, "B", "terrain_plane");
            plane.cubes.push(CubePrimitive {
                pose: Pose {
                    position: centre.into(),
                    orientation: tilt.into(),
                },
                size: Vector3 {
                    x: 4.0,
                    y: 3.0,
                    z: 0.005,
                },
                color: rgba(0.55, 0.45, 0.3, 0.45),
            });
            entities.push(plane);
            // the centre of mass projected along gravity onto the plane
            poly.spheres.push(SpherePrimitive {
                pose: Pose::at(Vector3 {
                    x: com.x,
                    y: com.y,
                    z: plane::z_at(&a, com.x, com.y),
                }),
                size: Vector3 {
                    x: 0.08,
                    y: 0.08,
                    z: 0.08,
                },
                color: rgba(0.1, 0.3, 0.9, 0.6),
            });
        }
        poly.texts.push(TextPrimitive {
            pose: Pose::at(Vector3 {
                x: com.x,
                y: com.y,
                z: com.z + 0.5,
            }),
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
    entities.extend(robot_bodies(robot, s, t));
    if let Some(o) = obstacles {
        let mut ent = SceneEntity::new(t, "torso", "obstacles");
        for ob in o.obstacles.iter().take(o.count as usize) {
            let size = V3::from(ob.size);
            let p = V3::from(ob.position) + V3::new(0.0, 0.0, size.z / 2.0);
            ent.cubes.push(CubePrimitive {
                pose: Pose::at(p.into()),
                size: size.into(),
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
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                t.rotation.w,
                t.rotation.x,
                t.rotation.y,
                t.rotation.z,
            ));
            nalgebra::Isometry3::from_parts(
                V3::new(t.translation.x, t.translation.y, t.translation.z).into(),
                q,
            )
        };
        let chain =
            iso(get("RM_hip")) * iso(get("RM_thigh")) * iso(get("RM_shank")) * iso(get("RM_foot"));
        let foot = chain.translation.vector;
        let fk = robot.legs[4].fk(&s.legs[4].q);
        assert!((foot - fk).norm() < 1e-12, "{foot} vs {fk}");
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
        assert_eq!(ids[..3], ["terrain_plane", "support", "torso_body"]);
        // the torso, three links per leg on their frames, the foot forces
        assert_eq!(ids.len(), 3 + 3 * LEGS + 1, "{ids:?}");
        assert!(u
            .entities
            .iter()
            .any(|e| e.frame_id == "RR_shank" && e.cubes.len() == 1));
        let sup = &u.entities[1];
        assert_eq!(sup.lines[0].points.len(), 6);
        assert_eq!(
            sup.spheres[1].pose.position.z, -0.5,
            "the CoM's projection on the plane"
        );
        assert_eq!(sup.texts[0].text, "NESM 0.300 m");
        let json = serde_json::to_value(&u).unwrap();
        assert_eq!(json["entities"][1]["lines"][0]["type"], 1);
    }
}

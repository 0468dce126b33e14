//! `hexmesh urdf`: the URDF read back by an independent parser (ROS's `urdf_parser_py`), its
//! joints, limits, link lengths and masses checked against robot.toml as Python reads it.

mod common;

use common::*;
use std::process::Command;

const CHECK: &str = r#"
import json, math, sys, tomllib
from urdf_parser_py.urdf import URDF
robot = URDF.from_xml_string(open(sys.argv[1]).read())
r = tomllib.load(open(sys.argv[2], "rb"))
links, joints = {l.name: l for l in robot.links}, {j.name: j for j in robot.joints}
problems = []
def near(a, b, what):
    if abs(a - b) > 1e-9 * max(1.0, abs(b)):
        problems.append(f"{what}: {a} != {b}")
L = r["links"]
for m in r["mount"]:
    n = m["name"]
    hip, thigh, knee, foot = (joints[f"{n}_{j}"] for j in ("hip", "thigh", "knee", "foot"))
    for a, b in zip(hip.origin.xyz, m["pos"]):
        near(a, b, f"{n} mount")
    near(hip.origin.rpy[2], math.radians(m["yaw_deg"]), f"{n} yaw")
    near(thigh.origin.xyz[0], L["l1"], f"{n} l1")
    near(knee.origin.xyz[0], L["l2"], f"{n} l2")
    near(foot.origin.xyz[0], L["l3"], f"{n} l3")
    for k, j in enumerate((hip, thigh, knee)):
        if j.type != "revolute":
            problems.append(f"{j.name} is {j.type}")
        near(j.limit.lower, L["q_min"][k], f"{j.name} lower")
        near(j.limit.upper, L["q_max"][k], f"{j.name} upper")
        if not (j.limit.effort > 0 and j.limit.velocity > 0):
            problems.append(f"{j.name} effort/velocity {j.limit.effort} {j.limit.velocity}")
    near(links[f"{n}_foot"].inertial.mass, r["structure"]["foot_mass"], f"{n} foot mass")
mass = sum(l.inertial.mass for l in robot.links if l.inertial is not None)
near(mass, r["body"]["mass"], "total mass")
base = links["torso"].inertial.inertia
for a, b in zip((base.ixx, base.iyy, base.izz), r["body"]["inertia"]):
    near(a, b, "torso inertia")
print(json.dumps({"links": len(links), "joints": len(joints), "mass": mass, "problems": problems}))
"#;

#[test]
fn the_urdf_has_the_robot_files_joints_limits_lengths_and_masses() {
    let dir = std::env::temp_dir().join(format!("hexmesh-urdf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("hexmesh.urdf");
    let robot = repo().join("robot.toml");
    let out = Command::new(hexmesh())
        .arg("urdf")
        .arg("--robot")
        .arg(&robot)
        .arg("--output")
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    let out = Command::new("python3")
        .arg("-c")
        .arg(CHECK)
        .arg(&file)
        .arg(&robot)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "urdf_parser_py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{r}");
    assert_eq!(r["problems"], serde_json::json!([]), "{r}");
    // torso, and hip, thigh, shank, foot of six legs
    assert_eq!(r["links"], 25);
    assert_eq!(r["joints"], 24);
    // a robot file that is not valid is refused, not turned into a URDF
    let bad = dir.join("bad.toml");
    let text = std::fs::read_to_string(&robot).unwrap();
    std::fs::write(&bad, edited(text, &[("mass = 3550.0", "mass = -1.0")])).unwrap();
    let out = Command::new(hexmesh())
        .args(["urdf", "--robot"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("body.mass"));
}

//! Terrain: a sloped base plane of one material, rectangular patches of other materials, and
//! box obstacles and steps standing on the plane, all read from a terrain file (`terrain/*.toml`,
//! format in `docs/terrain.md`).
//!
//! Materials (per contact point, normal along the surface normal):
//! - `hard`: linear spring-damper, the effective stiffness of foot pad and ground (the legs'
//!   structure is modelled apart, `robot.toml` `[structure]`);
//! - `foam`: elastic, then a plateau, then densification; unloads along the same curve;
//! - `soil`: Bekker loading p = (k_c/b + k_phi) z^n, unloading and reloading along Wong's
//!   steeper line p = p_max - k_u (z_max - z), k_u = k_0 + A_u z_max, from the deepest sinkage;
//!   the rut stays where the foot was and is found again by a foot that steps into it.
//!
//! Friction on every material: Coulomb regularised by a tangential stick spring-damper (an
//! elastic bristle), capped at mu F_n; the anchor slides with the foot when the cap is reached.
// `!(x > 0.0)` on purpose: a NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use hexmesh_robot::declared;
use hexmesh_robot::tomlfile::{self, ConfigError};
use nalgebra::{Vector2, Vector3};
use serde::Deserialize;
use std::f64::consts::PI;
use std::path::Path;

#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum MaterialKind {
    Hard,
    Foam,
    Soil,
}

/// Friction shared by all materials.
#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Friction {
    /// Coulomb coefficient foot-ground (literature 0.5-0.6).
    pub mu: f64,
    /// Stick spring and damper that regularise the Coulomb law, N/m and N s/m.
    pub stiffness: f64,
    pub damping: f64,
}

#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Hard {
    /// Effective normal stiffness, N/m (asphalt: 1e6-2e7, capped by the foot pad).
    #[schemars(range(max = 1e10), extend("exclusiveMinimum" = 0, "x-unit" = "N/m"))]
    pub stiffness: f64,
    #[schemars(range(min = 0, max = 1e8), extend("x-unit" = "N s/m"))]
    pub damping: f64,
    #[schemars(range(min = 0, max = 2))]
    pub friction: f64,
}

impl Default for Hard {
    fn default() -> Self {
        Hard {
            stiffness: 1.0e7,
            damping: 4.0e4,
            friction: 0.6,
        }
    }
}

#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Foam {
    /// Elastic stiffness up to the plateau, N/m (literature 1e4-1e5).
    #[schemars(range(max = 1e10), extend("exclusiveMinimum" = 0, "x-unit" = "N/m"))]
    pub stiffness: f64,
    /// Force at which the cells start to buckle, N.
    #[schemars(range(max = 1e7), extend("exclusiveMinimum" = 0, "x-unit" = "N"))]
    pub plateau_force: f64,
    /// Stiffness on the plateau, N/m.
    #[schemars(range(min = 0, max = 1e10), extend("x-unit" = "N/m"))]
    pub plateau_stiffness: f64,
    /// Mat thickness, m, and the compression (fraction of it) where it densifies.
    #[schemars(range(max = 10), extend("exclusiveMinimum" = 0, "x-unit" = "m"))]
    pub thickness: f64,
    #[schemars(range(max = 1), extend("exclusiveMinimum" = 0))]
    pub densification: f64,
    /// Stiffness once densified (the ground below), N/m.
    #[schemars(range(max = 1e10), extend("exclusiveMinimum" = 0, "x-unit" = "N/m"))]
    pub dense_stiffness: f64,
    #[schemars(range(min = 0, max = 1e8), extend("x-unit" = "N s/m"))]
    pub damping: f64,
    #[schemars(range(min = 0, max = 2))]
    pub friction: f64,
}

impl Default for Foam {
    fn default() -> Self {
        Foam {
            stiffness: 1.0e5,
            plateau_force: 4000.0,
            plateau_stiffness: 2.0e4,
            thickness: 0.4,
            densification: 0.6,
            dense_stiffness: 5.0e6,
            damping: 2.0e3,
            friction: 0.6,
        }
    }
}

#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Soil {
    /// Bekker exponent n.
    #[schemars(range(max = 2), extend("exclusiveMinimum" = 0))]
    pub n: f64,
    /// Cohesive modulus k_c, kN/m^(n+1).
    #[schemars(range(min = 0, max = 1e7), extend("x-unit" = "kN/m^(n+1)"))]
    pub k_c: f64,
    /// Frictional modulus k_phi, kN/m^(n+2).
    #[schemars(range(min = 0, max = 1e7), extend("x-unit" = "kN/m^(n+2)"))]
    pub k_phi: f64,
    /// Foot plate radius, m: Bekker's b (smaller plate dimension) and the plate area pi r^2.
    #[schemars(range(max = 2), extend("exclusiveMinimum" = 0, "x-unit" = "m"))]
    pub foot_radius: f64,
    /// Wong's unloading modulus k_u = k_0 + A_u z_max: k_0 in kN/m^3, A_u in kN/m^4.
    #[schemars(range(min = 0, max = 1e12), extend("x-unit" = "kN/m^3"))]
    pub k_0: f64,
    #[schemars(range(min = 0, max = 1e12), extend("x-unit" = "kN/m^4"))]
    pub a_u: f64,
    /// Viscous damping while the plate is pressed, N s/m (numerical, not in Bekker's law).
    #[schemars(range(min = 0, max = 1e8), extend("x-unit" = "N s/m"))]
    pub damping: f64,
    /// tan phi, phi the soil's angle of internal shearing resistance (Wong's table).
    #[schemars(range(min = 0, max = 2))]
    pub friction: f64,
    /// Cohesion c, kPa (Wong's table): the plate's shear limit is c A + tan phi F_n.
    #[schemars(range(min = 0, max = 1e3), extend("x-unit" = "kPa"))]
    pub cohesion: f64,
}

impl Default for Soil {
    /// Wong's clayey soil (38 % moisture): n 0.5, k_c 13.19, k_phi 692.15, c 4.14 kPa,
    /// phi 13 deg (J. Y. Wong, Theory of Ground Vehicles, table of terrain values); unloading modulus chosen
    /// by the project (about ten times the loading secant at 10 kN).
    fn default() -> Self {
        Soil {
            n: 0.5,
            k_c: 13.19,
            k_phi: 692.15,
            foot_radius: 0.15,
            k_0: 1.0e4,
            a_u: 1.0e6,
            damping: 1.5e4,
            friction: CLAY_TAN_PHI,
            cohesion: 4.14,
        }
    }
}

/// tan 13 deg, the clayey soil's (38 % moisture) angle of shearing resistance (Wong's table).
pub const CLAY_TAN_PHI: f64 = 0.230_868_191_125_563_1;

impl Soil {
    pub fn area(&self) -> f64 {
        PI * self.foot_radius * self.foot_radius
    }

    /// Bekker's sinkage modulus (k_c/b + k_phi), Pa/m^n.
    fn modulus(&self) -> f64 {
        (self.k_c / self.foot_radius + self.k_phi) * 1e3
    }

    /// Plate force on first loading at sinkage z (Bekker), N.
    pub fn loading_force(&self, z: f64) -> f64 {
        self.modulus() * z.max(0.0).powf(self.n) * self.area()
    }

    /// Sinkage of a plate under force f on first loading (Bekker, inverted), m.
    pub fn bekker_sinkage(&self, f: f64) -> f64 {
        (f.max(0.0) / (self.modulus() * self.area())).powf(1.0 / self.n)
    }

    /// Unloading/reloading modulus at the deepest sinkage z_max (Wong), Pa/m.
    pub fn unloading_modulus(&self, z_max: f64) -> f64 {
        (self.k_0 + self.a_u * z_max) * 1e3
    }

    /// Static plate force at sinkage z after the deepest sinkage z_max, N.
    pub fn force(&self, z: f64, z_max: f64) -> f64 {
        if z >= z_max {
            return self.loading_force(z);
        }
        let p_max = self.modulus() * z_max.powf(self.n);
        (p_max - self.unloading_modulus(z_max) * (z_max - z)).max(0.0) * self.area()
    }
}

impl Foam {
    /// Static force at compression z, N.
    pub fn force(&self, z: f64) -> f64 {
        let z = z.max(0.0);
        let z_p = self.plateau_force / self.stiffness;
        let z_d = self.densification * self.thickness;
        if z <= z_p {
            self.stiffness * z
        } else if z <= z_d {
            self.plateau_force + self.plateau_stiffness * (z - z_p)
        } else {
            self.plateau_force
                + self.plateau_stiffness * (z_d - z_p).max(0.0)
                + self.dense_stiffness * (z - z_d)
        }
    }
}

#[derive(Debug, Clone, Copy, Default, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Materials {
    pub hard: Hard,
    pub foam: Foam,
    pub soil: Soil,
    /// Tangential stick spring-damper shared by all materials.
    pub stick: Stick,
}

#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Stick {
    #[schemars(range(max = 1e10), extend("exclusiveMinimum" = 0, "x-unit" = "N/m"))]
    pub stiffness: f64,
    #[schemars(range(min = 0, max = 1e8), extend("x-unit" = "N s/m"))]
    pub damping: f64,
}

impl Default for Stick {
    fn default() -> Self {
        Stick {
            stiffness: 1.0e6,
            damping: 2.0e4,
        }
    }
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct GroundFile {
    material: MaterialKind,
    /// Height of the plane at the world origin, m.
    #[serde(default)]
    #[schemars(range(min = -1e4, max = 1e4), extend("x-unit" = "m"))]
    height: f64,
    /// Steepest slope of the plane, degrees, and the heading it rises towards (0 = +x).
    #[serde(default)]
    #[schemars(range(min = 0), extend("exclusiveMaximum" = 45, "x-unit" = "deg"))]
    slope_deg: f64,
    #[serde(default)]
    #[schemars(range(min = -360, max = 360), extend("x-unit" = "deg"))]
    uphill_deg: f64,
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct PatchFile {
    material: MaterialKind,
    /// World x and y ranges [min, max], m.
    #[schemars(extend("items" = {"type": "number", "minimum": -100000.0, "maximum": 100000.0, "x-unit": "m"}))]
    x: [f64; 2],
    #[schemars(extend("items" = {"type": "number", "minimum": -100000.0, "maximum": 100000.0, "x-unit": "m"}))]
    y: [f64; 2],
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct ObstacleFile {
    /// What the vision module would call it: boulder, trunk, person, car, box.
    class: ObstacleClass,
    /// Footprint centre (x, y) on the plane, m.
    #[schemars(extend("items" = {"type": "number", "minimum": -100000.0, "maximum": 100000.0, "x-unit": "m"}))]
    center: [f64; 2],
    /// Length (x), width (y), height above the plane at the centre, m.
    #[schemars(extend("items" = {"type": "number", "exclusiveMinimum": 0.0, "maximum": 100.0, "x-unit": "m"}))]
    size: [f64; 3],
    #[serde(default = "hard")]
    material: MaterialKind,
}

fn hard() -> MaterialKind {
    MaterialKind::Hard
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct StepFile {
    /// The step's edge, world x, m; the raised part runs from here for `length`.
    #[schemars(range(min = -1e5, max = 1e5), extend("x-unit" = "m"))]
    x: f64,
    /// Rise above the plane, m (negative: a trench is not modelled; refused).
    #[schemars(range(max = 10), extend("exclusiveMinimum" = 0, "x-unit" = "m"))]
    height: f64,
    #[serde(default = "long")]
    #[schemars(range(max = 1e5), extend("exclusiveMinimum" = 0, "x-unit" = "m"))]
    length: f64,
    /// World y range [min, max], m (default: the whole width).
    #[serde(default = "wide")]
    #[schemars(extend("items" = {"type": "number", "minimum": -100000.0, "maximum": 100000.0, "x-unit": "m"}))]
    y: [f64; 2],
    #[serde(default = "hard")]
    material: MaterialKind,
}

fn long() -> f64 {
    100.0
}
fn wide() -> [f64; 2] {
    [-50.0, 50.0]
}

#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum ObstacleClass {
    Boulder,
    Trunk,
    Person,
    Car,
    Box,
    Step,
}

impl ObstacleClass {
    pub fn code(self) -> u8 {
        self as u8 + 1
    }
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct TerrainFile {
    name: String,
    ground: GroundFile,
    #[serde(default)]
    materials: Materials,
    #[serde(default)]
    patch: Vec<PatchFile>,
    #[serde(default)]
    obstacle: Vec<ObstacleFile>,
    #[serde(default)]
    step: Vec<StepFile>,
}

#[derive(Debug, Clone, Copy)]
pub struct Patch {
    pub material: MaterialKind,
    pub x: [f64; 2],
    pub y: [f64; 2],
}

/// An axis-aligned box standing on the plane (obstacles and steps).
#[derive(Debug, Clone, Copy)]
pub struct Block {
    pub class: ObstacleClass,
    pub min: Vector2<f64>,
    pub max: Vector2<f64>,
    /// World height of the top face, m.
    pub top: f64,
    pub material: MaterialKind,
}

impl Block {
    pub fn center(&self) -> Vector2<f64> {
        (self.min + self.max) / 2.0
    }
}

/// Where a point is inside the terrain: depth along the outward normal, and the material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Probe {
    pub depth: f64,
    pub normal: Vector3<f64>,
    pub material: MaterialKind,
}

#[derive(Debug, Clone)]
pub struct Terrain {
    pub name: String,
    pub materials: Materials,
    pub base: MaterialKind,
    height: f64,
    /// Unit normal of the base plane, pointing up.
    pub normal: Vector3<f64>,
    /// dz/dx and dz/dy of the base plane.
    grad: Vector2<f64>,
    pub patches: Vec<Patch>,
    pub blocks: Vec<Block>,
}

/// A flat hard floor with the default materials.
impl Default for Terrain {
    fn default() -> Self {
        Terrain::from_str(
            "flat",
            "name = \"flat hard\"\n[ground]\nmaterial = \"hard\"\n",
        )
        .expect("built-in terrain")
    }
}

/// The terrain file's JSON Schema, made once: its ranges ([`declared`]) and its keys.
pub fn schema() -> &'static serde_json::Value {
    static SCHEMA: std::sync::OnceLock<serde_json::Value> = std::sync::OnceLock::new();
    SCHEMA.get_or_init(declared::schema_of::<TerrainFile>)
}

impl Terrain {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let (file, text) = tomlfile::load::<TerrainFile>(path)?;
        Self::from_file(&path.display().to_string(), &text, file)
    }

    pub fn from_str(name: &str, text: &str) -> Result<Self, ConfigError> {
        let file = tomlfile::parse::<TerrainFile>(name, text)?;
        Self::from_file(name, text, file)
    }

    fn from_file(name: &str, text: &str, f: TerrainFile) -> Result<Self, ConfigError> {
        let bad = |key: &str, msg: &str| ConfigError::key(name, text, key, msg);
        let bad_in = |array: &str, i: usize, key: &str, msg: &str| {
            ConfigError::key_in(name, text, array, i, key, msg)
        };
        declared::check(name, text, &f, schema())?;
        check_materials(&f.materials, &bad)?;
        let g = &f.ground;
        let (s, h) = (g.slope_deg.to_radians(), g.uphill_deg.to_radians());
        let grad = Vector2::new(h.cos(), h.sin()) * s.tan();
        let normal = Vector3::new(-grad.x, -grad.y, 1.0).normalize();
        let mut t = Terrain {
            name: f.name.clone(),
            materials: f.materials,
            base: g.material,
            height: g.height,
            normal,
            grad,
            patches: Vec::new(),
            blocks: Vec::new(),
        };
        for (i, p) in f.patch.iter().enumerate() {
            if !(p.x[0] < p.x[1]) || !(p.y[0] < p.y[1]) {
                return Err(bad_in(
                    "patch",
                    i,
                    "patch.x",
                    "ranges must be [min, max] with min < max",
                ));
            }
            t.patches.push(Patch {
                material: p.material,
                x: p.x,
                y: p.y,
            });
        }
        for o in &f.obstacle {
            let c = Vector2::from(o.center);
            let half = Vector2::new(o.size[0], o.size[1]) / 2.0;
            t.blocks.push(Block {
                class: o.class,
                min: c - half,
                max: c + half,
                top: t.plane_height(c.x, c.y) + o.size[2],
                material: o.material,
            });
        }
        for (i, s) in f.step.iter().enumerate() {
            if !(s.y[0] < s.y[1]) {
                return Err(bad_in(
                    "step",
                    i,
                    "step.y",
                    "must be [min, max] with min < max",
                ));
            }
            let min = Vector2::new(s.x, s.y[0]);
            let max = Vector2::new(s.x + s.length, s.y[1]);
            let c = (min + max) / 2.0;
            t.blocks.push(Block {
                class: ObstacleClass::Step,
                min,
                max,
                top: t.plane_height(s.x, c.y) + s.height,
                material: s.material,
            });
        }
        Ok(t)
    }

    /// Height of the base plane at (x, y), m.
    pub fn plane_height(&self, x: f64, y: f64) -> f64 {
        self.height + self.grad.x * x + self.grad.y * y
    }

    /// Height of the terrain surface (plane or block top) at (x, y), m.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let mut h = self.plane_height(x, y);
        for b in &self.blocks {
            if x >= b.min.x && x <= b.max.x && y >= b.min.y && y <= b.max.y {
                h = h.max(b.top);
            }
        }
        h
    }

    /// Material of the plane's surface at (x, y).
    pub fn material_at(&self, x: f64, y: f64) -> MaterialKind {
        self.patches
            .iter()
            .rev()
            .find(|p| x >= p.x[0] && x <= p.x[1] && y >= p.y[0] && y <= p.y[1])
            .map_or(self.base, |p| p.material)
    }

    /// Steepest slope of the base plane, rad.
    pub fn slope(&self) -> f64 {
        self.normal.z.acos()
    }

    /// How deep `p` is inside the terrain, `None` when it is above it.
    pub fn probe(&self, p: &Vector3<f64>) -> Option<Probe> {
        let ground = self.plane_height(p.x, p.y);
        for b in &self.blocks {
            if p.x > b.min.x && p.x < b.max.x && p.y > b.min.y && p.y < b.max.y {
                if p.z >= b.top || p.z < ground {
                    continue;
                }
                // nearest face of the top and the four sides
                let faces = [
                    (b.top - p.z, Vector3::z()),
                    (p.x - b.min.x, -Vector3::x()),
                    (b.max.x - p.x, Vector3::x()),
                    (p.y - b.min.y, -Vector3::y()),
                    (b.max.y - p.y, Vector3::y()),
                ];
                let (depth, normal) = faces
                    .into_iter()
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .expect("five faces");
                return Some(Probe {
                    depth,
                    normal,
                    material: b.material,
                });
            }
        }
        let depth = (ground - p.z) * self.normal.z;
        (depth > 0.0).then(|| Probe {
            depth,
            normal: self.normal,
            material: self.material_at(p.x, p.y),
        })
    }

    pub fn friction(&self, m: MaterialKind) -> f64 {
        match m {
            MaterialKind::Hard => self.materials.hard.friction,
            MaterialKind::Foam => self.materials.foam.friction,
            MaterialKind::Soil => self.materials.soil.friction,
        }
    }

    /// Largest tangential force under normal force `f_n`, N: Coulomb's mu F_n on hard ground
    /// and foam; on soil the plate's Mohr-Coulomb limit c A + tan phi F_n (Wong, Theory of
    /// Ground Vehicles, ch. 2, shear strength), while the plate presses.
    pub fn friction_limit(&self, m: MaterialKind, f_n: f64) -> f64 {
        if f_n <= 0.0 {
            return 0.0;
        }
        let s = &self.materials.soil;
        let cohesion = if m == MaterialKind::Soil {
            s.cohesion * 1e3 * s.area()
        } else {
            0.0
        };
        cohesion + self.friction(m) * f_n
    }
}

/// What joins two materials' values (each one's range is declared on its field).
fn check_materials(
    m: &Materials,
    bad: &dyn Fn(&str, &str) -> ConfigError,
) -> Result<(), ConfigError> {
    if !(m.soil.k_c / m.soil.foot_radius + m.soil.k_phi > 0.0) {
        return Err(bad(
            "materials.soil.k_phi",
            "k_c / b + k_phi must be positive",
        ));
    }
    if !(m.soil.k_0 + m.soil.a_u > 0.0) {
        return Err(bad("materials.soil.a_u", "k_0 + A_u must be positive"));
    }
    Ok(())
}

/// Ruts left in soil: where a foot pressed and how deep, so a foot that steps into the same
/// place reloads along the steeper line. Fixed capacity, oldest overwritten; never allocates.
#[derive(Debug, Clone)]
pub struct Ruts {
    items: [(Vector2<f64>, f64); RUTS],
    len: usize,
    next: usize,
}

const RUTS: usize = 128;

impl Default for Ruts {
    fn default() -> Self {
        Ruts {
            items: [(Vector2::zeros(), 0.0); RUTS],
            len: 0,
            next: 0,
        }
    }
}

impl Ruts {
    pub fn push(&mut self, at: Vector2<f64>, z_max: f64) {
        self.items[self.next] = (at, z_max);
        self.next = (self.next + 1) % RUTS;
        self.len = (self.len + 1).min(RUTS);
    }

    /// Deepest rut whose centre lies within `radius` of `at`, and forgets it (the foot in it
    /// now carries it).
    pub fn take(&mut self, at: Vector2<f64>, radius: f64) -> f64 {
        let mut best: Option<usize> = None;
        for i in 0..self.len {
            let (c, z) = self.items[i];
            if (c - at).norm() <= radius && best.is_none_or(|b| z > self.items[b].1) {
                best = Some(i);
            }
        }
        match best {
            Some(i) => {
                let z = self.items[i].1;
                self.items[i].1 = 0.0;
                z
            }
            None => 0.0,
        }
    }
}

/// One compliant contact point (a foot or a torso corner) and its memory.
#[derive(Debug, Clone, Copy, Default)]
pub struct Contact {
    anchor: Option<Vector3<f64>>,
    /// Deepest sinkage of this soil contact, m.
    z_max: f64,
    soil: bool,
    /// Sinkage (depth below the undisturbed surface) of the last evaluation, m.
    pub depth: f64,
    pub material: Option<MaterialKind>,
}

impl Contact {
    /// Contact force on the point at `p` moving with `v` (world frame), N.
    pub fn force(
        &mut self,
        t: &Terrain,
        ruts: &mut Ruts,
        p: &Vector3<f64>,
        v: &Vector3<f64>,
    ) -> Vector3<f64> {
        let Some(probe) = t.probe(p) else {
            self.leave(ruts);
            return Vector3::zeros();
        };
        let n = probe.normal;
        let z = probe.depth;
        let rate = -v.dot(&n); // penetration rate
        let m = &t.materials;
        let fn_ = match probe.material {
            MaterialKind::Hard => m.hard.stiffness * z + m.hard.damping * rate,
            MaterialKind::Foam => m.foam.force(z) + m.foam.damping * rate,
            MaterialKind::Soil => {
                if !self.soil {
                    self.soil = true;
                    self.z_max = ruts.take(p.xy(), m.soil.foot_radius);
                }
                let f = m.soil.force(z, self.z_max);
                self.z_max = self.z_max.max(z);
                if f > 0.0 {
                    f + m.soil.damping * rate
                } else {
                    0.0
                }
            }
        }
        .max(0.0);
        if probe.material != MaterialKind::Soil && self.soil {
            self.leave(ruts);
        }
        self.depth = z;
        self.material = Some(probe.material);
        let anchor = *self.anchor.get_or_insert(*p);
        let d = p - anchor;
        let d_t = d - n * n.dot(&d);
        let v_t = v - n * n.dot(v);
        let mut ft = -m.stick.stiffness * d_t - m.stick.damping * v_t;
        let limit = t.friction_limit(probe.material, fn_);
        let norm = ft.norm();
        if norm > limit {
            // slip: Coulomb limit, the anchor follows the point
            ft *= if norm > 0.0 { limit / norm } else { 0.0 };
            self.anchor = Some(p + ft / m.stick.stiffness);
        }
        n * fn_ + ft
    }

    fn leave(&mut self, ruts: &mut Ruts) {
        if self.soil {
            if let Some(a) = self.anchor {
                ruts.push(a.xy(), self.z_max);
            }
        }
        *self = Contact::default();
    }

    /// Deepest sinkage of the current soil contact, m.
    pub fn z_max(&self) -> f64 {
        self.z_max
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b}");
    }

    /// A terrain file that writes every key: a patch, an obstacle and a step, every
    /// material and every default written out.
    fn every_key() -> String {
        let text = r#"
name = "every key"
[ground]
material = "hard"
slope_deg = 5.0
[[patch]]
material = "foam"
x = [1.0, 2.0]
y = [-1.0, 1.0]
[[obstacle]]
class = "boulder"
center = [5.0, 0.0]
size = [1.0, 1.0, 0.5]
[[step]]
x = 8.0
height = 0.2
"#;
        let f: TerrainFile = tomlfile::parse("every-key.toml", text).unwrap();
        toml::to_string(&f).unwrap()
    }

    /// Each range declared on the terrain file's fields is enforced: a value just outside it
    /// is refused naming its key and the range.
    #[test]
    fn every_declared_range_is_enforced_by_the_loader() {
        let base = every_key();
        Terrain::from_str("every-key.toml", &base).unwrap();
        let load = |text: &str| {
            Terrain::from_str("t.toml", text)
                .map(|_| ())
                .map_err(|e| e.to_string())
        };
        let (n, wrong) = declared::unenforced(schema(), &base, load);
        assert!(n > 30, "{n} leaves");
        assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    }

    /// docs/configuration.md's terrain table: every key exists, its range, unit and default
    /// are the declared ones, and every declared range has a row.
    #[test]
    fn docs_configuration_matches_the_terrain_files_declared_ranges() {
        let page = include_str!("../../docs/configuration.md");
        let rows = declared::doc::rows(page, "## Terrain files");
        assert!(rows.len() > 35, "{} rows found", rows.len());
        let wrong = declared::doc::problems(&rows, schema());
        assert!(
            wrong.is_empty(),
            "docs/configuration.md against the terrain file:\n{}",
            wrong.join("\n")
        );
    }

    /// The shipped dry sand (Wong's dry sand: n 1.1, k_c 0.99, k_phi 1528.43) under a 0.15 m
    /// plate: (0.99 / 0.15 + 1528.43) kN/m^3.1 = 1535.03 kPa/m^1.1, A = 0.0706858 m^2, so
    /// F = 1535030 z^1.1 A: 684.6 N at 10 mm, 1467.5 N at 20 mm, 4020.8 N at 50 mm, 8618.8 N at
    /// 100 mm; a sixth of the robot's weight (5804.25 N) sinks a foot 69.81 mm.
    #[test]
    fn dry_sand_plate_sinkage_by_hand() {
        for file in ["flat-sand.toml", "hillside-sand-10.toml"] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../terrain")
                .join(file);
            let t = Terrain::load(&path).unwrap();
            let s = t.materials.soil;
            assert_eq!(t.base, MaterialKind::Soil, "{file}");
            for (z, f) in [
                (0.01, 684.619),
                (0.02, 1467.514),
                (0.05, 4020.835),
                (0.1, 8618.849),
            ] {
                close(s.loading_force(z), f, 0.01);
                close(s.force(z, z), f, 0.01);
            }
            close(s.bekker_sinkage(5804.25), 0.069_808, 1e-6);
            close(s.friction, 28f64.to_radians().tan(), 0.002);
            close(s.cohesion, 1.04, 1e-12);
        }
    }

    /// The clayey soil's plate holds c A + tan phi F_n (Wong's row: c 4.14 kPa, phi 13 deg):
    /// c A = 4140 x 0.0706858 = 292.64 N; at 6 kN 292.64 + 6000 tan 13 deg = 1677.85 N, an
    /// effective 0.2796; at 10 kN 2601.3 N (0.2601); unloaded, nothing. Hard ground and foam
    /// stay Coulomb's mu F_n.
    #[test]
    fn clay_plate_shear_limit_by_hand() {
        for file in [
            "hillside-soil-10.toml",
            "hillside-soil-14.toml",
            "soil-patch.toml",
        ] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../terrain")
                .join(file);
            let t = Terrain::load(&path).unwrap();
            close(t.materials.soil.friction, 13f64.to_radians().tan(), 5e-4);
            close(t.friction_limit(MaterialKind::Soil, 6000.0), 1677.85, 3.0);
            close(t.friction_limit(MaterialKind::Soil, 10_000.0), 2601.3, 5.0);
            assert_eq!(t.friction_limit(MaterialKind::Soil, 0.0), 0.0);
            let mu = t.materials.hard.friction;
            close(
                t.friction_limit(MaterialKind::Hard, 6000.0),
                mu * 6000.0,
                1e-9,
            );
        }
        let d = Soil::default();
        close(d.friction, CLAY_TAN_PHI, 1e-15);
        close(CLAY_TAN_PHI, 13f64.to_radians().tan(), 1e-15);
        close(d.cohesion, 4.14, 1e-15);
    }

    #[test]
    fn bekker_by_hand() {
        let s = Soil::default();
        // (13.19 / 0.15 + 692.15) kN/m^2.5 = 780.083 kPa/m^0.5; A = pi 0.15^2 = 0.0706858 m^2
        // 10 kN -> p = 141.471 kPa -> z = (141.471 / 780.083)^2 = 0.0328891 m
        close(s.bekker_sinkage(10_000.0), 0.032_889, 1e-6);
        close(s.loading_force(0.032_889_1), 10_000.0, 0.1);
        // unloading from there: k_u = (1e4 + 1e6 * 0.0328891) kPa/m = 42889.1 kPa/m
        close(s.unloading_modulus(0.032_889_1), 4.288_91e7, 10.0);
        // back by 1 mm: p = 141471 - 42889 = 98582 Pa -> 6968.4 N
        close(s.force(0.031_889_1, 0.032_889_1), 6968.4, 1.0);
        // rebound: the rut stays 32.889 - 141471 / 4.28891e7 = 29.59 mm deep
        assert_eq!(s.force(0.0295, 0.032_889_1), 0.0);
    }

    #[test]
    fn foam_is_elastic_then_a_plateau() {
        let f = Foam::default();
        close(f.force(0.02), 2000.0, 1e-9); // 1e5 N/m x 20 mm
        close(f.force(0.04), 4000.0, 1e-9); // plateau starts at 4 kN / 1e5 = 40 mm
        close(f.force(0.14), 6000.0, 1e-9); // 4 kN + 2e4 x 0.1
        close(f.force(0.25), 8000.0 + 5e6 * 0.01, 1e-6); // densified after 0.24 m
    }

    #[test]
    fn slope_and_normal() {
        let t = Terrain::from_str(
            "t.toml",
            "name = \"h\"\n[ground]\nmaterial = \"soil\"\nslope_deg = 10.0\nuphill_deg = 90.0\n",
        )
        .unwrap();
        close(t.plane_height(0.0, 1.0), 10f64.to_radians().tan(), 1e-12);
        close(t.plane_height(5.0, 0.0), 0.0, 1e-12);
        close(t.slope().to_degrees(), 10.0, 1e-9);
        let p = t.probe(&Vector3::new(0.0, 1.0, 0.0)).unwrap();
        // 0.17633 m below the plane vertically, 0.17633 cos 10 = 0.17365 along the normal
        close(p.depth, 10f64.to_radians().sin(), 1e-12);
        assert_eq!(p.material, MaterialKind::Soil);
    }

    #[test]
    fn blocks_and_patches() {
        let t = Terrain::from_str(
            "t.toml",
            "name = \"c\"\n[ground]\nmaterial = \"hard\"\n\
             [[patch]]\nmaterial = \"foam\"\nx = [1.0, 2.0]\ny = [-1.0, 1.0]\n\
             [[obstacle]]\nclass = \"boulder\"\ncenter = [5.0, 0.0]\nsize = [1.0, 1.0, 0.5]\n\
             [[step]]\nx = 10.0\nheight = 0.2\n",
        )
        .unwrap();
        assert_eq!(t.material_at(1.5, 0.0), MaterialKind::Foam);
        assert_eq!(t.material_at(0.5, 0.0), MaterialKind::Hard);
        assert_eq!(t.height(5.0, 0.0), 0.5);
        assert_eq!(t.height(12.0, 3.0), 0.2);
        assert_eq!(t.height(8.0, 0.0), 0.0);
        // near the boulder's -x face, low: pushed out along -x
        let p = t.probe(&Vector3::new(4.52, 0.0, 0.1)).unwrap();
        close(p.depth, 0.02, 1e-12);
        assert_eq!(p.normal, -Vector3::x());
        // on top of it
        let p = t.probe(&Vector3::new(5.0, 0.1, 0.49)).unwrap();
        close(p.depth, 0.01, 1e-12);
        assert_eq!(p.normal, Vector3::z());
        assert!(t.probe(&Vector3::new(5.0, 0.0, 0.51)).is_none());
    }

    /// Plate-load test: a 50 kg plate on one soil contact, pressed by a load that ramps up
    /// over 2 s and then holds (quasi-static, as Bekker's plate tests).
    fn settle(c: &mut Contact, t: &Terrain, ruts: &mut Ruts, load: f64) -> (f64, f64) {
        let (mass, dt) = (50.0, 1e-4);
        let (mut z, mut v) = (0.0005, 0.0);
        let mut touch = None;
        for i in 0..40_000 {
            let p = Vector3::new(2.0, 1.0, z);
            let f = c.force(t, ruts, &p, &Vector3::new(0.0, 0.0, v));
            if f.z > 0.0 && touch.is_none() {
                touch = Some(-z);
            }
            let push = load * (i as f64 / 20_000.0).min(1.0);
            v += ((f.z - push) / mass - 9.81) * dt;
            z += v * dt;
        }
        (-z, touch.unwrap_or(0.0))
    }

    #[test]
    fn plate_sinks_as_bekker_says_and_less_on_reloading() {
        // the shipped hillside's soil parameters, on level ground
        let mut t = Terrain::from_str(
            "hillside-soil-10.toml",
            include_str!("../../terrain/hillside-soil-10.toml"),
        )
        .unwrap();
        (t.normal, t.grad) = (Vector3::z(), Vector2::zeros());
        let soil = t.materials.soil;
        let mut ruts = Ruts::default();
        let mut c = Contact::default();
        let load = 10_000.0;
        let (z1, _) = settle(&mut c, &t, &mut ruts, load);
        let bekker = soil.bekker_sinkage(load + 50.0 * 9.81);
        assert!((z1 / bekker - 1.0).abs() < 0.02, "{z1} vs Bekker {bekker}");
        // lift the plate out: the rut stays
        let above = Vector3::new(2.0, 1.0, 1.0);
        assert_eq!(
            c.force(&t, &mut ruts, &above, &Vector3::zeros()),
            Vector3::zeros()
        );
        // the same load again at the same place: it meets the rut bottom and sinks less
        let mut c = Contact::default();
        let (z2, touch) = settle(&mut c, &t, &mut ruts, load);
        let second = z2 - touch;
        assert!(touch > 0.8 * z1, "the rut is {touch} m deep after {z1} m");
        assert!(
            second < 0.3 * z1,
            "second loading sank {second} m, first {z1} m"
        );
        assert!((z2 / z1 - 1.0).abs() < 0.02);
    }

    #[test]
    fn ruts_stay_and_are_found_again() {
        let mut r = Ruts::default();
        r.push(Vector2::new(1.0, 1.0), 0.03);
        assert_eq!(r.take(Vector2::new(3.0, 1.0), 0.15), 0.0);
        assert_eq!(r.take(Vector2::new(1.1, 1.0), 0.15), 0.03);
        assert_eq!(r.take(Vector2::new(1.1, 1.0), 0.15), 0.0);
    }

    #[test]
    fn bad_terrain_names_file_line_and_key() {
        let e = Terrain::from_str(
            "hill.toml",
            "name = \"h\"\n[ground]\nmaterial = \"soil\"\nslope_deg = 60.0\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("hill.toml:4") && e.contains("slope_deg"), "{e}");
        let e = Terrain::from_str("t.toml", "name = \"h\"\n[ground]\nmaterial = \"mud\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.toml:3") && e.contains("material"), "{e}");
        let e = Terrain::from_str(
            "t.toml",
            "name = \"h\"\n[ground]\nmaterial = \"soil\"\n[materials.soil]\nn = -1.0\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("t.toml:5") && e.contains("materials.soil.n"),
            "{e}"
        );
    }
}

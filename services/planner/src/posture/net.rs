//! The posture network and its weights file.

use super::*;

/// Hidden units the network may have.
pub const MAX_HIDDEN: usize = 32;

/// A 2 x H x 3 network, tanh hidden layer, linear output: (slope pitch, slope roll) scaled to
/// [-1, 1] over its trained range -> (height, pitch - slope pitch, roll - slope roll) scaled
/// likewise. The weights file is TOML, written by `hexmesh posture-train`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetFile {
    /// What the network was trained on (for the reader; checked: the ranges and the gait).
    pub trained: String,
    /// The gait whose strides it was trained on: `four-leg` or `tripod`.
    pub gait: String,
    /// Trained slope range: pitch and roll, deg (symmetric).
    pub pitch_range_deg: f64,
    pub roll_range_deg: f64,
    /// Output scaling: height centre and half range, m; attitude half range, deg.
    pub height_mid: f64,
    pub height_half: f64,
    pub tilt_half_deg: f64,
    pub hidden: usize,
    /// w1[hidden][2], b1[hidden], w2[3][hidden], b2[3], rows flattened.
    pub w1: Vec<f64>,
    pub b1: Vec<f64>,
    pub w2: Vec<f64>,
    pub b2: Vec<f64>,
    /// Training and test fit (RMS over the samples): height m, attitude deg.
    pub fit_height_m: f64,
    pub fit_tilt_deg: f64,
}

/// The network ready to evaluate, without allocation.
#[derive(Debug, Clone, Copy)]
pub struct Net {
    pub gait: GaitKind,
    pub pitch_range: f64,
    pub roll_range: f64,
    pub(crate) height_mid: f64,
    pub(crate) height_half: f64,
    pub(crate) tilt_half: f64,
    pub(crate) hidden: usize,
    pub(crate) w1: [[f64; 2]; MAX_HIDDEN],
    pub(crate) b1: [f64; MAX_HIDDEN],
    pub(crate) w2: [[f64; MAX_HIDDEN]; 3],
    pub(crate) b2: [f64; 3],
}

#[derive(Debug, thiserror::Error)]
pub enum NetError {
    #[error("{path}: {msg}")]
    Bad { path: String, msg: String },
}

impl Net {
    pub fn from_file(f: &NetFile, path: &str) -> Result<Self, NetError> {
        let bad = |msg: String| NetError::Bad {
            path: path.into(),
            msg,
        };
        let h = f.hidden;
        if h == 0 || h > MAX_HIDDEN {
            return Err(bad(format!("hidden = {h}: 1 to {MAX_HIDDEN}")));
        }
        for (name, v, n) in [
            ("w1", &f.w1, 2 * h),
            ("b1", &f.b1, h),
            ("w2", &f.w2, 3 * h),
            ("b2", &f.b2, 3),
        ] {
            if v.len() != n {
                return Err(bad(format!(
                    "{name} has {} values, hidden = {h} needs {n}",
                    v.len()
                )));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(bad(format!("{name} holds a value that is not finite")));
            }
        }
        let pos = [
            f.pitch_range_deg,
            f.roll_range_deg,
            f.height_half,
            f.tilt_half_deg,
        ];
        if pos.iter().any(|v| !(*v > 0.0 && v.is_finite())) || !f.height_mid.is_finite() {
            return Err(bad("ranges and scales must be positive".into()));
        }
        let gait = match f.gait.as_str() {
            "four-leg" => GaitKind::FourLeg,
            "tripod" => GaitKind::Tripod,
            g => return Err(bad(format!("gait = {g:?}: four-leg or tripod"))),
        };
        let mut n = Net {
            gait,
            pitch_range: f.pitch_range_deg.to_radians(),
            roll_range: f.roll_range_deg.to_radians(),
            height_mid: f.height_mid,
            height_half: f.height_half,
            tilt_half: f.tilt_half_deg.to_radians(),
            hidden: h,
            w1: [[0.0; 2]; MAX_HIDDEN],
            b1: [0.0; MAX_HIDDEN],
            w2: [[0.0; MAX_HIDDEN]; 3],
            b2: [0.0; 3],
        };
        for i in 0..h {
            n.w1[i] = [f.w1[2 * i], f.w1[2 * i + 1]];
            n.b1[i] = f.b1[i];
            for o in 0..3 {
                n.w2[o][i] = f.w2[o * h + i];
            }
        }
        n.b2 = [f.b2[0], f.b2[1], f.b2[2]];
        Ok(n)
    }

    pub fn load(path: &std::path::Path) -> Result<Self, NetError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| NetError::Bad {
            path: name.clone(),
            msg: e.to_string(),
        })?;
        let f: NetFile = toml::from_str(&text).map_err(|e| NetError::Bad {
            path: name.clone(),
            msg: e.to_string(),
        })?;
        Self::from_file(&f, &name)
    }

    pub fn in_range(&self, s: &Slope) -> bool {
        s.pitch.abs() <= self.pitch_range && s.roll.abs() <= self.roll_range
    }

    /// Scaled inputs.
    pub fn inputs(&self, s: &Slope) -> [f64; 2] {
        [s.pitch / self.pitch_range, s.roll / self.roll_range]
    }

    /// Raw outputs for scaled inputs, and the hidden activations.
    pub fn forward(&self, x: [f64; 2], hidden: &mut [f64; MAX_HIDDEN]) -> [f64; 3] {
        let mut y = self.b2;
        for i in 0..self.hidden {
            let a = (self.w1[i][0] * x[0] + self.w1[i][1] * x[1] + self.b1[i]).tanh();
            hidden[i] = a;
            for (o, yo) in y.iter_mut().enumerate() {
                *yo += self.w2[o][i] * a;
            }
        }
        y
    }

    /// The posture for `slope` (inside the trained range), within the trained limits.
    pub fn eval(&self, s: &Slope) -> Posture {
        let y = self.forward(self.inputs(s), &mut [0.0; MAX_HIDDEN]);
        let y = y.map(|v| v.clamp(-1.0, 1.0));
        Posture {
            height: self.height_mid + self.height_half * y[0],
            pitch: s.pitch + self.tilt_half * y[1],
            roll: s.roll + self.tilt_half * y[2],
        }
    }
}

impl Net {
    /// The weights file for this network.
    pub fn to_file(&self, trained: String, fit_height_m: f64, fit_tilt_deg: f64) -> NetFile {
        let h = self.hidden;
        NetFile {
            trained,
            gait: match self.gait {
                GaitKind::Tripod => "tripod",
                _ => "four-leg",
            }
            .into(),
            pitch_range_deg: self.pitch_range.to_degrees(),
            roll_range_deg: self.roll_range.to_degrees(),
            height_mid: self.height_mid,
            height_half: self.height_half,
            tilt_half_deg: self.tilt_half.to_degrees(),
            hidden: h,
            w1: (0..h).flat_map(|i| self.w1[i]).collect(),
            b1: self.b1[..h].to_vec(),
            w2: (0..3).flat_map(|o| self.w2[o][..h].to_vec()).collect(),
            b2: self.b2.to_vec(),
            fit_height_m,
            fit_tilt_deg,
        }
    }
}

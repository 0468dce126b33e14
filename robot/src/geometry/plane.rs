//! Least-squares support plane z = a0 + a1 x + a2 y (paper eq. 4-5) and its exact slope.

use nalgebra::{Matrix3, Vector3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// a0, a1, a2 of eq. 4.
    pub a: [f64; 3],
    /// RMS residual, m.
    pub residual: f64,
}

/// Smallest spread of the support feet (least eigenvalue of their xy covariance, m^2) for a
/// plane to be defined; below it the feet are (nearly) collinear.
pub const MIN_SPREAD_M2: f64 = 1e-4;

/// eq. 5: (A^T A)^-1 A^T Z over the points; `None` for fewer than three or collinear points.
pub fn fit(points: &[Vector3<f64>]) -> Option<Plane> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    let nf = n as f64;
    let mean = points.iter().fold(Vector3::zeros(), |s, p| s + p) / nf;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p.x - mean.x, p.y - mean.y);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    let (sxx, sxy, syy) = (sxx / nf, sxy / nf, syy / nf);
    let tr = sxx + syy;
    let least = tr / 2.0 - ((sxx - syy).powi(2) / 4.0 + sxy * sxy).sqrt();
    if least < MIN_SPREAD_M2 {
        return None;
    }
    let mut ata = Matrix3::zeros();
    let mut atz = Vector3::zeros();
    for p in points {
        let row = Vector3::new(1.0, p.x, p.y);
        ata += row * row.transpose();
        atz += row * p.z;
    }
    let a = ata.lu().solve(&atz)?;
    let rss: f64 = points
        .iter()
        .map(|p| (z_at(&[a[0], a[1], a[2]], p.x, p.y) - p.z).powi(2))
        .sum();
    Some(Plane {
        a: [a[0], a[1], a[2]],
        residual: (rss / nf).sqrt(),
    })
}

/// eq. 4: the plane's height at (x, y).
pub fn z_at(a: &[f64; 3], x: f64, y: f64) -> f64 {
    a[0] + a[1] * x + a[2] * y
}

impl Plane {
    /// Unit normal pointing up.
    pub fn normal(&self) -> Vector3<f64> {
        Vector3::new(-self.a[1], -self.a[2], 1.0).normalize()
    }

    /// Signed distance of a point above the plane, along its normal, m.
    pub fn height_of(&self, p: &Vector3<f64>) -> f64 {
        (p.z - self.a[0] - self.a[1] * p.x - self.a[2] * p.y)
            / (1.0 + self.a[1].powi(2) + self.a[2].powi(2)).sqrt()
    }

    /// The torso pitch and roll (eq. 2 convention, R = Ry(pitch) Rx(roll)) that make the torso
    /// parallel to the plane. Exact for any a1, a2; eq. 6's arctan of one coefficient agrees
    /// only when the other is zero.
    pub fn slope(&self) -> (f64, f64) {
        let n = self.normal();
        (n.x.atan2(n.z), (-n.y).asin())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(f: impl Fn(f64, f64) -> f64) -> Vec<Vector3<f64>> {
        [
            (1.8, 1.4),
            (0.0, 1.8),
            (-1.8, 1.4),
            (1.8, -1.4),
            (-1.8, -1.4),
        ]
        .iter()
        .map(|&(x, y)| Vector3::new(x, y, f(x, y)))
        .collect()
    }

    #[test]
    fn known_plane_is_recovered_exactly() {
        // known answer 1: z = 0.1 x + 0.2 y -> a0 = 0, a1 = 0.1, a2 = 0.2
        let p = fit(&pts(|x, y| 0.1 * x + 0.2 * y)).unwrap();
        assert!(
            p.a[0].abs() < 1e-12 && (p.a[1] - 0.1).abs() < 1e-12 && (p.a[2] - 0.2).abs() < 1e-12
        );
        assert!(p.residual < 1e-12);
    }

    #[test]
    fn slope_is_exact_in_both_directions() {
        // a plane rising 10 deg along +x: a torso parallel to it pitches by -10 deg (nose up)
        let p = fit(&pts(|x, _| x * 10f64.to_radians().tan())).unwrap();
        let (pitch, roll) = p.slope();
        assert!((pitch + 10f64.to_radians()).abs() < 1e-12 && roll.abs() < 1e-12);
        // rising along +y: roll such that Ry Rx z = n
        let p = fit(&pts(|_, y| y * 5f64.to_radians().tan())).unwrap();
        let (pitch, roll) = p.slope();
        assert!(pitch.abs() < 1e-12 && (roll - 5f64.to_radians()).abs() < 1e-12);
        // both: rotating z by the reported angles gives the normal
        let p = fit(&pts(|x, y| 0.1 * x + 0.2 * y)).unwrap();
        let (pitch, roll) = p.slope();
        let r = nalgebra::Rotation3::from_euler_angles(roll, pitch, 0.0);
        assert!((r * Vector3::z() - p.normal()).norm() < 1e-12);
    }

    #[test]
    fn degenerate_sets_are_refused() {
        let two = vec![Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0)];
        assert!(fit(&two).is_none());
        let line: Vec<_> = (0..4)
            .map(|i| Vector3::new(i as f64, 2.0 * i as f64, 0.3))
            .collect();
        assert!(fit(&line).is_none());
    }
}

//! Normalised energy stability margin (the paper's eq. 12-18, implemented as the standard NESM
//! of Hirose et al. 2001 and Garcia & Gonzalez de Santos 2002).
//!
//! For each edge of the support polygon (the convex hull of the support feet, seen from above),
//! the centre of mass G tips about the edge line. Rotating G about that axis, its highest point
//! lies at height `z_top = z_a + r_par.z + R * |z_perp|`, with `a` a point of the edge, `e` its
//! unit direction, `r = G - a`, `r_par = (r.e) e`, `R = |r - r_par|` and
//! `z_perp = z - (z.e) e`. The edge's margin is `h_i = z_top - z_G`, the height G must be
//! lifted to tip over that edge (energy m g h_i, normalised by m g). NESM = min_i h_i; an edge
//! with G's projection outside it counts negative. Frame B: world-aligned axes, gravity -z.

use nalgebra::Vector3;

pub const MAX_FEET: usize = 6;

/// The margin and the edge that sets it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Margin {
    /// Height, m; negative when the centre of mass is outside the support polygon.
    pub nesm: f64,
    /// Indices (into the given feet) of the critical edge's ends.
    pub edge: (usize, usize),
}

/// Convex hull of the feet in the xy plane, counter-clockwise (Andrew's monotone chain).
/// Returns the number of hull vertices written into `hull` (indices into `feet`).
pub fn hull_xy(feet: &[Vector3<f64>], hull: &mut [usize; 2 * MAX_FEET]) -> usize {
    let n = feet.len().min(MAX_FEET);
    let mut idx = [0usize; MAX_FEET];
    for (i, v) in idx.iter_mut().enumerate().take(n) {
        *v = i;
    }
    let order = &mut idx[..n];
    order.sort_unstable_by(|&a, &b| {
        (feet[a].x, feet[a].y)
            .partial_cmp(&(feet[b].x, feet[b].y))
            .unwrap_or(core::cmp::Ordering::Equal)
    });
    let cross = |o: usize, a: usize, b: usize| {
        (feet[a].x - feet[o].x) * (feet[b].y - feet[o].y)
            - (feet[a].y - feet[o].y) * (feet[b].x - feet[o].x)
    };
    let mut k = 0;
    for &p in order.iter() {
        while k >= 2 && cross(hull[k - 2], hull[k - 1], p) <= 0.0 {
            k -= 1;
        }
        hull[k] = p;
        k += 1;
    }
    let lower = k + 1;
    for &p in order.iter().rev().skip(1) {
        while k >= lower && cross(hull[k - 2], hull[k - 1], p) <= 0.0 {
            k -= 1;
        }
        hull[k] = p;
        k += 1;
    }
    k.saturating_sub(1) // the last point repeats the first
}

/// The tipping height of G about the edge a-b.
fn edge_height(a: &Vector3<f64>, b: &Vector3<f64>, g: &Vector3<f64>) -> f64 {
    let e = (b - a).normalize();
    let r = g - a;
    let r_par = e * r.dot(&e);
    let radius = (r - r_par).norm();
    let z = Vector3::z();
    let z_perp = (z - e * z.dot(&e)).norm();
    a.z + r_par.z + radius * z_perp - g.z
}

/// NESM of G over the support feet; `None` for fewer than three feet or a degenerate polygon.
pub fn nesm(feet: &[Vector3<f64>], g: &Vector3<f64>) -> Option<Margin> {
    let mut hull = [0usize; 2 * MAX_FEET];
    let n = hull_xy(feet, &mut hull);
    if n < 3 {
        return None;
    }
    let mut best: Option<Margin> = None;
    for i in 0..n {
        let (ia, ib) = (hull[i], hull[(i + 1) % n]);
        let (a, b) = (&feet[ia], &feet[ib]);
        // counter-clockwise hull: G inside lies to the left of every edge
        let side = (b.x - a.x) * (g.y - a.y) - (b.y - a.y) * (g.x - a.x);
        let h = edge_height(a, b, g);
        let h = if side >= 0.0 { h } else { -h };
        if best.is_none_or(|m| h < m.nesm) {
            best = Some(Margin {
                nesm: h,
                edge: (ia, ib),
            });
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    #[test]
    fn known_answer_flat_rectangle() {
        // known answer 2: rectangle (0,0) (1,0) (1,2) (0,2), COM (0.2, 0.7, 1.0)
        let feet = [
            v(0.0, 0.0, 0.0),
            v(1.0, 0.0, 0.0),
            v(1.0, 2.0, 0.0),
            v(0.0, 2.0, 0.0),
        ];
        let g = v(0.2, 0.7, 1.0);
        let h = |a: usize, b: usize| edge_height(&feet[a], &feet[b], &g);
        assert!((h(0, 1) - 0.220656).abs() < 1e-6);
        assert!((h(1, 2) - 0.280625).abs() < 1e-6);
        assert!((h(2, 3) - 0.640122).abs() < 1e-6);
        assert!((h(3, 0) - 0.019804).abs() < 1e-6);
        let m = nesm(&feet, &g).unwrap();
        assert!((m.nesm - (1.04f64.sqrt() - 1.0)).abs() < 1e-12);
        assert!(m.edge == (3, 0) || m.edge == (0, 3), "{:?}", m.edge);
    }

    #[test]
    fn order_of_feet_does_not_matter() {
        let feet = [
            v(1.0, 2.0, 0.0),
            v(0.0, 0.0, 0.0),
            v(0.0, 2.0, 0.0),
            v(1.0, 0.0, 0.0),
            v(0.5, 1.0, 0.0),
        ];
        let m = nesm(&feet, &v(0.2, 0.7, 1.0)).unwrap();
        assert!((m.nesm - (1.04f64.sqrt() - 1.0)).abs() < 1e-12);
    }

    #[test]
    fn tilted_polygon_uphill_edge_is_more_critical() {
        // square on a 20 deg slope rising along +x; COM above its centre
        let t = 20f64.to_radians().tan();
        let feet = [
            v(-1.0, -1.0, -t),
            v(1.0, -1.0, t),
            v(1.0, 1.0, t),
            v(-1.0, 1.0, -t),
        ];
        let g = v(0.0, 0.0, 1.0);
        let down = edge_height(&feet[3], &feet[0], &g); // low edge x = -1
        let up = edge_height(&feet[1], &feet[2], &g); // high edge x = +1
        assert!(down < up, "tipping downhill is easier: {down} {up}");
        // by hand: low edge at z = -t, G at horizontal distance 1, height 1 + t above it
        assert!((down - ((1.0 + (1.0 + t).powi(2)).sqrt() - (1.0 + t))).abs() < 1e-12);
        assert!((nesm(&feet, &g).unwrap().nesm - down).abs() < 1e-12);
    }

    #[test]
    fn outside_is_negative_and_degenerate_is_none() {
        let feet = [
            v(0.0, 0.0, 0.0),
            v(1.0, 0.0, 0.0),
            v(1.0, 2.0, 0.0),
            v(0.0, 2.0, 0.0),
        ];
        assert!(nesm(&feet, &v(-0.3, 1.0, 1.0)).unwrap().nesm < 0.0);
        let line = [v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(2.0, 0.0, 0.0)];
        assert!(nesm(&line, &v(0.5, 0.5, 1.0)).is_none());
        assert!(nesm(&feet[..2], &v(0.5, 0.5, 1.0)).is_none());
    }
}

//! Training the posture network on optimised postures (full-batch Adam).

use super::*;

/// Trains a network on (slope, optimum) pairs by full-batch Adam on the squared error of the
/// scaled outputs; deterministic for a seed.
/// What [`train`] fits: the trained slope range and output scales (rad, m), the network's size
/// and the optimiser's epochs and seed.
#[derive(Debug, Clone, Copy)]
pub struct TrainSpec {
    pub pitch_range: f64,
    pub roll_range: f64,
    pub height: [f64; 2],
    pub tilt_half: f64,
    pub hidden: usize,
    pub epochs: usize,
    pub seed: u64,
}

/// Trains a network on (slope, optimum) pairs by full-batch Adam on the squared error of the
/// scaled outputs; deterministic for a seed.
pub fn train(data: &[(Slope, Posture)], spec: &TrainSpec, gait: GaitKind) -> Net {
    let TrainSpec {
        pitch_range,
        roll_range,
        height,
        tilt_half,
        hidden,
        epochs,
        seed,
    } = *spec;
    let hidden = hidden.clamp(1, MAX_HIDDEN);
    let mut rng = seed.max(1);
    let mut uniform = || {
        // xorshift64*
        rng ^= rng >> 12;
        rng ^= rng << 25;
        rng ^= rng >> 27;
        (rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut net = Net {
        gait,
        pitch_range,
        roll_range,
        height_mid: (height[0] + height[1]) / 2.0,
        height_half: (height[1] - height[0]) / 2.0,
        tilt_half,
        hidden,
        w1: [[0.0; 2]; MAX_HIDDEN],
        b1: [0.0; MAX_HIDDEN],
        w2: [[0.0; MAX_HIDDEN]; 3],
        b2: [0.0; 3],
    };
    for i in 0..hidden {
        net.w1[i] = [uniform() * 1.5, uniform() * 1.5];
        net.b1[i] = uniform();
        for o in 0..3 {
            net.w2[o][i] = uniform() * 0.3;
        }
    }
    let target = |s: &Slope, p: &Posture| {
        [
            (p.height - net.height_mid) / net.height_half,
            (p.pitch - s.pitch) / tilt_half,
            (p.roll - s.roll) / tilt_half,
        ]
    };
    let n_par = hidden * 3 + hidden * 3 + 3;
    let (mut m1, mut m2) = (vec![0.0; n_par], vec![0.0; n_par]);
    let (b1, b2, lr) = (0.9, 0.999, 0.01);
    for epoch in 1..=epochs {
        let mut g = vec![0.0; n_par];
        for (s, p) in data {
            let x = net.inputs(s);
            let mut a = [0.0; MAX_HIDDEN];
            let y = net.forward(x, &mut a);
            let t = target(s, p);
            let e: [f64; 3] = core::array::from_fn(|o| (y[o] - t[o]) / data.len() as f64);
            for i in 0..hidden {
                let mut back = 0.0;
                for o in 0..3 {
                    g[hidden * 3 + o * hidden + i] += e[o] * a[i];
                    back += e[o] * net.w2[o][i];
                }
                let d = back * (1.0 - a[i] * a[i]);
                g[i * 3] += d * x[0];
                g[i * 3 + 1] += d * x[1];
                g[i * 3 + 2] += d;
            }
            for o in 0..3 {
                g[hidden * 6 + o] += e[o];
            }
        }
        let (c1, c2) = (1.0 - b1f(b1, epoch), 1.0 - b1f(b2, epoch));
        let mut step = |k: usize, w: &mut f64| {
            m1[k] = b1 * m1[k] + (1.0 - b1) * g[k];
            m2[k] = b2 * m2[k] + (1.0 - b2) * g[k] * g[k];
            *w -= lr * (m1[k] / c1) / ((m2[k] / c2).sqrt() + 1e-12);
        };
        for i in 0..hidden {
            step(i * 3, &mut net.w1[i][0]);
            step(i * 3 + 1, &mut net.w1[i][1]);
            step(i * 3 + 2, &mut net.b1[i]);
            for o in 0..3 {
                step(hidden * 3 + o * hidden + i, &mut net.w2[o][i]);
            }
        }
        for o in 0..3 {
            step(hidden * 6 + o, &mut net.b2[o]);
        }
    }
    net
}

fn b1f(b: f64, epoch: usize) -> f64 {
    b.powi(epoch as i32)
}

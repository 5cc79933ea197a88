//! Adam (Kingma and Ba, 2015) over the network's layers.

use ndarray::{Array1, Array2, Zip};

use super::{Gradients, Mlp};

/// Adam's hyper-parameters and moment estimates.
#[derive(Clone, Debug)]
pub struct Adam {
    /// Step size.
    pub learning_rate: f32,
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Denominator guard.
    pub epsilon: f32,
    steps: u64,
    moments: Vec<(Array2<f32>, Array2<f32>, Array1<f32>, Array1<f32>)>,
}

impl Adam {
    /// Adam with the usual defaults (0.9, 0.999, 1e-8) for `net`'s shapes.
    pub fn new(net: &Mlp, learning_rate: f32) -> Adam {
        let moments = net
            .layers()
            .iter()
            .map(|l| {
                (
                    Array2::zeros(l.weights.raw_dim()),
                    Array2::zeros(l.weights.raw_dim()),
                    Array1::zeros(l.bias.raw_dim()),
                    Array1::zeros(l.bias.raw_dim()),
                )
            })
            .collect();
        Adam { learning_rate, beta1: 0.9, beta2: 0.999, epsilon: 1e-8, steps: 0, moments }
    }

    /// Number of updates applied.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// One descent step along `grads`.
    pub fn step(&mut self, net: &mut Mlp, grads: &Gradients) {
        self.steps += 1;
        let t = self.steps as i32;
        let (b1, b2, eps) = (self.beta1, self.beta2, self.epsilon);
        let lr = self.learning_rate * (1.0 - b2.powi(t)).sqrt() / (1.0 - b1.powi(t));
        for ((layer, (dw, db)), (mw, vw, mb, vb)) in
            net.layers_mut().iter_mut().zip(&grads.layers).zip(&mut self.moments)
        {
            Zip::from(&mut layer.weights).and(dw).and(mw).and(vw).for_each(|p, &g, m, v| {
                *m = b1 * *m + (1.0 - b1) * g;
                *v = b2 * *v + (1.0 - b2) * g * g;
                *p -= lr * *m / (v.sqrt() + eps);
            });
            Zip::from(&mut layer.bias).and(db).and(mb).and(vb).for_each(|p, &g, m, v| {
                *m = b1 * *m + (1.0 - b1) * g;
                *v = b2 * *v + (1.0 - b2) * g * g;
                *p -= lr * *m / (v.sqrt() + eps);
            });
        }
    }
}

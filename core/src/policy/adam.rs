//! Adam (Kingma and Ba, 2015) over the network's layers.

use ndarray::{Array1, Array2, Zip};

use super::{Gradients, Mlp};

/// Adam's hyper-parameters and moment estimates.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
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
    moments: Vec<Moments>,
}

/// First and second moment estimates of one layer's weights and biases.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct Moments {
    weights_m: Array2<f32>,
    weights_v: Array2<f32>,
    bias_m: Array1<f32>,
    bias_v: Array1<f32>,
}

impl Adam {
    /// Adam with the usual defaults (0.9, 0.999, 1e-8) for `net`'s shapes.
    pub fn new(net: &Mlp, learning_rate: f32) -> Adam {
        let moments = net
            .layers()
            .iter()
            .map(|l| Moments {
                weights_m: Array2::zeros(l.weights.raw_dim()),
                weights_v: Array2::zeros(l.weights.raw_dim()),
                bias_m: Array1::zeros(l.bias.raw_dim()),
                bias_v: Array1::zeros(l.bias.raw_dim()),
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
        net.update_layers(|layers| {
            for ((layer, (dw, db)), m) in
                layers.iter_mut().zip(&grads.layers).zip(&mut self.moments)
            {
                Zip::from(&mut layer.weights)
                    .and(dw)
                    .and(&mut m.weights_m)
                    .and(&mut m.weights_v)
                    .for_each(|p, &g, m, v| adam_update(p, g, m, v, b1, b2, lr, eps));
                Zip::from(&mut layer.bias)
                    .and(db)
                    .and(&mut m.bias_m)
                    .and(&mut m.bias_v)
                    .for_each(|p, &g, m, v| adam_update(p, g, m, v, b1, b2, lr, eps));
            }
        });
    }
}

#[allow(clippy::too_many_arguments)]
#[inline]
fn adam_update(p: &mut f32, g: f32, m: &mut f32, v: &mut f32, b1: f32, b2: f32, lr: f32, eps: f32) {
    *m = b1 * *m + (1.0 - b1) * g;
    *v = b2 * *v + (1.0 - b2) * g * g;
    *p -= lr * *m / (v.sqrt() + eps);
}

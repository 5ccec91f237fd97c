//! Adam, with its moment estimates kept as named tensors so that a checkpoint holds the
//! whole optimiser state and a resumed run continues exactly.

use std::collections::HashMap;

use candle_core::{Tensor, Var, backprop::GradStore};

/// Adam's hyper-parameters and state.
pub struct Adam {
    /// Step size.
    pub learning_rate: f64,
    beta1: f64,
    beta2: f64,
    epsilon: f64,
    /// Steps taken.
    pub step: u64,
    /// First and second moments per parameter name.
    moments: HashMap<String, (Tensor, Tensor)>,
}

impl Adam {
    /// Adam with the usual β = (0.9, 0.999), ε = 1e-8.
    pub fn new(learning_rate: f64) -> Self {
        Self {
            learning_rate,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            step: 0,
            moments: HashMap::new(),
        }
    }

    /// One update of every parameter that has a gradient.
    ///
    /// # Errors
    /// Tensor failures.
    pub fn step(
        &mut self,
        parameters: &[(String, &Var)],
        grads: &GradStore,
    ) -> candle_core::Result<()> {
        self.step += 1;
        let t = self.step as i32;
        let (c1, c2) = (1.0 - self.beta1.powi(t), 1.0 - self.beta2.powi(t));
        for (name, var) in parameters {
            let Some(g) = grads.get(var) else { continue };
            let (m, v) = match self.moments.get(name) {
                Some((m, v)) => (m.clone(), v.clone()),
                None => (g.zeros_like()?, g.zeros_like()?),
            };
            let m = ((m * self.beta1)? + (g * (1.0 - self.beta1))?)?;
            let v = ((v * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?;
            let update = ((&m / c1)? / ((&v / c2)?.sqrt()? + self.epsilon)?)?;
            var.set(&var.sub(&(update * self.learning_rate)?)?)?;
            self.moments.insert(name.clone(), (m, v));
        }
        Ok(())
    }

    /// The moments as `adam.m.<name>` / `adam.v.<name>` tensors.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out: Vec<(String, Tensor)> = self
            .moments
            .iter()
            .flat_map(|(name, (m, v))| {
                [
                    (format!("adam.m.{name}"), m.clone()),
                    (format!("adam.v.{name}"), v.clone()),
                ]
            })
            .collect();
        out.sort_by(|a, b| a.0.cmp(&b.0));
        out
    }

    /// Restores moments written by [`state`](Self::state) and the step count.
    pub fn restore(&mut self, tensors: &HashMap<String, Tensor>, step: u64) {
        self.step = step;
        self.moments.clear();
        for (key, m) in tensors {
            let Some(name) = key.strip_prefix("adam.m.") else {
                continue;
            };
            if let Some(v) = tensors.get(&format!("adam.v.{name}")) {
                self.moments.insert(name.to_owned(), (m.clone(), v.clone()));
            }
        }
    }
}

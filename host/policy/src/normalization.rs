//! Action normalisation: the policy works on x = (a - mean) / std; constraints read a.

/// Per-dimension affine map between model space x and action space a = x * std + mean.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Normalization {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

impl Normalization {
    /// The identity map on `dim` numbers.
    pub fn identity(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// a = x * std + mean, row-major rows of `dim()` numbers.
    pub fn denormalize(&self, x: &[f32]) -> Vec<f64> {
        let d = self.dim();
        x.iter()
            .enumerate()
            .map(|(i, &v)| f64::from(v) * self.std[i % d] + self.mean[i % d])
            .collect()
    }

    /// x = (a - mean) / std.
    pub fn normalize(&self, a: &[f64]) -> Vec<f32> {
        let d = self.dim();
        a.iter()
            .enumerate()
            .map(|(i, &v)| ((v - self.mean[i % d]) / self.std[i % d]) as f32)
            .collect()
    }

    /// dR/dx from dR/da, in place (multiplies by std).
    pub fn chain(&self, grad: &mut [f64]) {
        let d = self.dim();
        for (i, g) in grad.iter_mut().enumerate() {
            *g *= self.std[i % d];
        }
    }
}

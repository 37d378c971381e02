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
        let mut a = Vec::with_capacity(x.len());
        self.denormalize_into(x, &mut a);
        a
    }

    /// [`denormalize`](Self::denormalize) into `a` (overwritten, its buffer reused).
    pub fn denormalize_into(&self, x: &[f32], a: &mut Vec<f64>) {
        let d = self.dim().max(1);
        a.resize(x.len(), 0.0);
        // Row by row rather than `i % d` per number: no integer division in the loop.
        for (a, x) in a.chunks_mut(d).zip(x.chunks(d)) {
            for (((a, &x), s), m) in a.iter_mut().zip(x).zip(&self.std).zip(&self.mean) {
                *a = f64::from(x) * s + m;
            }
        }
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
        for row in grad.chunks_mut(self.dim().max(1)) {
            for (g, s) in row.iter_mut().zip(&self.std) {
                *g *= s;
            }
        }
    }
}

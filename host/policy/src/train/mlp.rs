//! The small velocity network hymes trains: an MLP on [x, sin(time * f), cos(time * f), context].
//!
//! ```text
//! x [B,H,D] -> reshape [B,H*D] --+
//! time [B,1] -> MatMul freq [1,K] -> Sin, Cos --+--> Concat [B, H*D+2K+C] -> (MatMul, Add, Relu) x L
//! context [B,C] ---------------------------------+      -> MatMul, Add -> reshape [B,H,D] = velocity
//! ```
//! Weights are stored [in, out] so the ONNX export ([`super::onnx`]) writes them as they are.

use candle_core::{DType, Device, Tensor, Var};

use crate::field::{FieldError, VelocityField, check_shapes};
use crate::rng::Rng;

/// Shape of the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct MlpShape {
    pub horizon: usize,
    pub action_dim: usize,
    pub context_dim: usize,
    /// Number of time frequencies K.
    pub frequencies: usize,
    pub hidden: usize,
    /// Hidden layers (each MatMul, Add, Relu).
    pub layers: usize,
}

impl MlpShape {
    pub fn input_width(&self) -> usize {
        self.horizon * self.action_dim + 2 * self.frequencies + self.context_dim
    }
}

/// One layer's numbers: weight row-major `[fan_in, fan_out]`, bias `[fan_out]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    pub fan_in: usize,
    pub fan_out: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// The MLP's parameters as candle variables.
#[derive(Debug)]
pub struct Mlp {
    pub shape: MlpShape,
    /// [1, K]: pi * 2^k, fixed.
    pub freq: Tensor,
    /// (weight `[in, out]`, bias `[out]`) per layer, the last one the output layer.
    pub layers: Vec<(Var, Var)>,
}

/// The fixed time frequencies pi * 2^k, k = 0..K.
pub fn frequencies(k: usize) -> Vec<f32> {
    (0..k)
        .map(|i| std::f32::consts::PI * (1u32 << i.min(30)) as f32)
        .collect()
}

impl Mlp {
    /// A freshly initialised network (He-uniform weights from `rng`, zero biases).
    pub fn new(shape: MlpShape, rng: &mut Rng) -> candle_core::Result<Self> {
        let dev = Device::Cpu;
        let freq = Tensor::from_vec(frequencies(shape.frequencies), (1, shape.frequencies), &dev)?;
        let mut widths = vec![shape.input_width()];
        widths.extend(std::iter::repeat_n(shape.hidden, shape.layers));
        widths.push(shape.horizon * shape.action_dim);
        let mut layers = Vec::new();
        for pair in widths.windows(2) {
            let (fan_in, fan_out) = (pair[0], pair[1]);
            let bound = (6.0 / fan_in as f64).sqrt();
            let w: Vec<f32> = (0..fan_in * fan_out)
                .map(|_| ((2.0 * rng.uniform() - 1.0) * bound) as f32)
                .collect();
            let w = Var::from_tensor(&Tensor::from_vec(w, (fan_in, fan_out), &dev)?)?;
            let b = Var::from_tensor(&Tensor::zeros(fan_out, DType::F32, &dev)?)?;
            layers.push((w, b));
        }
        // The output layer starts small so the first velocities are near zero.
        if let Some((w, _)) = layers.last() {
            w.set(&(w.as_tensor() * 0.1)?)?;
        }
        Ok(Self {
            shape,
            freq,
            layers,
        })
    }

    /// All trainable variables.
    pub fn vars(&self) -> Vec<Var> {
        self.layers
            .iter()
            .flat_map(|(w, b)| [w.clone(), b.clone()])
            .collect()
    }

    /// v for x [B, H*D], time [B, 1], context [B, C]; returns [B, H*D].
    pub fn forward(
        &self,
        x: &Tensor,
        time: &Tensor,
        context: &Tensor,
    ) -> candle_core::Result<Tensor> {
        let phase = time.matmul(&self.freq)?;
        let mut h = Tensor::cat(&[x, &phase.sin()?, &phase.cos()?, context], 1)?;
        let last = self.layers.len().saturating_sub(1);
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = h.matmul(w.as_tensor())?.broadcast_add(b.as_tensor())?;
            if i < last {
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    /// Weights and biases as plain numbers: (in, out, weight row-major [in, out], bias).
    pub fn export_layers(&self) -> candle_core::Result<Vec<Layer>> {
        self.layers
            .iter()
            .map(|(w, b)| {
                let (fan_in, fan_out) = w.as_tensor().dims2()?;
                Ok(Layer {
                    fan_in,
                    fan_out,
                    weight: w.as_tensor().flatten_all()?.to_vec1()?,
                    bias: b.as_tensor().to_vec1()?,
                })
            })
            .collect()
    }
}

impl VelocityField for Mlp {
    fn horizon(&self) -> usize {
        self.shape.horizon
    }
    fn action_dim(&self) -> usize {
        self.shape.action_dim
    }
    fn context_dim(&self) -> usize {
        self.shape.context_dim
    }
    fn velocity(
        &mut self,
        x: &[f32],
        time: &[f32],
        context: &[f32],
        out: &mut [f32],
    ) -> Result<(), FieldError> {
        let batch = check_shapes(self, x, time, context, out)?;
        let backend = |e: candle_core::Error| FieldError::Backend(e.to_string());
        let dev = Device::Cpu;
        let n = self.shape.horizon * self.shape.action_dim;
        let x = Tensor::from_slice(x, (batch, n), &dev).map_err(backend)?;
        let t = Tensor::from_slice(time, (batch, 1), &dev).map_err(backend)?;
        let c =
            Tensor::from_slice(context, (batch, self.shape.context_dim), &dev).map_err(backend)?;
        let v = self
            .forward(&x, &t, &c)
            .and_then(|v| v.flatten_all()?.to_vec1::<f32>())
            .map_err(backend)?;
        out.copy_from_slice(&v);
        Ok(())
    }
}

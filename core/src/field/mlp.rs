//! Small fully connected networks: TeCH's 2-layer width-32 SDF head and 1-layer colour head.
//!
//! "n-layer" counts linear layers, as the authors' code does: `layers = 2` is input -> width -> output. Weights are
//! stored input-major (`W[i * outputs + j]` links input i to output j) so the forward matvec and the weight
//! gradient are contiguous axpys that vectorise; the bias of a layer follows its weights.

use super::{CPU_BLOCK, Real};
use crate::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activation {
    None,
    Relu,
    Softplus,
    Sigmoid,
}

impl Activation {
    #[inline(always)]
    pub fn apply<T: Real>(self, v: T) -> T {
        match self {
            Activation::None => v,
            Activation::Relu => v.max(T::ZERO),
            // log(1 + e^v) without overflow: max(v, 0) + log(1 + e^-|v|).
            Activation::Softplus => v.max(T::ZERO) + (-v.abs()).exp().ln_1p(),
            Activation::Sigmoid => {
                if v >= T::ZERO {
                    T::ONE / (T::ONE + (-v).exp())
                } else {
                    let e = v.exp();
                    e / (T::ONE + e)
                }
            }
        }
    }

    /// The derivative at the pre-activation, written in terms of the output y (all four allow it), so the
    /// backward pass needs only the stored outputs.
    #[inline(always)]
    pub fn derivative_from_output<T: Real>(self, y: T) -> T {
        match self {
            Activation::None => T::ONE,
            Activation::Relu => {
                if y > T::ZERO {
                    T::ONE
                } else {
                    T::ZERO
                }
            }
            // σ(x) = 1 - e^-y; expm1 keeps its relative precision where y is small.
            Activation::Softplus => -(-y).exp_m1(),
            Activation::Sigmoid => y * (T::ONE - y),
        }
    }

    /// Code of the activation in the WGSL kernels.
    pub fn gpu_code(self) -> u32 {
        match self {
            Activation::None => 0,
            Activation::Relu => 1,
            Activation::Softplus => 2,
            Activation::Sigmoid => 3,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MlpConfig {
    pub inputs: u32,
    pub outputs: u32,
    /// Width of the hidden layers.
    pub width: u32,
    /// Number of linear layers (>= 1).
    pub layers: u32,
    pub hidden: Activation,
    pub output: Activation,
}

/// Widest layer the kernels support (GPU private arrays are sized by it).
pub const MAX_WIDTH: u32 = 64;
pub const MAX_LAYERS: u32 = 4;

impl MlpConfig {
    /// TeCH Ψ_g head as the authors' code builds it (the paper's "2-layer MLP" counts hidden layers):
    /// Linear-ReLU-Linear-ReLU-Linear, width 32, 4 raw outputs: the SDF and DMTet's vertex offset (x, y, z).
    /// Our layers carry biases (the authors' have none); the geometry stage starts them at zero.
    pub fn tech_geometry(inputs: u32) -> Self {
        MlpConfig { inputs, outputs: 4, width: 32, layers: 3, hidden: Activation::Relu, output: Activation::None }
    }

    /// TeCH Ψ_c head as the authors' code builds it: one hidden layer of 32, RGB in [0, 1].
    pub fn tech_colour(inputs: u32) -> Self {
        MlpConfig { inputs, outputs: 3, width: 32, layers: 2, hidden: Activation::Relu, output: Activation::Sigmoid }
    }

    pub fn validate(&self) -> Result<()> {
        let ok = self.inputs >= 1
            && self.inputs <= MAX_WIDTH
            && self.outputs >= 1
            && self.outputs <= MAX_WIDTH
            && self.width >= 1
            && self.width <= MAX_WIDTH
            && (1..=MAX_LAYERS).contains(&self.layers);
        if ok {
            Ok(())
        } else {
            Err(Error::Invalid(format!(
                "MLP config {self:?}: inputs, outputs and width must be 1..={MAX_WIDTH}, layers 1..={MAX_LAYERS}"
            )))
        }
    }

    /// (inputs, outputs) of each linear layer.
    pub fn layer_dims(&self) -> Vec<(usize, usize)> {
        let n = self.layers as usize;
        (0..n)
            .map(|l| {
                let i = if l == 0 { self.inputs } else { self.width } as usize;
                let o = if l + 1 == n { self.outputs } else { self.width } as usize;
                (i, o)
            })
            .collect()
    }

    /// Offset of each layer's weights in the parameter vector (its bias follows at offset + in · out).
    pub fn layer_offsets(&self) -> Vec<usize> {
        let mut off = 0;
        self.layer_dims()
            .iter()
            .map(|&(i, o)| {
                let this = off;
                off += i * o + o;
                this
            })
            .collect()
    }

    pub fn param_count(&self) -> usize {
        self.layer_dims().iter().map(|&(i, o)| i * o + o).sum()
    }

    /// Hidden activations stored per point for the backward pass.
    pub fn hidden_per_point(&self) -> usize {
        (self.layers as usize - 1) * self.width as usize
    }

    /// Multiply-adds per point of one forward pass.
    pub fn macs_per_point(&self) -> usize {
        self.layer_dims().iter().map(|&(i, o)| i * o).sum()
    }
}

#[derive(Clone, Debug)]
pub struct Mlp<T = f32> {
    pub config: MlpConfig,
    pub params: Vec<T>,
}

impl<T: Real> Mlp<T> {
    /// PyTorch's default `Linear` initialisation: weights and biases uniform in ±1/sqrt(fan_in).
    pub fn new(config: MlpConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let mut rng = crate::rng::SplitMix64::new(seed);
        let mut params = Vec::with_capacity(config.param_count());
        for (i, o) in config.layer_dims() {
            let bound = 1.0 / (i as f32).sqrt();
            for _ in 0..i * o + o {
                params.push(T::from_f64(rng.range(-bound, bound) as f64));
            }
        }
        Ok(Mlp { config, params })
    }

    pub fn from_params(config: MlpConfig, params: Vec<T>) -> Result<Self> {
        config.validate()?;
        if params.len() != config.param_count() {
            return Err(Error::Invalid(format!(
                "MLP has {} parameters, the config needs {}",
                params.len(),
                config.param_count()
            )));
        }
        Ok(Mlp { config, params })
    }

    pub fn cast<U: Real>(&self) -> Mlp<U> {
        Mlp { config: self.config.clone(), params: self.params.iter().map(|v| U::from_f64(v.to_f64())).collect() }
    }

    /// Forward pass of n points: `input` n · inputs, `hidden` (when given) n · hidden_per_point, `out` n · outputs.
    pub fn forward(&self, input: &[T], hidden: Option<&mut [T]>, out: &mut [T]) {
        let (ni, no, nh) = (self.config.inputs as usize, self.config.outputs as usize, self.config.hidden_per_point());
        let n = input.len() / ni;
        assert_eq!(out.len(), n * no, "MLP forward: out must hold n · outputs values");
        match hidden {
            Some(hidden) if nh > 0 => {
                assert_eq!(hidden.len(), n * nh, "MLP forward: hidden must hold n · hidden_per_point values");
                input
                    .par_chunks(CPU_BLOCK * ni)
                    .zip(hidden.par_chunks_mut((CPU_BLOCK * nh).max(1)))
                    .zip(out.par_chunks_mut(CPU_BLOCK * no))
                    .for_each(|((x, h), y)| self.forward_block(x, h, y));
            }
            _ => {
                input.par_chunks(CPU_BLOCK * ni).zip(out.par_chunks_mut(CPU_BLOCK * no)).for_each(|(x, y)| {
                    let mut h = vec![T::ZERO; (x.len() / ni) * nh];
                    self.forward_block(x, &mut h, y)
                });
            }
        }
    }

    fn forward_block(&self, input: &[T], hidden: &mut [T], out: &mut [T]) {
        let c = &self.config;
        let (ni, no, nh, w) = (c.inputs as usize, c.outputs as usize, c.hidden_per_point(), c.width as usize);
        let dims = c.layer_dims();
        let offsets = c.layer_offsets();
        let last = dims.len() - 1;
        // Layer activations live in stack arrays, so the compiler sees no aliasing with the parameters and keeps
        // the axpys vectorised; results are copied out once per layer.
        let mut a = [T::ZERO; MAX_WIDTH as usize];
        let mut b = [T::ZERO; MAX_WIDTH as usize];
        for (p, (x, y)) in input.chunks_exact(ni).zip(out.chunks_exact_mut(no)).enumerate() {
            a[..ni].copy_from_slice(x);
            for (l, (&(i, o), &off)) in dims.iter().zip(&offsets).enumerate() {
                let weights = &self.params[off..off + i * o];
                let bias = &self.params[off + i * o..off + i * o + o];
                let acc = &mut b[..o];
                acc.copy_from_slice(bias);
                for (xi, row) in a[..i].iter().zip(weights.chunks_exact(o)) {
                    let xi = *xi;
                    for (d, wij) in acc.iter_mut().zip(row) {
                        *d += *wij * xi;
                    }
                }
                let act = if l == last { c.output } else { c.hidden };
                for d in acc.iter_mut() {
                    *d = act.apply(*d);
                }
                if l == last {
                    y.copy_from_slice(acc);
                } else {
                    hidden[p * nh + l * w..p * nh + (l + 1) * w].copy_from_slice(acc);
                    a[..o].copy_from_slice(acc);
                }
            }
        }
    }

    /// Backward pass given the forward's `hidden` and `out` and ∂L/∂out: adds ∂L/∂params into `grad` and writes
    /// ∂L/∂input into `d_input` when given. Per-block partial gradients are summed in block order (deterministic).
    pub fn backward(
        &self,
        input: &[T],
        hidden: &[T],
        out: &[T],
        d_out: &[T],
        grad: &mut [T],
        d_input: Option<&mut [T]>,
    ) {
        let c = &self.config;
        let (ni, no, nh) = (c.inputs as usize, c.outputs as usize, c.hidden_per_point());
        let n = input.len() / ni;
        assert_eq!(d_out.len(), n * no, "MLP backward: d_out must hold n · outputs values");
        assert_eq!(grad.len(), self.params.len(), "MLP backward: grad must match the parameters");
        let blocks = n.div_ceil(CPU_BLOCK);
        let run = |b: usize, d_in: Option<&mut [T]>| {
            let lo = b * CPU_BLOCK;
            let hi = (lo + CPU_BLOCK).min(n);
            let mut g = vec![T::ZERO; self.params.len()];
            self.backward_block(
                &input[lo * ni..hi * ni],
                if nh == 0 { &[] } else { &hidden[lo * nh..hi * nh] },
                &out[lo * no..hi * no],
                &d_out[lo * no..hi * no],
                &mut g,
                d_in,
            );
            g
        };
        let partials: Vec<Vec<T>> = match d_input {
            Some(d_in) => {
                assert_eq!(d_in.len(), n * ni, "MLP backward: d_input must hold n · inputs values");
                d_in.par_chunks_mut(CPU_BLOCK * ni).enumerate().map(|(b, d)| run(b, Some(d))).collect()
            }
            None => (0..blocks).into_par_iter().map(|b| run(b, None)).collect(),
        };
        for part in partials {
            for (g, p) in grad.iter_mut().zip(part) {
                *g += p;
            }
        }
    }

    fn backward_block(
        &self,
        input: &[T],
        hidden: &[T],
        out: &[T],
        d_out: &[T],
        grad: &mut [T],
        mut d_input: Option<&mut [T]>,
    ) {
        let c = &self.config;
        let (ni, no, nh, w) = (c.inputs as usize, c.outputs as usize, c.hidden_per_point(), c.width as usize);
        let dims = c.layer_dims();
        let offsets = c.layer_offsets();
        let last = dims.len() - 1;
        // Output-major copies of the weights: W^T·delta then is a sum of contiguous axpys that vectorise, where
        // the input-major layout would make it a chain of dependent scalar additions.
        let transposed: Vec<Vec<T>> = dims
            .iter()
            .zip(&offsets)
            .map(|(&(i, o), &off)| {
                let wts = &self.params[off..off + i * o];
                (0..o * i).map(|k| wts[(k % i) * o + k / i]).collect()
            })
            .collect();
        let mut delta = [T::ZERO; MAX_WIDTH as usize];
        let mut back = [T::ZERO; MAX_WIDTH as usize];
        for p in 0..input.len() / ni {
            let x = &input[p * ni..(p + 1) * ni];
            let h = &hidden[p * nh..(p + 1) * nh];
            let y = &out[p * no..(p + 1) * no];
            let dy = &d_out[p * no..(p + 1) * no];
            for j in 0..no {
                delta[j] = dy[j] * c.output.derivative_from_output(y[j]);
            }
            for l in (0..=last).rev() {
                let (i, o) = dims[l];
                let off = offsets[l];
                let src: &[T] = if l == 0 { x } else { &h[(l - 1) * w..l * w] };
                let (gw, gb) = grad[off..off + i * o + o].split_at_mut(i * o);
                let dl = &delta[..o];
                for (g, d) in gb.iter_mut().zip(dl) {
                    *g += *d;
                }
                for (xi, row) in src.iter().zip(gw.chunks_exact_mut(o)) {
                    let xi = *xi;
                    if xi == T::ZERO {
                        continue;
                    }
                    for (g, d) in row.iter_mut().zip(dl) {
                        *g += *d * xi;
                    }
                }
                if l == 0 && d_input.is_none() {
                    break;
                }
                let acc = &mut back[..i];
                acc.fill(T::ZERO);
                for (dj, col) in dl.iter().zip(transposed[l].chunks_exact(i)) {
                    let dj = *dj;
                    if dj == T::ZERO {
                        continue;
                    }
                    for (a, wij) in acc.iter_mut().zip(col) {
                        *a += *wij * dj;
                    }
                }
                if l == 0 {
                    if let Some(d_in) = d_input.as_deref_mut() {
                        d_in[p * ni..(p + 1) * ni].copy_from_slice(acc);
                    }
                } else {
                    for k in 0..i {
                        delta[k] = back[k] * c.hidden.derivative_from_output(src[k]);
                    }
                }
            }
        }
    }
}

//! Where the stage's per-step work runs. The CPU path is the reference and the fast one on the booth's two cores;
//! on wgpu, Ψ_g (hash-grid encoding, MLP, backward and Adam: `field::gpu`) and the differentiable rasterizer's
//! rasterize and antialias with its backward (`render::diff_gpu`) run on the device, their buffers kept across
//! steps. Marching tetrahedra and its backward, the losses' arithmetic, depth, normals and L_SDS's sampled views
//! stay on the CPU in both: marching tetrahedra makes a new mesh every step, whose size only the CPU knows.

use crate::error::Result;
use crate::field::gpu::{GpuContext, GpuField};
use crate::field::{Adam, Field, FieldGrads, Tape};
use std::sync::OnceLock;

/// What the CLI and the booth ask for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BackendChoice {
    /// A real GPU when one is present, else the CPU; never a software adapter (lavapipe is slower than the CPU).
    #[default]
    Auto,
    Cpu,
    /// Any wgpu adapter, lavapipe included (tests, and checking a device against the CPU).
    Wgpu,
}

impl BackendChoice {
    pub fn named(name: &str) -> Option<Self> {
        match name {
            "auto" => Some(Self::Auto),
            "cpu" => Some(Self::Cpu),
            "wgpu" => Some(Self::Wgpu),
            _ => None,
        }
    }
}

/// An opened backend.
// One per stage run, never moved in a loop: boxing the GPU context would buy nothing.
#[allow(clippy::large_enum_variant)]
pub enum Backend {
    Cpu,
    Wgpu(GpuContext),
}

/// Whether this machine has a hardware wgpu adapter (probed once per process: opening lavapipe costs a moment).
fn hardware_gpu_present() -> bool {
    static PRESENT: OnceLock<bool> = OnceLock::new();
    *PRESENT.get_or_init(|| GpuContext::new().is_ok_and(|ctx| !ctx.is_software()))
}

impl Backend {
    pub fn open(choice: BackendChoice) -> Result<Backend> {
        match choice {
            BackendChoice::Cpu => Ok(Backend::Cpu),
            BackendChoice::Wgpu => Ok(Backend::Wgpu(GpuContext::new()?)),
            BackendChoice::Auto if hardware_gpu_present() => match GpuContext::new() {
                Ok(ctx) if !ctx.is_software() => Ok(Backend::Wgpu(ctx)),
                _ => Ok(Backend::Cpu),
            },
            BackendChoice::Auto => Ok(Backend::Cpu),
        }
    }

    /// "cpu", or "wgpu: " and the adapter.
    pub fn name(&self) -> String {
        match self {
            Backend::Cpu => "cpu".into(),
            Backend::Wgpu(ctx) => format!("wgpu: {}", ctx.adapter_name()),
        }
    }

    pub fn gpu(&self) -> Option<&GpuContext> {
        match self {
            Backend::Cpu => None,
            Backend::Wgpu(ctx) => Some(ctx),
        }
    }
}

/// Ψ_g with its optimiser, on either backend: forward on any batch, and one training step (forward, backward,
/// Adam) on the vertices that carry a gradient.
// One per stage run (see Backend).
#[allow(clippy::large_enum_variant)]
pub(crate) enum Psi<'g> {
    Cpu { field: Field<f32>, opt: Adam, tape: Tape, grads: FieldGrads<f32> },
    Wgpu { gpu: GpuField<'g>, opt: Adam, ctx: &'g GpuContext, capacity: usize },
}

impl<'g> Psi<'g> {
    pub(crate) fn new(field: Field<f32>, opt: Adam, backend: &'g Backend) -> Result<Self> {
        Ok(match backend {
            Backend::Cpu => {
                let grads = field.zero_grads();
                Psi::Cpu { field, opt, tape: Tape::default(), grads }
            }
            Backend::Wgpu(ctx) => {
                let capacity = INITIAL_BATCH;
                Psi::Wgpu { gpu: GpuField::new(ctx, &field, capacity)?, opt, ctx, capacity }
            }
        })
    }

    pub(crate) fn outputs(&self) -> usize {
        match self {
            Psi::Cpu { field, .. } => field.outputs(),
            Psi::Wgpu { gpu, .. } => gpu.outputs(),
        }
    }

    /// Room for batches of `points` (the device's buffers grow; its parameters and Adam moments move along).
    pub(crate) fn reserve(&mut self, points: usize) -> Result<()> {
        if let Psi::Wgpu { gpu, opt, ctx, capacity } = self
            && points > *capacity
        {
            let field = gpu.read_field();
            gpu.read_adam(opt);
            *gpu = GpuField::new(ctx, &field, points)?;
            *capacity = points;
        }
        Ok(())
    }

    /// Ψ_g's outputs at `x` (3 coordinates per point).
    pub(crate) fn forward(&mut self, x: &[f32]) -> Vec<f32> {
        match self {
            Psi::Cpu { field, .. } => field.forward(x),
            Psi::Wgpu { gpu, capacity, .. } => {
                let mut out = Vec::with_capacity(x.len() / 3 * gpu.outputs());
                for chunk in x.chunks(3 * *capacity) {
                    gpu.upload_points(chunk);
                    gpu.forward();
                    out.extend(gpu.read_outputs());
                }
                out
            }
        }
    }

    /// One Adam step on ∂L/∂out at `x`.
    pub(crate) fn train(&mut self, x: &[f32], d_out: &[f32]) -> Result<()> {
        self.reserve(x.len() / 3)?;
        match self {
            Psi::Cpu { field, opt, tape, grads } => {
                field.forward_train(x, tape);
                grads.zero();
                field.backward(x, tape, d_out, grads, None);
                opt.step_field(field, grads);
            }
            Psi::Wgpu { gpu, opt, .. } => {
                gpu.upload_points(x);
                gpu.forward();
                gpu.upload_d_out(d_out);
                gpu.zero_grads();
                gpu.backward(false);
                gpu.adam_step(opt);
            }
        }
        Ok(())
    }
}

/// The device batch before the grid is known.
const INITIAL_BATCH: usize = 1 << 16;

//! The wgpu backend of the differentiable rasterizer: rasterize (two atomic passes, the same coverage and depth
//! arithmetic as `raster.rs`) and interpolate (the ray barycentrics of `diff.rs`) in `shaders/raster.wgsl`;
//! interpolate backward (∂L/∂attributes and, through the barycentrics, ∂L/∂world positions) in
//! `shaders/raster_grad.wgsl`; antialias forward (`raster_aa.wgsl`) and backward (`raster_aa_grad.wgsl`). The
//! normal and face-value ops stay on the CPU reference (they are per vertex or per face, not per pixel).
//!
//! Ties and coverage resolve as on the CPU; ids can differ only where float rounding of the shader (fused
//! multiply-adds, division) moves a pixel centre across an edge or breaks a depth tie differently. Antialias
//! gathers each pixel's pairs in the CPU's order (the CPU's sums term by term); the vertex gradients are
//! scattered with a compare-exchange float add, so they match the CPU to summation order, not bit for bit.
//!
//! Buffers persist: a frame, a topology and an antialiased image take their buffers from the rasterizer's
//! [`BufferPool`] and give them back when dropped, so an optimisation loop allocates nothing once it has seen its
//! largest mesh and image.

use super::diff::{DiffCamera, Topology, check_mesh};
use super::raster::{NEAR, NO_TRIANGLE, Rasterized};
use crate::camera::Camera;
use crate::field::gpu::GpuContext;
use crate::{Error, Result};
use glam::Vec3;
use std::sync::{Arc, Mutex};

const RASTER_COMMON: &str = include_str!("../../../shaders/raster_common.wgsl");
const RASTER: &str = include_str!("../../../shaders/raster.wgsl");
const RASTER_GRAD: &str = include_str!("../../../shaders/raster_grad.wgsl");
const RASTER_AA: &str = include_str!("../../../shaders/raster_aa.wgsl");
const RASTER_AA_GRAD: &str = include_str!("../../../shaders/raster_aa_grad.wgsl");
/// Words per antialias pair slot (`Pair` in raster_aa.wgsl), two slots per pixel.
const PAIR_WORDS: usize = 8;
const WORKGROUP: u32 = 64;

/// Workgroup counts covering `threads` threads, spilling into y past the 65535 limit of one dimension.
fn groups(threads: u32) -> (u32, u32) {
    let wg = threads.div_ceil(WORKGROUP).max(1);
    let x = wg.min(65_535);
    (x, wg.div_ceil(x))
}

/// Buffers given back by dropped frames, for the next frame to take.
#[derive(Default)]
pub struct BufferPool {
    free: Mutex<Vec<wgpu::Buffer>>,
}

/// Buffers the pool keeps; past it the smallest goes (a growing mesh leaves its smaller buffers behind).
const POOL_KEPT: usize = 48;

impl BufferPool {
    /// The smallest free buffer of `usage` holding `bytes`, or a new one.
    fn take(&self, ctx: &GpuContext, label: &str, bytes: usize, usage: wgpu::BufferUsages) -> wgpu::Buffer {
        let size = (bytes.max(4).div_ceil(4) * 4) as u64;
        let kept = {
            let mut free = self.free.lock().expect("buffer pool");
            let best = free
                .iter()
                .enumerate()
                .filter(|(_, b)| b.usage() == usage && b.size() >= size)
                .min_by_key(|(_, b)| b.size())
                .map(|(i, _)| i);
            best.map(|i| free.swap_remove(i))
        };
        kept.unwrap_or_else(|| ctx.buffer(label, bytes, usage))
    }

    fn storage(&self, ctx: &GpuContext, label: &str, floats: usize) -> wgpu::Buffer {
        use wgpu::BufferUsages as U;
        self.take(ctx, label, floats * 4, U::STORAGE | U::COPY_DST | U::COPY_SRC)
    }

    /// A storage buffer whose first `floats` values are zero (a scatter target, a counter).
    fn zeroed(&self, ctx: &GpuContext, label: &str, floats: usize) -> wgpu::Buffer {
        let b = self.storage(ctx, label, floats);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        enc.clear_buffer(&b, 0, Some((floats.max(1) * 4) as u64));
        ctx.queue.submit([enc.finish()]);
        b
    }

    /// Gives buffers back; work already submitted that uses them runs first (one queue, in order).
    fn give(&self, buffers: impl IntoIterator<Item = wgpu::Buffer>) {
        let mut free = self.free.lock().expect("buffer pool");
        free.extend(buffers);
        while free.len() > POOL_KEPT {
            let smallest = (0..free.len()).min_by_key(|&i| free[i].size()).expect("not empty");
            free.swap_remove(smallest);
        }
    }
}

/// The compiled kernels; one per device.
pub struct GpuRasterizer<'a> {
    ctx: &'a GpuContext,
    pool: Arc<BufferPool>,
    layout: wgpu::BindGroupLayout,
    clear: wgpu::ComputePipeline,
    project: wgpu::ComputePipeline,
    raster_depth: wgpu::ComputePipeline,
    raster_id: wgpu::ComputePipeline,
    resolve: wgpu::ComputePipeline,
    interpolate: wgpu::ComputePipeline,
    grad_layout: wgpu::BindGroupLayout,
    interpolate_backward: wgpu::ComputePipeline,
    to_world: wgpu::ComputePipeline,
    aa_layout: wgpu::BindGroupLayout,
    aa_candidates: wgpu::ComputePipeline,
    aa_args: wgpu::ComputePipeline,
    aa_pairs: wgpu::ComputePipeline,
    aa_blend: wgpu::ComputePipeline,
    aa_grad_layout: wgpu::BindGroupLayout,
    aa_grad_color: wgpu::ComputePipeline,
    aa_grad_pairs: wgpu::ComputePipeline,
    aa_grad_world: wgpu::ComputePipeline,
}

/// A mesh's [`Topology`] on the device (upload once per mesh, use for every view).
pub struct GpuTopology {
    triangles: usize,
    neighbours: wgpu::Buffer,
    pool: Arc<BufferPool>,
}

impl Drop for GpuTopology {
    fn drop(&mut self) {
        self.pool.give([self.neighbours.clone()]);
    }
}

/// The result of [`GpuFrame::antialias`], resident on the device.
pub struct GpuAntialiased<'f> {
    frame: &'f GpuFrame<'f>,
    channels: usize,
    /// The input colours (the backward pass needs them).
    color: wgpu::Buffer,
    /// The blended image.
    pub out: wgpu::Buffer,
    /// Two `Pair` slots per pixel (raster_aa.wgsl), for the backward pass.
    pub pairs: wgpu::Buffer,
    /// The candidate pixels and their indirect dispatch (raster_aa.wgsl's `work`).
    work: wgpu::Buffer,
    /// The dispatch copied out of `work` (a buffer may not be storage and indirect in one dispatch).
    args: wgpu::Buffer,
}

/// Gradients of [`GpuFrame::interpolate_backward`], read back.
pub struct InterpolateGrads {
    /// ∂L/∂attributes, `channels` per vertex.
    pub attributes: Vec<f32>,
    /// ∂L/∂barycentrics per pixel (zero where empty), as `Frame::interpolate_backward` gives them.
    pub barycentric: Vec<[f32; 3]>,
    /// ∂L/∂(world positions) through the barycentrics, as `Frame::barycentric_backward` gives them.
    pub positions: Vec<[f32; 3]>,
}

/// One rasterized view resident on the device.
pub struct GpuFrame<'a> {
    ctx: &'a GpuContext,
    rasterizer: &'a GpuRasterizer<'a>,
    width: u32,
    height: u32,
    vertices: usize,
    triangle_count: usize,
    params: wgpu::Buffer,
    params_words: Vec<u32>,
    positions: wgpu::Buffer,
    triangles: wgpu::Buffer,
    verts: wgpu::Buffer,
    depth_bits: wgpu::Buffer,
    ids: wgpu::Buffer,
    bary_depth: wgpu::Buffer,
}

/// One raster shader compiled after `raster_common.wgsl`, with its bind-group layout (uniform, then storage
/// buffers; true = read-only) and pipeline layout.
fn raster_program(
    ctx: &GpuContext,
    label: &str,
    source: &str,
    storage: &[bool],
) -> (wgpu::ShaderModule, wgpu::BindGroupLayout, wgpu::PipelineLayout) {
    let module = ctx.device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(format!("{RASTER_COMMON}\n{source}").into()),
    });
    let layout = ctx.layout(storage);
    let pipeline_layout = ctx.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    (module, layout, pipeline_layout)
}

impl<'a> GpuRasterizer<'a> {
    pub fn new(ctx: &'a GpuContext) -> Self {
        let (module, layout, pl) =
            raster_program(ctx, "raster.wgsl", RASTER, &[true, true, false, false, false, false, true, false]);
        let (grad_module, grad_layout, grad_pl) = raster_program(
            ctx,
            "raster_grad.wgsl",
            RASTER_GRAD,
            &[true, true, true, true, true, true, false, false, false],
        );
        let (aa_module, aa_layout, aa_pl) = raster_program(
            ctx,
            "raster_aa.wgsl",
            RASTER_AA,
            &[true, true, true, true, true, true, false, false, false],
        );
        let (aa_grad_module, aa_grad_layout, aa_grad_pl) = raster_program(
            ctx,
            "raster_aa_grad.wgsl",
            RASTER_AA_GRAD,
            &[true, true, true, true, false, false, false, true],
        );
        GpuRasterizer {
            aa_grad_color: ctx.pipeline(&aa_grad_module, &aa_grad_pl, "aa_grad_color"),
            aa_grad_pairs: ctx.pipeline(&aa_grad_module, &aa_grad_pl, "aa_grad_pairs"),
            aa_grad_world: ctx.pipeline(&aa_grad_module, &aa_grad_pl, "aa_grad_world"),
            aa_grad_layout,
            aa_candidates: ctx.pipeline(&aa_module, &aa_pl, "aa_candidates"),
            aa_args: ctx.pipeline(&aa_module, &aa_pl, "aa_args"),
            aa_pairs: ctx.pipeline(&aa_module, &aa_pl, "aa_pairs"),
            aa_blend: ctx.pipeline(&aa_module, &aa_pl, "aa_blend"),
            aa_layout,
            interpolate_backward: ctx.pipeline(&grad_module, &grad_pl, "interpolate_backward"),
            to_world: ctx.pipeline(&grad_module, &grad_pl, "to_world"),
            grad_layout,
            clear: ctx.pipeline(&module, &pl, "clear"),
            project: ctx.pipeline(&module, &pl, "project"),
            raster_depth: ctx.pipeline(&module, &pl, "raster_depth"),
            raster_id: ctx.pipeline(&module, &pl, "raster_id"),
            resolve: ctx.pipeline(&module, &pl, "resolve"),
            interpolate: ctx.pipeline(&module, &pl, "interpolate"),
            layout,
            ctx,
            pool: Arc::default(),
        }
    }

    /// Uploads the edge adjacency that [`GpuFrame::antialias`] walks.
    pub fn topology(&self, topology: &Topology) -> GpuTopology {
        let words: Vec<f32> = topology.neighbours.iter().flatten().map(|&n| f32::from_bits(n)).collect();
        let neighbours = self.pool.storage(self.ctx, "neighbours", words.len());
        self.ctx.write_f32(&neighbours, &words);
        GpuTopology { triangles: topology.neighbours.len(), neighbours, pool: self.pool.clone() }
    }

    /// Uploads the mesh and rasterizes it (submitted, not waited for; reading waits).
    pub fn rasterize(&'a self, camera: &Camera, positions: &[Vec3], triangles: &[[u32; 3]]) -> Result<GpuFrame<'a>> {
        check_mesh(positions.len(), triangles)?;
        let ctx = self.ctx;
        let pixels = (camera.width * camera.height) as usize;
        let limit = ctx.device.limits().max_storage_buffer_binding_size as usize;
        let biggest = (positions.len() * 32).max(pixels * 16).max(triangles.len() * 12);
        if biggest > limit {
            return Err(Error::Invalid(format!(
                "GPU rasterizer: a {biggest}-byte buffer exceeds the device's binding limit of {limit}"
            )));
        }
        if triangles.len() >= NO_TRIANGLE as usize {
            return Err(Error::Invalid("GPU rasterizer: too many triangles for 32-bit ids".into()));
        }
        use wgpu::BufferUsages as U;
        let cam = DiffCamera::<f32>::new(camera);
        let r = cam.rotation;
        let f = f32::to_bits;
        let params_words = vec![
            camera.width,
            camera.height,
            triangles.len() as u32,
            positions.len() as u32,
            f(cam.fx),
            f(cam.fy),
            f(cam.cx),
            f(cam.cy),
            f(r[0][0]),
            f(r[0][1]),
            f(r[0][2]),
            f(cam.translation[0]),
            f(r[1][0]),
            f(r[1][1]),
            f(r[1][2]),
            f(cam.translation[1]),
            f(r[2][0]),
            f(r[2][1]),
            f(r[2][2]),
            f(cam.translation[2]),
            0,
            f(NEAR),
            0,
            0,
        ];
        let pool = &self.pool;
        let params = pool.take(ctx, "raster params", 96, U::UNIFORM | U::COPY_DST);
        let pos: Vec<f32> = positions.iter().flat_map(|p| p.to_array()).collect();
        let positions_buf = pool.storage(ctx, "positions", pos.len());
        ctx.write_f32(&positions_buf, &pos);
        let tri_words: Vec<f32> = triangles.iter().flatten().map(|&i| f32::from_bits(i)).collect();
        let triangles_buf = pool.storage(ctx, "triangles", tri_words.len());
        ctx.write_f32(&triangles_buf, &tri_words);
        let frame = GpuFrame {
            ctx,
            rasterizer: self,
            width: camera.width,
            height: camera.height,
            vertices: positions.len(),
            triangle_count: triangles.len(),
            params,
            params_words,
            positions: positions_buf,
            triangles: triangles_buf,
            // At least one element of the shaders' vec4 arrays: bindings must hold one (empty meshes, images).
            verts: pool.storage(ctx, "verts", positions.len().max(1) * 8),
            depth_bits: pool.storage(ctx, "depth bits", pixels),
            ids: pool.storage(ctx, "ids", pixels),
            bary_depth: pool.storage(ctx, "barycentrics and depth", pixels.max(1) * 4),
        };
        frame.write_params(0);
        // Interpolation's buffers are bound later; placeholders now (two, as one buffer may not be both
        // read-only and writable in a dispatch).
        let (no_attributes, no_output) = (pool.storage(ctx, "no attributes", 1), pool.storage(ctx, "no output", 1));
        let bind = frame.bind(&no_attributes, &no_output);
        let px = pixels as u32;
        let nt = triangles.len() as u32;
        self.run(
            &bind,
            &[
                (&self.clear, px),
                (&self.project, positions.len() as u32),
                (&self.raster_depth, nt),
                (&self.raster_id, nt),
                (&self.resolve, px),
            ],
        );
        pool.give([no_attributes, no_output]);
        Ok(frame)
    }

    /// `before`, then one kernel dispatched by the (x, y, z) at word 1 of `work` (written by `before`, copied to
    /// `args`), then `after`, in one submission.
    fn run_with_indirect(
        &self,
        bind: &wgpu::BindGroup,
        before: &[(&wgpu::ComputePipeline, u32)],
        indirect: (&wgpu::ComputePipeline, &wgpu::Buffer, &wgpu::Buffer),
        after: &[(&wgpu::ComputePipeline, u32)],
    ) {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        let direct = |enc: &mut wgpu::CommandEncoder, passes: &[(&wgpu::ComputePipeline, u32)]| {
            for (pipeline, threads) in passes {
                let mut pass = enc.begin_compute_pass(&Default::default());
                let (x, y) = groups(*threads);
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, Some(bind), &[]);
                pass.dispatch_workgroups(x, y, 1);
            }
        };
        direct(&mut enc, before);
        enc.copy_buffer_to_buffer(indirect.1, 4, indirect.2, 0, 12);
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(indirect.0);
            pass.set_bind_group(0, Some(bind), &[]);
            pass.dispatch_workgroups_indirect(indirect.2, 0);
        }
        direct(&mut enc, after);
        self.ctx.queue.submit([enc.finish()]);
    }

    fn run(&self, bind: &wgpu::BindGroup, passes: &[(&wgpu::ComputePipeline, u32)]) {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        for (pipeline, threads) in passes {
            // One pass per kernel: the next kernel sees the previous one's writes.
            let mut pass = enc.begin_compute_pass(&Default::default());
            let (x, y) = groups(*threads);
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, Some(bind), &[]);
            pass.dispatch_workgroups(x, y, 1);
        }
        self.ctx.queue.submit([enc.finish()]);
    }
}

impl Drop for GpuFrame<'_> {
    fn drop(&mut self) {
        self.rasterizer.pool.give([
            self.params.clone(),
            self.positions.clone(),
            self.triangles.clone(),
            self.verts.clone(),
            self.depth_bits.clone(),
            self.ids.clone(),
            self.bary_depth.clone(),
        ]);
    }
}

impl<'a> GpuFrame<'a> {
    fn pool(&self) -> &BufferPool {
        &self.rasterizer.pool
    }

    fn write_params(&self, channels: u32) {
        let mut w = self.params_words.clone();
        w[20] = channels;
        let bytes: Vec<u8> = w.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.ctx.queue.write_buffer(&self.params, 0, &bytes);
    }

    fn bind(&self, attributes: &wgpu::Buffer, out: &wgpu::Buffer) -> wgpu::BindGroup {
        self.ctx.bind(
            &self.rasterizer.layout,
            &[
                &self.params,
                &self.positions,
                &self.triangles,
                &self.verts,
                &self.depth_bits,
                &self.ids,
                &self.bary_depth,
                attributes,
                out,
            ],
        )
    }

    /// Triangle ids, barycentrics (the ray barycentrics of `diff.rs`) and depth, read back.
    pub fn read(&self) -> Rasterized {
        let pixels = (self.width * self.height) as usize;
        let triangle = self.ctx.read_f32(&self.ids, pixels).into_iter().map(f32::to_bits).collect();
        let bd = self.ctx.read_f32(&self.bary_depth, pixels * 4);
        Rasterized {
            width: self.width,
            height: self.height,
            triangle,
            barycentric: bd.chunks_exact(4).map(|c| [c[0], c[1], c[2]]).collect(),
            depth: bd.chunks_exact(4).map(|c| c[3]).collect(),
        }
    }

    /// nvdiffrast's `interpolate` on the device: `channels` values per vertex, per pixel out (zero where empty).
    pub fn interpolate(&self, attributes: &[f32], channels: usize) -> Result<Vec<f32>> {
        let out = self.interpolate_on_device(attributes, channels)?;
        let v = self.ctx.read_f32(&out, (self.width * self.height) as usize * channels);
        self.pool().give([out]);
        Ok(v)
    }

    /// [`interpolate`](Self::interpolate) without the readback (for timing); the result stays on the device.
    pub fn interpolate_on_device(&self, attributes: &[f32], channels: usize) -> Result<wgpu::Buffer> {
        if attributes.len() != self.vertices * channels {
            return Err(Error::Invalid(format!(
                "GPU interpolate: {} attribute values for {} vertices of {channels} channels",
                attributes.len(),
                self.vertices
            )));
        }
        let n = (self.width * self.height) as usize * channels;
        let attr = self.pool().storage(self.ctx, "attributes", attributes.len());
        self.ctx.write_f32(&attr, attributes);
        let out = self.pool().storage(self.ctx, "interpolated", n);
        self.write_params(channels as u32);
        let bind = self.bind(&attr, &out);
        self.rasterizer.run(&bind, &[(&self.rasterizer.interpolate, n as u32)]);
        self.pool().give([attr]);
        Ok(out)
    }

    /// Backward of [`interpolate`](Self::interpolate) and of the barycentrics on the device, read back: the
    /// CPU's `Frame::interpolate_backward` followed by `Frame::barycentric_backward`.
    pub fn interpolate_backward(
        &self,
        attributes: &[f32],
        channels: usize,
        grad_out: &[f32],
    ) -> Result<InterpolateGrads> {
        let (attr, pos, bary) = self.interpolate_backward_on_device(attributes, channels, grad_out)?;
        let pixels = (self.width * self.height) as usize;
        let b = self.ctx.read_f32(&bary, pixels * 4);
        let p = self.ctx.read_f32(&pos, self.vertices * 3);
        let grads = InterpolateGrads {
            attributes: self.ctx.read_f32(&attr, attributes.len()),
            barycentric: b.chunks_exact(4).map(|c| [c[0], c[1], c[2]]).collect(),
            positions: p.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        };
        self.pool().give([attr, pos, bary]);
        Ok(grads)
    }

    /// [`interpolate_backward`](Self::interpolate_backward) without the readback (for timing): the buffers of
    /// ∂L/∂attributes, ∂L/∂(world positions) (3 per vertex) and ∂L/∂barycentrics (4 per pixel, w unused).
    pub fn interpolate_backward_on_device(
        &self,
        attributes: &[f32],
        channels: usize,
        grad_out: &[f32],
    ) -> Result<(wgpu::Buffer, wgpu::Buffer, wgpu::Buffer)> {
        let pixels = (self.width * self.height) as usize;
        if attributes.len() != self.vertices * channels || grad_out.len() != pixels * channels {
            return Err(Error::Invalid(format!(
                "GPU interpolate backward: {} attribute values for {} vertices and {} gradient values for {pixels} \
                 pixels of {channels} channels",
                attributes.len(),
                self.vertices,
                grad_out.len()
            )));
        }
        let g = self.pool().storage(self.ctx, "grad interpolated", grad_out.len());
        self.ctx.write_f32(&g, grad_out);
        let grads = self.interpolate_backward_buffer(attributes, channels, &g);
        self.pool().give([g]);
        grads
    }

    /// [`interpolate_backward_on_device`](Self::interpolate_backward_on_device) of a ∂L/∂interpolated already on
    /// the device (e.g. from [`GpuAntialiased::backward_on_device`]), `channels` floats per pixel.
    pub fn interpolate_backward_buffer(
        &self,
        attributes: &[f32],
        channels: usize,
        g: &wgpu::Buffer,
    ) -> Result<(wgpu::Buffer, wgpu::Buffer, wgpu::Buffer)> {
        let pixels = (self.width * self.height) as usize;
        if attributes.len() != self.vertices * channels || (g.size() as usize) < pixels * channels * 4 {
            return Err(Error::Invalid(format!(
                "GPU interpolate backward: {} attribute values for {} vertices, a {}-byte gradient for {pixels} \
                 pixels of {channels} channels",
                attributes.len(),
                self.vertices,
                g.size()
            )));
        }
        let ctx = self.ctx;
        let pool = self.pool();
        let attr = pool.storage(ctx, "attributes", attributes.len());
        ctx.write_f32(&attr, attributes);
        // The scatter targets start at zero.
        let grad_attr = pool.zeroed(ctx, "grad attributes", attributes.len());
        let grad_pos = pool.zeroed(ctx, "grad positions", self.vertices * 3);
        let grad_bary = pool.zeroed(ctx, "grad barycentrics", pixels.max(1) * 4);
        self.write_params(channels as u32);
        let bind = ctx.bind(
            &self.rasterizer.grad_layout,
            &[
                &self.params,
                &self.triangles,
                &self.verts,
                &self.ids,
                &self.bary_depth,
                &attr,
                g,
                &grad_attr,
                &grad_pos,
                &grad_bary,
            ],
        );
        let r = self.rasterizer;
        r.run(&bind, &[(&r.interpolate_backward, pixels as u32), (&r.to_world, self.vertices as u32)]);
        pool.give([attr]);
        Ok((grad_attr, grad_pos, grad_bary))
    }

    /// nvdiffrast's `antialias` on the device (`Frame::antialias`): `channels` colour values per pixel; the
    /// topology must be of this frame's mesh. Submitted, not waited for; [`GpuAntialiased::read`] reads the image.
    pub fn antialias(&self, topology: &GpuTopology, color: &[f32], channels: usize) -> Result<GpuAntialiased<'_>> {
        let pixels = (self.width * self.height) as usize;
        if color.len() != pixels * channels {
            return Err(Error::Invalid(format!(
                "GPU antialias: {} colour values for {pixels} pixels of {channels} channels",
                color.len()
            )));
        }
        let col = self.pool().storage(self.ctx, "colour", color.len());
        self.ctx.write_f32(&col, color);
        self.antialias_buffer(topology, col, channels)
    }

    /// [`antialias`](Self::antialias) of an image already on the device (e.g. from
    /// [`interpolate_on_device`](Self::interpolate_on_device)), `channels` floats per pixel.
    pub fn antialias_buffer(
        &self,
        topology: &GpuTopology,
        color: wgpu::Buffer,
        channels: usize,
    ) -> Result<GpuAntialiased<'_>> {
        let pixels = (self.width * self.height) as usize;
        if (color.size() as usize) < pixels * channels * 4 {
            return Err(Error::Invalid(format!(
                "GPU antialias: a {}-byte colour buffer for {pixels} pixels of {channels} channels",
                color.size()
            )));
        }
        if topology.triangles != self.triangle_count {
            return Err(Error::Invalid("GPU antialias: topology of another mesh".into()));
        }
        let ctx = self.ctx;
        let limit = ctx.device.limits().max_storage_buffer_binding_size as usize;
        if pixels * 2 * PAIR_WORDS * 4 > limit {
            return Err(Error::Invalid(format!(
                "GPU antialias: the {}-byte pair buffer exceeds the device's binding limit of {limit}",
                pixels * 2 * PAIR_WORDS * 4
            )));
        }
        // The candidates' indirect dispatch is one-dimensional.
        if pixels > 65_535 * WORKGROUP as usize {
            return Err(Error::Invalid(format!("GPU antialias: {pixels} pixels exceed one indirect dispatch")));
        }
        let pool = self.pool();
        let pairs = pool.storage(ctx, "antialias pairs", pixels.max(1) * 2 * PAIR_WORDS);
        let out = pool.storage(ctx, "antialiased", pixels * channels);
        // The candidate count starts at 0.
        let work = pool.zeroed(ctx, "antialias candidates", 4 + pixels);
        use wgpu::BufferUsages as U;
        let args = pool.take(ctx, "antialias dispatch", 16, U::INDIRECT | U::COPY_DST);
        self.write_params(channels as u32);
        let bind = ctx.bind(
            &self.rasterizer.aa_layout,
            &[
                &self.params,
                &self.triangles,
                &self.verts,
                &self.ids,
                &self.bary_depth,
                &topology.neighbours,
                &color,
                &pairs,
                &out,
                &work,
            ],
        );
        let r = self.rasterizer;
        r.run_with_indirect(
            &bind,
            &[(&r.aa_candidates, pixels as u32), (&r.aa_args, 1)],
            (&r.aa_pairs, &work, &args),
            &[(&r.aa_blend, (pixels * channels) as u32)],
        );
        Ok(GpuAntialiased { frame: self, channels, color, out, pairs, work, args })
    }

    /// Waits for the device.
    pub fn wait(&self) {
        self.ctx.wait();
    }
}

impl Drop for GpuAntialiased<'_> {
    fn drop(&mut self) {
        self.frame.pool().give([
            self.color.clone(),
            self.out.clone(),
            self.pairs.clone(),
            self.work.clone(),
            self.args.clone(),
        ]);
    }
}

impl GpuAntialiased<'_> {
    /// The antialiased image, read back.
    pub fn read(&self) -> Vec<f32> {
        let f = self.frame;
        f.ctx.read_f32(&self.out, (f.width * f.height) as usize * self.channels)
    }

    /// Backward on the device, read back: ∂L/∂colour and ∂L/∂(world positions), as `Frame::antialias_backward`.
    pub fn backward(&self, grad_out: &[f32]) -> Result<(Vec<f32>, Vec<[f32; 3]>)> {
        let (gc, gp) = self.backward_on_device(grad_out)?;
        let f = self.frame;
        let p = f.ctx.read_f32(&gp, f.vertices * 3);
        let color = f.ctx.read_f32(&gc, grad_out.len());
        f.pool().give([gc, gp]);
        Ok((color, p.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()))
    }

    /// [`backward`](Self::backward) without the readback (for timing): the buffers of ∂L/∂colour (per pixel) and
    /// ∂L/∂(world positions) (3 per vertex).
    pub fn backward_on_device(&self, grad_out: &[f32]) -> Result<(wgpu::Buffer, wgpu::Buffer)> {
        let f = self.frame;
        let pixels = (f.width * f.height) as usize;
        if grad_out.len() != pixels * self.channels {
            return Err(Error::Invalid(format!(
                "GPU antialias backward: {} gradient values for {pixels} pixels of {} channels",
                grad_out.len(),
                self.channels
            )));
        }
        let (ctx, pool) = (f.ctx, f.pool());
        let g = pool.storage(ctx, "grad antialiased", grad_out.len());
        ctx.write_f32(&g, grad_out);
        let grad_color = pool.storage(ctx, "grad colour", grad_out.len());
        // The scatter target starts at zero.
        let grad_screen = pool.zeroed(ctx, "grad screen", f.vertices * 2);
        let grad_pos = pool.storage(ctx, "grad positions", f.vertices * 3);
        f.write_params(self.channels as u32);
        let r = f.rasterizer;
        let bind = ctx.bind(
            &r.aa_grad_layout,
            &[&f.params, &f.verts, &self.pairs, &self.color, &g, &grad_color, &grad_screen, &grad_pos, &self.work],
        );
        r.run_with_indirect(
            &bind,
            &[(&r.aa_grad_color, (pixels * self.channels) as u32)],
            (&r.aa_grad_pairs, &self.work, &self.args),
            &[(&r.aa_grad_world, f.vertices as u32)],
        );
        pool.give([g, grad_screen]);
        Ok((grad_color, grad_pos))
    }

    /// The number of blended pixel pairs (the CPU's `pairs.len()`).
    pub fn pair_count(&self) -> usize {
        let f = self.frame;
        let slots = f.ctx.read_f32(&self.pairs, (f.width * f.height) as usize * 2 * PAIR_WORDS);
        slots.chunks_exact(PAIR_WORDS).filter(|s| s[0].to_bits() != NO_TRIANGLE).count()
    }
}

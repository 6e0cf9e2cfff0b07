//! The wgpu backend of the neural fields: the same encoding, MLP and Adam as the CPU reference, as WGSL compute
//! kernels (`shaders/`). Parameters, gradients and Adam moments stay on the device between steps; the caller
//! uploads points and ∂L/∂out and reads back what it needs.
//!
//! Results match the CPU within float rounding: the hash-table gradient is summed with a compare-exchange float
//! add (order varies from run to run), the MLP gradient by a fixed two-stage reduction.

use super::adam::Adam;
use super::network::{Field, FieldGrads};
use crate::{Error, Result};
use std::future::Future;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Wake};

const COMMON: &str = include_str!("../../../shaders/field_common.wgsl");
const HASH_GRID: &str = include_str!("../../../shaders/hash_grid.wgsl");
const MLP: &str = include_str!("../../../shaders/mlp.wgsl");
const ADAM: &str = include_str!("../../../shaders/adam.wgsl");

const WORKGROUP: u32 = 64;
/// Readback buffers kept between reads.
const STAGING_KEPT: usize = 8;
/// Points per partial sum of the MLP weight gradient: the CPU block, so both backends add in the same order.
const GRAD_CHUNK: u32 = super::CPU_BLOCK as u32;

/// Runs a future to completion on this thread (wgpu's native futures are ready at once or after a poll).
fn block_on<F: Future>(future: F) -> F::Output {
    struct Unpark(std::thread::Thread);
    impl Wake for Unpark {
        fn wake(self: Arc<Self>) {
            self.0.unpark();
        }
    }
    let waker = Arc::new(Unpark(std::thread::current())).into();
    let mut cx = Context::from_waker(&waker);
    let mut future = std::pin::pin!(future);
    loop {
        match future.as_mut().poll(&mut cx) {
            Poll::Ready(v) => return v,
            Poll::Pending => std::thread::park(),
        }
    }
}

/// A wgpu device for compute.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    /// Buffers created so far (a step loop that reuses its buffers keeps this still).
    created: AtomicUsize,
    /// Readback buffers, kept for the next read.
    staging: Mutex<Vec<wgpu::Buffer>>,
}

impl GpuContext {
    /// The first Vulkan adapter (`WGPU_BACKEND` may narrow the choice). On a machine without a GPU this is Mesa's
    /// lavapipe, which `cargo xtask setup` installs.
    pub fn new() -> Result<Self> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        if std::env::var_os("WGPU_BACKEND").is_none() {
            desc.backends = wgpu::Backends::VULKAN;
        }
        let instance = wgpu::Instance::new(desc);
        let adapter = block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            ..Default::default()
        }))
        .map_err(|e| {
            Error::Invalid(format!(
                "no GPU adapter for the wgpu field backend ({e}); run `cargo xtask setup`, which installs the Vulkan \
                 software driver (Debian packages mesa-vulkan-drivers and libvulkan1)"
            ))
        })?;
        let info = adapter.get_info();
        let limits = adapter.limits();
        if limits.max_storage_buffers_per_shader_stage < 9 {
            return Err(Error::Invalid(format!(
                "GPU adapter {} allows {} storage buffers per stage, the field kernels need 9",
                info.name, limits.max_storage_buffers_per_shader_stage
            )));
        }
        let (device, queue) = block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("lifelike field"),
            required_limits: limits,
            ..Default::default()
        }))
        .map_err(|e| Error::Invalid(format!("GPU adapter {}: cannot open a device: {e}", info.name)))?;
        Ok(GpuContext { device, queue, info, created: AtomicUsize::new(0), staging: Mutex::new(Vec::new()) })
    }

    pub fn adapter_name(&self) -> String {
        format!("{} ({:?}, {:?})", self.info.name, self.info.device_type, self.info.backend)
    }

    /// A software rasterizer posing as a GPU (Mesa's lavapipe): correct, and slower than the CPU path.
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// How many buffers this context has created.
    pub fn buffers_created(&self) -> usize {
        self.created.load(Ordering::Relaxed)
    }

    /// Waits until all submitted work is done.
    pub fn wait(&self) {
        self.device.poll(wgpu::PollType::wait_indefinitely()).expect("GPU device lost");
    }

    pub(crate) fn pipeline(
        &self,
        module: &wgpu::ShaderModule,
        layout: &wgpu::PipelineLayout,
        entry: &str,
    ) -> wgpu::ComputePipeline {
        self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(entry),
            layout: Some(layout),
            module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        })
    }

    /// A bind-group layout of a uniform at binding 0 and storage buffers after it (true: read-only).
    pub(crate) fn layout(&self, storage: &[bool]) -> wgpu::BindGroupLayout {
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }];
        for (i, &read_only) in storage.iter().enumerate() {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding: i as u32 + 1,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        self.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: None, entries: &entries })
    }

    pub(crate) fn bind(&self, layout: &wgpu::BindGroupLayout, buffers: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
            .collect();
        self.device.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout, entries: &entries })
    }

    pub(crate) fn buffer(&self, label: &str, bytes: usize, usage: wgpu::BufferUsages) -> wgpu::Buffer {
        self.created.fetch_add(1, Ordering::Relaxed);
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            // Bindings may not be empty; round up to whole u32 words.
            size: (bytes.max(4).div_ceil(4) * 4) as u64,
            usage,
            mapped_at_creation: false,
        })
    }

    pub(crate) fn storage(&self, label: &str, floats: usize) -> wgpu::Buffer {
        use wgpu::BufferUsages as U;
        self.buffer(label, floats * 4, U::STORAGE | U::COPY_DST | U::COPY_SRC)
    }

    pub(crate) fn read_f32(&self, buffer: &wgpu::Buffer, floats: usize) -> Vec<f32> {
        if floats == 0 {
            return Vec::new();
        }
        let bytes = (floats * 4) as u64;
        let kept = {
            let mut free = self.staging.lock().expect("staging pool");
            let best = free.iter().enumerate().filter(|(_, b)| b.size() >= bytes).min_by_key(|(_, b)| b.size());
            best.map(|(i, _)| i).map(|i| free.swap_remove(i))
        };
        let staging = kept.unwrap_or_else(|| {
            self.buffer("readback", floats * 4, wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST)
        });
        let mut enc = self.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(buffer, 0, &staging, 0, bytes);
        self.queue.submit([enc.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, ..bytes, move |r| {
            let _ = tx.send(r);
        });
        self.wait();
        rx.recv().expect("map callback").expect("GPU readback");
        let view = staging.get_mapped_range(..bytes).expect("mapped range");
        let out = view.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
        drop(view);
        staging.unmap();
        let mut free = self.staging.lock().expect("staging pool");
        free.push(staging);
        if free.len() > STAGING_KEPT {
            // The smallest goes: the largest serves every read.
            let smallest = (0..free.len()).min_by_key(|&i| free[i].size()).expect("not empty");
            free.swap_remove(smallest);
        }
        out
    }

    pub(crate) fn write_f32(&self, buffer: &wgpu::Buffer, data: &[f32]) {
        if !data.is_empty() {
            let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
            self.queue.write_buffer(buffer, 0, &bytes);
        }
    }
}

/// Workgroup counts covering `threads` threads, spilling into y past the 65535 limit of one dimension.
fn groups(threads: u32) -> (u32, u32) {
    let wg = threads.div_ceil(WORKGROUP).max(1);
    let x = wg.min(65_535);
    (x, wg.div_ceil(x))
}

fn words(values: &[u32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

struct AdamGroup {
    uniform: wgpu::Buffer,
    m: wgpu::Buffer,
    v: wgpu::Buffer,
    bind: wgpu::BindGroup,
    len: usize,
}

/// A field resident on the GPU, with room for batches of up to `max_batch` points.
pub struct GpuField<'a> {
    ctx: &'a GpuContext,
    field: Field<f32>,
    max_batch: usize,
    n: usize,
    want_dx: bool,
    meta: wgpu::Buffer,
    points: wgpu::Buffer,
    table: wgpu::Buffer,
    mlp: wgpu::Buffer,
    grad_table: wgpu::Buffer,
    grad_mlp: wgpu::Buffer,
    out: wgpu::Buffer,
    d_out: wgpu::Buffer,
    d_x: wgpu::Buffer,
    grid_bind: wgpu::BindGroup,
    mlp_bind: wgpu::BindGroup,
    encode_forward: wgpu::ComputePipeline,
    encode_backward: wgpu::ComputePipeline,
    mlp_forward: wgpu::ComputePipeline,
    mlp_backward: wgpu::ComputePipeline,
    mlp_partials: wgpu::ComputePipeline,
    mlp_reduce: wgpu::ComputePipeline,
    adam_pipeline: wgpu::ComputePipeline,
    adam_layout: wgpu::BindGroupLayout,
    adam: Option<[AdamGroup; 2]>,
}

impl<'a> GpuField<'a> {
    /// Uploads `field` (its parameters; the gradients start at zero).
    pub fn new(ctx: &'a GpuContext, field: &Field<f32>, max_batch: usize) -> Result<Self> {
        let cfg = field.config();
        cfg.validate()?;
        let (d, w, no, nh) = (field.dims(), field.grid.output_dim(), field.outputs(), cfg.mlp.hidden_per_point());
        let limit = ctx.device.limits().max_storage_buffer_binding_size as usize;
        let biggest = (max_batch * w.max(nh + no)).max(field.grid.table.len()) * 4;
        if biggest > limit {
            return Err(Error::Invalid(format!(
                "GPU field: a {biggest}-byte buffer exceeds the device's binding limit of {limit}"
            )));
        }
        let dev = &ctx.device;
        let chunks = max_batch.div_ceil(GRAD_CHUNK as usize);
        let meta = ctx.buffer("meta", 64, wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST);
        let levels: Vec<u32> = field
            .grid
            .levels
            .iter()
            .flat_map(|l| [l.resolution, l.offset as u32, l.size as u32, u32::from(l.dense)])
            .collect();
        let level_info =
            ctx.buffer("levels", levels.len() * 4, wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST);
        ctx.queue.write_buffer(&level_info, 0, &words(&levels));
        let points = ctx.storage("points", max_batch * d);
        let table = ctx.storage("table", field.grid.table.len());
        let mlp = ctx.storage("mlp", field.mlp.params.len());
        let enc = ctx.storage("enc", max_batch * w);
        let d_enc = ctx.storage("d_enc", max_batch * w);
        let grad_table = ctx.storage("grad table", field.grid.table.len());
        let grad_mlp = ctx.storage("grad mlp", field.mlp.params.len());
        let d_x = ctx.storage("d_x", max_batch * d);
        let hidden = ctx.storage("hidden", max_batch * nh);
        let out = ctx.storage("out", max_batch * no);
        let d_out = ctx.storage("d_out", max_batch * no);
        let delta = ctx.storage("delta", max_batch * (nh + no));
        let partials = ctx.storage("partials", chunks * field.mlp.params.len());
        ctx.write_f32(&table, &field.grid.table);
        ctx.write_f32(&mlp, &field.mlp.params);

        let module = |name: &str, src: String| {
            dev.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            })
        };
        let grid_module = module("hash_grid.wgsl", format!("{COMMON}\n{HASH_GRID}"));
        let mlp_module = module("mlp.wgsl", format!("{COMMON}\n{MLP}"));
        let adam_module = module("adam.wgsl", ADAM.to_string());
        let grid_layout = ctx.layout(&[true, true, true, false, true, false, false]);
        let mlp_layout = ctx.layout(&[true, true, false, false, true, false, false, false, false]);
        let adam_layout = ctx.layout(&[false, true, false, false]);
        let pl = |l: &wgpu::BindGroupLayout| {
            dev.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: None,
                bind_group_layouts: &[Some(l)],
                immediate_size: 0,
            })
        };
        let (grid_pl, mlp_pl, adam_pl) = (pl(&grid_layout), pl(&mlp_layout), pl(&adam_layout));
        let grid_bind = ctx.bind(&grid_layout, &[&meta, &level_info, &points, &table, &enc, &d_enc, &grad_table, &d_x]);
        let mlp_bind =
            ctx.bind(&mlp_layout, &[&meta, &mlp, &enc, &hidden, &out, &d_out, &delta, &d_enc, &grad_mlp, &partials]);
        Ok(GpuField {
            encode_forward: ctx.pipeline(&grid_module, &grid_pl, "encode_forward"),
            encode_backward: ctx.pipeline(&grid_module, &grid_pl, "encode_backward"),
            mlp_forward: ctx.pipeline(&mlp_module, &mlp_pl, "mlp_forward"),
            mlp_backward: ctx.pipeline(&mlp_module, &mlp_pl, "mlp_backward"),
            mlp_partials: ctx.pipeline(&mlp_module, &mlp_pl, "mlp_weight_partials"),
            mlp_reduce: ctx.pipeline(&mlp_module, &mlp_pl, "mlp_weight_reduce"),
            adam_pipeline: ctx.pipeline(&adam_module, &adam_pl, "adam_step"),
            ctx,
            field: field.clone(),
            max_batch,
            n: 0,
            want_dx: false,
            meta,
            points,
            table,
            mlp,
            grad_table,
            grad_mlp,
            out,
            d_out,
            d_x,
            grid_bind,
            mlp_bind,
            adam_layout,
            adam: None,
        })
    }

    fn write_meta(&self) {
        let c = &self.field.mlp.config;
        let g = &self.field.grid.config;
        let chunks = (self.n as u32).div_ceil(GRAD_CHUNK);
        self.ctx.queue.write_buffer(
            &self.meta,
            0,
            &words(&[
                self.n as u32,
                g.dims,
                g.levels,
                g.features_per_level,
                c.inputs,
                c.outputs,
                c.width,
                c.layers,
                c.hidden.gpu_code(),
                c.output.gpu_code(),
                u32::from(self.want_dx),
                GRAD_CHUNK,
                self.field.mlp.params.len() as u32,
                chunks,
                0,
                0,
            ]),
        );
    }

    /// Sets the batch: n points of D coordinates (n <= max_batch).
    pub fn upload_points(&mut self, x: &[f32]) {
        let n = x.len() / self.field.dims();
        assert!(n <= self.max_batch, "GPU field: batch of {n} exceeds max_batch {}", self.max_batch);
        self.n = n;
        self.ctx.write_f32(&self.points, x);
        self.write_meta();
    }

    /// ∂L/∂out for the current batch (n · outputs).
    pub fn upload_d_out(&mut self, d_out: &[f32]) {
        assert_eq!(d_out.len(), self.n * self.field.outputs(), "GPU field: d_out must hold n · outputs values");
        self.ctx.write_f32(&self.d_out, d_out);
    }

    fn run(&self, passes: &[(&wgpu::ComputePipeline, &wgpu::BindGroup, u32)]) {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            for (pipeline, bind, threads) in passes {
                let (x, y) = groups(*threads);
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, Some(*bind), &[]);
                pass.dispatch_workgroups(x, y, 1);
            }
        }
        self.ctx.queue.submit([enc.finish()]);
    }

    /// Encoding and MLP forward of the current batch.
    pub fn forward(&mut self) {
        let n = self.n as u32;
        self.run(&[(&self.encode_forward, &self.grid_bind, n), (&self.mlp_forward, &self.mlp_bind, n)]);
    }

    /// Backward of the current batch after [`forward`](Self::forward): adds ∂L/∂params into the device's
    /// gradients; with `want_dx`, also writes ∂L/∂x (read it with [`read_d_x`](Self::read_d_x)).
    pub fn backward(&mut self, want_dx: bool) {
        if want_dx != self.want_dx {
            self.want_dx = want_dx;
            self.write_meta();
        }
        let n = self.n as u32;
        let p = self.field.mlp.params.len() as u32;
        let chunks = n.div_ceil(GRAD_CHUNK);
        self.run(&[
            (&self.mlp_backward, &self.mlp_bind, n),
            (&self.mlp_partials, &self.mlp_bind, p * chunks),
            (&self.mlp_reduce, &self.mlp_bind, p),
            (&self.encode_backward, &self.grid_bind, n),
        ]);
    }

    /// Replaces the device's gradients (for gradients computed elsewhere, and to test Adam alone).
    pub fn upload_grads(&mut self, grads: &FieldGrads<f32>) {
        assert_eq!(grads.table.len(), self.field.grid.table.len(), "GPU field: table gradient size");
        assert_eq!(grads.mlp.len(), self.field.mlp.params.len(), "GPU field: MLP gradient size");
        self.ctx.write_f32(&self.grad_table, &grads.table);
        self.ctx.write_f32(&self.grad_mlp, &grads.mlp);
    }

    pub fn zero_grads(&mut self) {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        enc.clear_buffer(&self.grad_table, 0, None);
        enc.clear_buffer(&self.grad_mlp, 0, None);
        self.ctx.queue.submit([enc.finish()]);
    }

    /// One Adam step on the device. The first call uploads `adam`'s moments; later calls keep them on the
    /// device (read them back with [`read_adam`](Self::read_adam)). `adam.step` advances as on the CPU.
    pub fn adam_step(&mut self, adam: &mut Adam) {
        assert_eq!(adam.groups.len(), 2, "GPU field: Adam needs the table and MLP groups of Adam::for_field");
        if self.adam.is_none() {
            let ctx = self.ctx;
            let make = |gi: usize, param: &wgpu::Buffer, grad: &wgpu::Buffer| {
                let len = adam.groups[gi].len;
                let uniform = ctx.buffer("adam step", 32, wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST);
                let m = ctx.storage("adam m", len);
                let v = ctx.storage("adam v", len);
                ctx.write_f32(&m, &adam.m[gi]);
                ctx.write_f32(&v, &adam.v[gi]);
                let bind = ctx.bind(&self.adam_layout, &[&uniform, param, grad, &m, &v]);
                AdamGroup { uniform, m, v, bind, len }
            };
            self.adam = Some([make(0, &self.table, &self.grad_table), make(1, &self.mlp, &self.grad_mlp)]);
        }
        let groups = self.adam.as_ref().unwrap();
        for (gi, g) in groups.iter().enumerate() {
            let spec = &adam.groups[gi];
            let k = adam.constants(spec.lr);
            let mut bytes = words(&[g.len as u32, u32::from(spec.sparse)]);
            for f in [k.step_size, k.inv_sqrt_bc2, k.beta1, k.beta2, k.epsilon, spec.weight_decay] {
                bytes.extend_from_slice(&f.to_le_bytes());
            }
            self.ctx.queue.write_buffer(&g.uniform, 0, &bytes);
        }
        self.run(&[
            (&self.adam_pipeline, &groups[0].bind, groups[0].len as u32),
            (&self.adam_pipeline, &groups[1].bind, groups[1].len as u32),
        ]);
        adam.step += 1;
    }

    pub fn outputs(&self) -> usize {
        self.field.outputs()
    }

    pub fn read_outputs(&self) -> Vec<f32> {
        self.ctx.read_f32(&self.out, self.n * self.field.outputs())
    }

    pub fn read_d_x(&self) -> Vec<f32> {
        self.ctx.read_f32(&self.d_x, self.n * self.field.dims())
    }

    pub fn read_grads(&self) -> FieldGrads<f32> {
        FieldGrads {
            table: self.ctx.read_f32(&self.grad_table, self.field.grid.table.len()),
            mlp: self.ctx.read_f32(&self.grad_mlp, self.field.mlp.params.len()),
        }
    }

    /// The field with the device's current parameters.
    pub fn read_field(&self) -> Field<f32> {
        let mut f = self.field.clone();
        f.grid.table = self.ctx.read_f32(&self.table, f.grid.table.len());
        f.mlp.params = self.ctx.read_f32(&self.mlp, f.mlp.params.len());
        f
    }

    /// Copies the device's Adam moments into `adam` (for saving).
    pub fn read_adam(&self, adam: &mut Adam) {
        if let Some(groups) = &self.adam {
            for (gi, g) in groups.iter().enumerate() {
                adam.m[gi] = self.ctx.read_f32(&g.m, g.len);
                adam.v[gi] = self.ctx.read_f32(&g.v, g.len);
            }
        }
    }
}

//! The 3D preview on wgpu, inside egui through an `egui_wgpu` paint callback ([`AvatarPaint`]): the avatar is
//! posed on the CPU as for the CPU preview ([`crate::avatar`]: its clips, linear blend skinning), then drawn with
//! a depth test into an offscreen target in the callback's `prepare` (egui's own render pass has no depth
//! buffer), and put into egui's pass by `paint`. Framing and shading are the CPU preview's, so both draw the same
//! picture ([`GpuAvatar::render_rgba`] reads it back for the test and the bench). Where no wgpu adapter exists
//! the UI keeps the CPU preview.

use crate::avatar::{AvatarModel, View, framing};
use eframe::egui;
use eframe::egui_wgpu::{self, CallbackResources, CallbackTrait, ScreenDescriptor, wgpu};
use std::sync::Arc;

/// Offscreen colour: plain Unorm, so the shader's sRGB byte arithmetic lands as the CPU preview's bytes.
const FRAME_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// position, normal, uv.
const VERTEX_FLOATS: usize = 8;

/// The uniform block of the scene shader (see `avatar_gpu.wgsl`).
#[repr(C)]
#[derive(Clone, Copy)]
struct SceneUniform {
    world_to_camera: [[f32; 4]; 4],
    intrinsics: [f32; 4],
    size: [f32; 4],
    light: [f32; 4],
}

impl SceneUniform {
    fn bytes(&self) -> Vec<u8> {
        let floats: Vec<f32> = self
            .world_to_camera
            .iter()
            .flatten()
            .chain(&self.intrinsics)
            .chain(&self.size)
            .chain(&self.light)
            .copied()
            .collect();
        floats.iter().flat_map(|f| f.to_le_bytes()).collect()
    }
}

/// One model's buffers on the device.
struct Uploaded {
    /// Which model (the `Arc`'s address and the file's size: a new file is a new upload).
    key: (usize, usize),
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
    scene_group: wgpu::BindGroup,
}

/// The offscreen target of one size.
struct Target {
    size: [u32; 2],
    colour: wgpu::Texture,
    colour_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    blit_group: wgpu::BindGroup,
}

/// The pipelines and what they draw; lives in egui_wgpu's callback resources.
pub struct GpuAvatar {
    scene_pipeline: wgpu::RenderPipeline,
    blit_pipeline: wgpu::RenderPipeline,
    scene_layout: wgpu::BindGroupLayout,
    blit_layout: wgpu::BindGroupLayout,
    uniform: wgpu::Buffer,
    blit_uniform: wgpu::Buffer,
    nearest: wgpu::Sampler,
    linear: wgpu::Sampler,
    model: Option<Uploaded>,
    target: Option<Target>,
}

impl GpuAvatar {
    /// For egui's target format (`RenderState::target_format`); egui's pass must have one sample and no depth
    /// (eframe's defaults and kittest's).
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue, target_format: wgpu::TextureFormat) -> GpuAvatar {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("avatar preview"),
            source: wgpu::ShaderSource::Wgsl(include_str!("avatar_gpu.wgsl").into()),
        });
        let entry = |binding, visibility, ty| wgpu::BindGroupLayoutEntry { binding, visibility, ty, count: None };
        let uniform_ty = wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: false,
            min_binding_size: None,
        };
        let texture_ty = wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable: true },
            view_dimension: wgpu::TextureViewDimension::D2,
            multisampled: false,
        };
        let sampler_ty = wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering);
        let both = wgpu::ShaderStages::VERTEX_FRAGMENT;
        let scene_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("avatar scene"),
            entries: &[entry(0, both, uniform_ty), entry(1, both, texture_ty), entry(2, both, sampler_ty)],
        });
        let blit_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("avatar blit"),
            entries: &[entry(0, both, texture_ty), entry(1, both, sampler_ty), entry(2, both, uniform_ty)],
        });
        let layout = |l: &wgpu::BindGroupLayout| {
            device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: None,
                bind_group_layouts: &[Some(l)],
                immediate_size: 0,
            })
        };
        let attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2];
        let scene_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("avatar scene"),
            layout: Some(&layout(&scene_layout)),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_scene"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: (VERTEX_FLOATS * 4) as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &attributes,
                })],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_scene"),
                compilation_options: Default::default(),
                targets: &[Some(FRAME_FORMAT.into())],
            }),
            multiview_mask: None,
            cache: None,
        });
        let blit_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("avatar blit"),
            layout: Some(&layout(&blit_layout)),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_blit"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: None,
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_blit"),
                compilation_options: Default::default(),
                targets: &[Some(target_format.into())],
            }),
            multiview_mask: None,
            cache: None,
        });
        let buffer = |label, size| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let uniform = buffer("avatar scene uniform", 112);
        let blit_uniform = buffer("avatar blit uniform", 16);
        let srgb = if target_format.is_srgb() { 1.0f32 } else { 0.0 };
        let blit_bytes: Vec<u8> = [srgb, 0.0, 0.0, 0.0].iter().flat_map(|f| f.to_le_bytes()).collect();
        let sampler = |filter| {
            device.create_sampler(&wgpu::SamplerDescriptor {
                address_mode_u: wgpu::AddressMode::Repeat,
                address_mode_v: wgpu::AddressMode::Repeat,
                mag_filter: filter,
                min_filter: filter,
                ..Default::default()
            })
        };
        let nearest = sampler(wgpu::FilterMode::Nearest);
        let linear = sampler(wgpu::FilterMode::Linear);
        queue.write_buffer(&blit_uniform, 0, &blit_bytes);
        GpuAvatar {
            scene_pipeline,
            blit_pipeline,
            scene_layout,
            blit_layout,
            uniform,
            blit_uniform,
            nearest,
            linear,
            model: None,
            target: None,
        }
    }

    /// Uploads `model`'s triangles and texture unless they are there already.
    fn upload(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, model: &Arc<AvatarModel>) {
        let key = (Arc::as_ptr(model) as usize, model.file_bytes);
        if self.model.as_ref().is_some_and(|m| m.key == key) {
            return;
        }
        let indices: Vec<u8> = model.triangles.iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
        let index_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("avatar indices"),
            size: indices.len().max(4) as u64,
            usage: wgpu::BufferUsages::INDEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        queue.write_buffer(&index_buffer, 0, &indices);
        let vertices = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("avatar vertices"),
            size: (model.positions.len().max(1) * VERTEX_FLOATS * 4) as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let (rgb, (w, h)) = model.texture();
        let rgba: Vec<u8> = rgb.chunks_exact(3).flat_map(|c| [c[0], c[1], c[2], 255]).collect();
        let size = wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 };
        let texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("avatar albedo"),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            // Unorm, not sRGB: the shader works on the sRGB bytes, as the CPU preview does.
            format: wgpu::TextureFormat::Rgba8Unorm,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            &rgba,
            wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(4 * w), rows_per_image: Some(h) },
            size,
        );
        let view = texture.create_view(&Default::default());
        let scene_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("avatar scene"),
            layout: &self.scene_layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: self.uniform.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(&view) },
                wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::Sampler(&self.nearest) },
            ],
        });
        self.model = Some(Uploaded {
            key,
            vertices,
            indices: index_buffer,
            index_count: (model.triangles.len() * 3) as u32,
            scene_group,
        });
    }

    /// The offscreen target of `size`, made when the size changes.
    fn target(&mut self, device: &wgpu::Device, size: [u32; 2]) {
        if self.target.as_ref().is_some_and(|t| t.size == size) {
            return;
        }
        let extent = wgpu::Extent3d { width: size[0], height: size[1], depth_or_array_layers: 1 };
        let texture = |label, format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: extent,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let colour = texture(
            "avatar frame",
            FRAME_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT
                | wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = texture("avatar depth", DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT);
        let colour_view = colour.create_view(&Default::default());
        let blit_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("avatar blit"),
            layout: &self.blit_layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(&colour_view) },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::Sampler(&self.linear) },
                wgpu::BindGroupEntry { binding: 2, resource: self.blit_uniform.as_entire_binding() },
            ],
        });
        let depth_view = depth.create_view(&Default::default());
        self.target = Some(Target { size, colour, colour_view, depth_view, blit_group });
    }

    /// Poses the avatar and draws it into the offscreen target (`size` pixels, on `background`).
    fn draw(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        model: &Arc<AvatarModel>,
        view: &View,
        size: [u32; 2],
        background: [u8; 3],
    ) -> wgpu::CommandBuffer {
        self.upload(device, queue, model);
        self.target(device, size);
        let (camera, light) = framing(model, view, size[0], size[1]);
        let (positions, normals) = model.skin(&model.joint_matrices(view.clip, view.time));
        let mut vertices = Vec::with_capacity(positions.len() * VERTEX_FLOATS * 4);
        for ((p, n), uv) in positions.iter().zip(&normals).zip(&model.uvs) {
            for f in [p.x, p.y, p.z, n.x, n.y, n.z, uv.x, uv.y] {
                vertices.extend_from_slice(&f.to_le_bytes());
            }
        }
        // Near and far planes around the avatar (the camera frames its bounds).
        let centre = 0.5 * (model.bounds.0 + model.bounds.1);
        let reach = (model.bounds.1 - model.bounds.0).length();
        let distance = camera.world_to_camera.transform_point3(centre).z;
        let (near, far) = ((distance - reach).max(0.05), distance + reach);
        let uniform = SceneUniform {
            world_to_camera: glam::Mat4::from(camera.world_to_camera).to_cols_array_2d(),
            intrinsics: [camera.fx, camera.fy, camera.cx, camera.cy],
            size: [size[0] as f32, size[1] as f32, near, far],
            light: [light.x, light.y, light.z, 0.0],
        };
        let m = self.model.as_ref().expect("uploaded above");
        let t = self.target.as_ref().expect("made above");
        queue.write_buffer(&m.vertices, 0, &vertices);
        queue.write_buffer(&self.uniform, 0, &uniform.bytes());
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("avatar") });
        {
            let [r, g, b] = background.map(|c| c as f64 / 255.0);
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("avatar"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &t.colour_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a: 1.0 }),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &t.depth_view,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.scene_pipeline);
            pass.set_bind_group(0, &m.scene_group, &[]);
            pass.set_vertex_buffer(0, m.vertices.slice(..));
            pass.set_index_buffer(m.indices.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..m.index_count, 0, 0..1);
        }
        encoder.finish()
    }

    /// Draws the avatar as the preview does and reads the picture back: RGBA8, `width` x `height` (the test
    /// against the CPU preview, the bench).
    #[allow(clippy::too_many_arguments)]
    pub fn render_rgba(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        model: &Arc<AvatarModel>,
        view: &View,
        width: u32,
        height: u32,
        background: [u8; 3],
    ) -> Vec<u8> {
        let drawn = self.draw(device, queue, model, view, [width, height], background);
        let row = (4 * width).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("avatar readback"),
            size: (row * height) as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = device.create_command_encoder(&Default::default());
        let t = self.target.as_ref().expect("drawn");
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &t.colour,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &staging,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(row),
                    rows_per_image: Some(height),
                },
            },
            wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
        );
        queue.submit([drawn, encoder.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        device.poll(wgpu::PollType::wait_indefinitely()).expect("GPU device lost");
        rx.recv().expect("map callback").expect("readback");
        let mapped = staging.slice(..).get_mapped_range().expect("mapped readback");
        let mut out = Vec::with_capacity((4 * width * height) as usize);
        for y in 0..height as usize {
            let start = y * row as usize;
            out.extend_from_slice(&mapped[start..start + 4 * width as usize]);
        }
        out
    }
}

/// The paint callback of one preview frame: what to draw, at which resolution.
pub struct AvatarPaint {
    pub model: Arc<AvatarModel>,
    pub view: View,
    /// The offscreen picture's pixels (the screen rectangle's times the render scale).
    pub size: [u32; 2],
    pub background: [u8; 3],
}

impl CallbackTrait for AvatarPaint {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &ScreenDescriptor,
        _egui_encoder: &mut wgpu::CommandEncoder,
        resources: &mut CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        match resources.get_mut::<GpuAvatar>() {
            Some(gpu) => vec![gpu.draw(device, queue, &self.model, &self.view, self.size, self.background)],
            None => Vec::new(),
        }
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &CallbackResources,
    ) {
        let Some(gpu) = resources.get::<GpuAvatar>() else { return };
        let Some(t) = &gpu.target else { return };
        pass.set_pipeline(&gpu.blit_pipeline);
        pass.set_bind_group(0, &t.blit_group, &[]);
        pass.draw(0..3, 0..1);
    }
}

/// Installs the wgpu preview in an egui wgpu render state (eframe's, kittest's); the UI then draws the 3D
/// preview through [`AvatarPaint`].
pub fn install(render_state: &egui_wgpu::RenderState) {
    let gpu = GpuAvatar::new(&render_state.device, &render_state.queue, render_state.target_format);
    render_state.renderer.write().callback_resources.insert(gpu);
}

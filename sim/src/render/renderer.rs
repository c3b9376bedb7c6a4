//! The wgpu renderer: device, pipelines and buffers made once, then one
//! submission and one read-back per call to [`Renderer::render`].
//!
//! All views of a call share one colour target, stacked top to bottom (view
//! `k` in rows `y_k .. y_k + height_k`, drawn through a viewport), so a
//! stereo pair is one render pass, one copy and one read-back. A blurred
//! image is the sum of its sub-frames, each drawn with weight 1/N: sub-frame
//! 0 of every view in the first pass overwrites; each later sub-frame gets
//! a depth-only pass, then a pass that adds the visible surface by blending
//! (depth test `GreaterEqual` against that depth, so nothing hidden is
//! added, whatever the draw order).

use std::sync::mpsc;

use bytemuck::{Pod, Zeroable};
use half::slice::{HalfBitsSliceExt, HalfFloatSliceExt};
use muse_core::lie::SE3;
use nalgebra::Matrix4;

use super::lighting::{LightGains, LightingSpec};
use super::scene::{BOX_VERTICES, Vertex, build_scene, push_dynamic_box};
use super::texture::{Atlas, MIP_LEVELS};
use super::view::{DynamicBox, RadianceImage, View};
use crate::dynamics::arena::Arena;

/// Most point lights a scene may have.
pub const MAX_LIGHTS: usize = 64;
/// Colour target: blendable on every adapter, half the read-back of f32,
/// 11-bit mantissa (relative precision 4.9e-4).
const TARGET_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R16Float;
/// Bytes per texel of [`TARGET_FORMAT`].
const TARGET_TEXEL_BYTES: u32 = 2;
/// Depth: 32-bit float with reversed z (see `PinholeCamera::clip_from_camera`).
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Errors of the renderer.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No adapter at all, not even a software one.
    #[error(
        "no GPU or software Vulkan/GL adapter found: on Debian install mesa-vulkan-drivers and libvulkan1 (llvmpipe)"
    )]
    NoAdapter,
    /// The adapter would not open a device.
    #[error("adapter {adapter} would not open a device: {source}")]
    RequestDevice {
        /// The adapter's description.
        adapter: String,
        /// wgpu's reason.
        #[source]
        source: wgpu::RequestDeviceError,
    },
    /// wgpu rejected a resource or pipeline while the renderer was set up.
    #[error("GPU setup failed while {stage}: {message}")]
    Setup {
        /// What was being made.
        stage: &'static str,
        /// wgpu's message.
        message: String,
    },
    /// Mapping the read-back buffer failed.
    #[error("reading the rendered images back failed: {0}")]
    ReadBack(String),
    /// The arena cannot be textured (a degenerate room).
    #[error("arena of size {size_m:?} m cannot be laid out in a texture atlas")]
    Atlas {
        /// The room size, m.
        size_m: [f64; 3],
    },
    /// A lighting value is out of range.
    #[error("lighting: {field} = {value} must be finite and >= 0")]
    BadLighting {
        /// The field, e.g. `lights[2].intensity`.
        field: String,
        /// Its value.
        value: f64,
    },
    /// More lights than the shader holds.
    #[error("lighting has {count} lights; the renderer supports at most {max}")]
    TooManyLights {
        /// Lights given.
        count: usize,
        /// [`MAX_LIGHTS`].
        max: usize,
    },
    /// The gains do not match the lights.
    #[error("light gains give {got} light gains but the scene has {expected} lights")]
    GainCount {
        /// Lights in the scene.
        expected: usize,
        /// Gains given.
        got: usize,
    },
    /// A gain is negative or not finite.
    #[error("light gains: {field} = {value} must be finite and >= 0")]
    BadGain {
        /// `ambient` or `lights[i]`.
        field: String,
        /// Its value.
        value: f64,
    },
    /// A view cannot be rendered.
    #[error("view {view}: {reason}")]
    BadView {
        /// Index of the view.
        view: usize,
        /// What is wrong.
        reason: String,
    },
    /// A dynamic box cannot be drawn.
    #[error("dynamic box {index}: {reason}")]
    BadDynamicBox {
        /// Index of the box.
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// The views together need a larger target than the adapter allows.
    #[error(
        "views need a {width} x {height} target (views stacked top to bottom); the adapter allows {max} per side"
    )]
    TargetTooLarge {
        /// Widest view, pixels.
        width: u32,
        /// Sum of the view heights, pixels.
        height: u32,
        /// The adapter's largest texture side, pixels.
        max: u32,
    },
}

/// One draw's uniform: a view at one sub-frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct Draw {
    clip_from_world: [[f32; 4]; 4],
    weight: f32,
    pad: [f32; 3],
}

/// The colour and depth targets of one layout of views, with the buffer
/// they are read back through.
struct Target {
    width: u32,
    height: u32,
    color: wgpu::Texture,
    color_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    readback: wgpu::Buffer,
    padded_row_bytes: u32,
}

/// Headless renderer of one arena: device, pipelines, scene buffers and
/// targets, made once and reused for every frame.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    adapter_info: wgpu::AdapterInfo,
    max_texture_side: u32,
    opaque: wgpu::RenderPipeline,
    depth_only: wgpu::RenderPipeline,
    additive: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    globals: wgpu::Buffer,
    atlas_view: wgpu::TextureView,
    vertices: wgpu::Buffer,
    vertex_capacity: usize,
    static_vertex_count: usize,
    draws: wgpu::Buffer,
    draw_capacity: usize,
    draw_stride: u64,
    bind_group: wgpu::BindGroup,
    target: Option<Target>,
    lighting: LightingSpec,
    clothing_uv: [f32; 4],
    texel_m: f64,
    scratch_vertices: Vec<Vertex>,
    scratch_draws: Vec<u8>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("adapter", &self.adapter_description())
            .field("static_vertices", &self.static_vertex_count)
            .field("texel_m", &self.texel_m)
            .finish_non_exhaustive()
    }
}

/// Picks the adapter: `WGPU_ADAPTER_NAME` (a substring of the name) if set
/// and found, else a high-performance adapter (or as `WGPU_POWER_PREF`
/// says), else the fallback (software) adapter. `WGPU_BACKEND` limits the
/// backends (see [`wgpu::InstanceDescriptor::with_env`]).
fn pick_adapter(instance: &wgpu::Instance) -> Result<wgpu::Adapter, RenderError> {
    if let Ok(adapter) = pollster::block_on(wgpu::util::initialize_adapter_from_env(instance, None))
    {
        return Ok(adapter);
    }
    for force_fallback_adapter in [false, true] {
        let options = wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::from_env()
                .unwrap_or(wgpu::PowerPreference::HighPerformance),
            force_fallback_adapter,
            ..Default::default()
        };
        if let Ok(adapter) = pollster::block_on(instance.request_adapter(&options)) {
            return Ok(adapter);
        }
    }
    Err(RenderError::NoAdapter)
}

fn check_lighting(lighting: &LightingSpec) -> Result<(), RenderError> {
    if lighting.lights.len() > MAX_LIGHTS {
        return Err(RenderError::TooManyLights {
            count: lighting.lights.len(),
            max: MAX_LIGHTS,
        });
    }
    let mut values = vec![("ambient".to_owned(), lighting.ambient)];
    for (i, light) in lighting.lights.iter().enumerate() {
        values.push((format!("lights[{i}].intensity"), light.intensity));
        for (k, p) in light.position_m.iter().enumerate() {
            if !p.is_finite() {
                return Err(RenderError::BadLighting {
                    field: format!("lights[{i}].position_m[{k}]"),
                    value: *p,
                });
            }
        }
    }
    match values.into_iter().find(|(_, v)| !v.is_finite() || *v < 0.0) {
        Some((field, value)) => Err(RenderError::BadLighting { field, value }),
        None => Ok(()),
    }
}

fn check_pose(pose: &SE3) -> bool {
    pose.translation.vector.iter().all(|c| c.is_finite())
        && pose.rotation.coords.iter().all(|c| c.is_finite())
}

/// Column-major f32 copy of a matrix, as WGSL's `mat4x4<f32>` reads it.
fn to_columns(m: &Matrix4<f64>) -> [[f32; 4]; 4] {
    std::array::from_fn(|c| std::array::from_fn(|r| m[(r, c)] as f32))
}

/// The WGSL of `shader.wgsl` with the atlas size and the lights filled in:
/// lights `4 g .. 4 g + 3` are group `g`, their positions constants, their
/// weights `globals.weights[g]`; missing lights of the last group sit 1 km
/// up with weight 0.
fn shader_source(lighting: &LightingSpec, atlas: &Atlas) -> String {
    let template = include_str!("shader.wgsl");
    let groups = lighting.lights.chunks(4).len().max(1);
    let mut lights = String::new();
    for (g, chunk) in lighting.lights.chunks(4).enumerate() {
        let axis = |k: usize| {
            let values: Vec<String> = (0..4)
                .map(|i| {
                    let far = if k == 2 { 1000.0 } else { 0.0 };
                    let value = chunk.get(i).map_or(far, |light| light.position_m[k] as f32);
                    format!("{value:?}")
                })
                .collect();
            values.join(", ")
        };
        lights.push_str(&format!(
            "{{
        let lx = vec4<f32>({}) - p.x;
        let ly = vec4<f32>({}) - p.y;
        let lz = vec4<f32>({}) - p.z;
        let inv = inverseSqrt(max(lx * lx + ly * ly + lz * lz, vec4<f32>(1e-8)));
        let facing = max(n.x * lx + n.y * ly + n.z * lz, vec4<f32>(0.0));
        irradiance += dot(facing * inv * inv * inv, globals.weights[{g}]);
    }}
    ",
            axis(0),
            axis(1),
            axis(2)
        ));
    }
    template
        .replace(
            "const ATLAS_SIZE: vec2<f32> = vec2<f32>(1.0, 1.0);",
            &format!(
                "const ATLAS_SIZE: vec2<f32> = vec2<f32>({:?}, {:?});",
                atlas.width as f32, atlas.height as f32
            ),
        )
        .replace(
            "const MAX_LOD: f32 = 5.0;",
            &format!("const MAX_LOD: f32 = {:?};", (MIP_LEVELS - 1) as f32),
        )
        .replace(
            "const LIGHT_GROUPS: u32 = 1u;",
            &format!("const LIGHT_GROUPS: u32 = {groups}u;"),
        )
        .replace("// LIGHTS\n", &lights)
}

/// Bytes of the globals uniform for `lights` lights: the ambient term
/// padded to a vec4, then one vec4 of weights per group of four lights.
fn globals_size(lights: usize) -> u64 {
    16 * (1 + lights.div_ceil(4).max(1) as u64)
}

impl Renderer {
    /// Builds the scene (room + obstacles, procedurally textured from
    /// `texture_seed`) on a wgpu device. Takes about a quarter of a second
    /// (device creation) plus the texture painting.
    pub fn new(
        arena: &Arena,
        lighting: &LightingSpec,
        texture_seed: u64,
    ) -> Result<Self, RenderError> {
        check_lighting(lighting)?;
        let scene = build_scene(arena, texture_seed).ok_or(RenderError::Atlas {
            size_m: arena.spec.size_m,
        })?;

        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pick_adapter(&instance)?;
        let adapter_info = adapter.get_info();
        // The least any adapter offers, raised to this adapter's texture
        // sizes (the atlas's mip chain is 6144 texels wide) and lowered to
        // its uniform alignment (smaller per-draw uniforms).
        let limits = wgpu::Limits::downlevel_defaults()
            .using_resolution(adapter.limits())
            .using_alignment(adapter.limits());
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("muse render"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|source| RenderError::RequestDevice {
            adapter: describe(&adapter_info),
            source,
        })?;

        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("arena shader"),
            source: wgpu::ShaderSource::Wgsl(shader_source(lighting, &scene.atlas).into()),
        });
        let draw_size = std::mem::size_of::<Draw>() as u64;
        let draw_stride =
            draw_size.next_multiple_of(u64::from(limits.min_uniform_buffer_offset_alignment));
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("arena bindings"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: wgpu::BufferSize::new(globals_size(
                            lighting.lights.len(),
                        )),
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: true,
                        min_binding_size: wgpu::BufferSize::new(draw_size),
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Uint,
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("arena pipeline layout"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        // `compare` and `write` set the depth test; `blend` None is an
        // opaque write, `shaded` false a depth-only pipeline.
        let pipeline = |label: &'static str, compare, write, blend, shaded: bool| {
            let color_targets = [Some(wgpu::ColorTargetState {
                format: TARGET_FORMAT,
                blend,
                write_mask: wgpu::ColorWrites::RED,
            })];
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some("vs_main"),
                    compilation_options: Default::default(),
                    buffers: &[Some(wgpu::VertexBufferLayout {
                        array_stride: std::mem::size_of::<Vertex>() as u64,
                        step_mode: wgpu::VertexStepMode::Vertex,
                        attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2],
                    })],
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    front_face: wgpu::FrontFace::Ccw,
                    cull_mode: Some(wgpu::Face::Back),
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(write),
                    depth_compare: Some(compare),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: shaded.then(|| wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some("fs_main"),
                    compilation_options: Default::default(),
                    targets: &color_targets,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let opaque = pipeline("radiance", wgpu::CompareFunction::Greater, true, None, true);
        let depth_only = pipeline("depth", wgpu::CompareFunction::Greater, true, None, false);
        let add = wgpu::BlendComponent {
            src_factor: wgpu::BlendFactor::One,
            dst_factor: wgpu::BlendFactor::One,
            operation: wgpu::BlendOperation::Add,
        };
        // Adds only the surface the depth-only pass found nearest (the
        // vertex shader's position is @invariant, so both passes compute
        // the same depth; GreaterEqual passes it, anything behind fails).
        let additive = pipeline(
            "radiance added",
            wgpu::CompareFunction::GreaterEqual,
            false,
            Some(wgpu::BlendState {
                color: add,
                alpha: add,
            }),
            true,
        );

        let chain = scene.atlas.packed_chain();
        let chain_size = wgpu::Extent3d {
            width: chain.width,
            height: chain.height,
            depth_or_array_layers: 1,
        };
        let atlas_texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("albedo mip chain"),
            size: chain_size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rg32Uint,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &atlas_texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            bytemuck::cast_slice(&chain.texels),
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(8 * chain.width),
                rows_per_image: Some(chain.height),
            },
            chain_size,
        );
        let atlas_view = atlas_texture.create_view(&Default::default());
        let globals = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("globals"),
            size: globals_size(lighting.lights.len()),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let static_vertex_count = scene.vertices.len();
        let vertex_capacity = static_vertex_count + BOX_VERTICES;
        let vertices = vertex_buffer(&device, vertex_capacity);
        queue.write_buffer(&vertices, 0, bytemuck::cast_slice(&scene.vertices));
        let draw_capacity = 4;
        let draws = draw_buffer(&device, draw_capacity, draw_stride);
        let bind_group = bind_group(&device, &layout, &globals, &draws, &atlas_view);
        if let Some(error) = pollster::block_on(scope.pop()) {
            return Err(RenderError::Setup {
                stage: "creating the pipelines and the scene",
                message: error.to_string(),
            });
        }

        Ok(Self {
            device,
            queue,
            adapter_info,
            max_texture_side: limits.max_texture_dimension_2d,
            opaque,
            depth_only,
            additive,
            layout,
            globals,
            atlas_view,
            vertices,
            vertex_capacity,
            static_vertex_count,
            draws,
            draw_capacity,
            draw_stride,
            bind_group,
            target: None,
            lighting: lighting.clone(),
            clothing_uv: scene.clothing_uv,
            texel_m: scene.texel_m,
            scratch_vertices: Vec::new(),
            scratch_draws: Vec::new(),
        })
    }

    /// The adapter in words, e.g. "llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan,
    /// Cpu)".
    pub fn adapter_description(&self) -> String {
        describe(&self.adapter_info)
    }

    /// Texel size of the static surfaces' textures, m (0.01 unless the
    /// arena is too large for the atlas).
    pub fn texel_m(&self) -> f64 {
        self.texel_m
    }

    /// The lighting the renderer was built with.
    pub fn lighting(&self) -> &LightingSpec {
        &self.lighting
    }

    /// Renders each view (typically the two eyes of a stereo pair) with the
    /// given light gains and the dynamic boxes of this frame: one
    /// submission and one read-back for all views. Returns one image per
    /// view, in order; an empty `views` gives an empty vector.
    pub fn render(
        &mut self,
        views: &[View<'_>],
        gains: &LightGains,
        dynamic: &[DynamicBox],
    ) -> Result<Vec<RadianceImage>, RenderError> {
        self.check_inputs(views, gains, dynamic)?;
        if views.is_empty() {
            return Ok(Vec::new());
        }
        let width = views.iter().map(|v| v.camera.width).max().unwrap_or(0);
        let height = views.iter().map(|v| v.camera.height).sum::<u32>();
        if width > self.max_texture_side || height > self.max_texture_side {
            return Err(RenderError::TargetTooLarge {
                width,
                height,
                max: self.max_texture_side,
            });
        }
        let target = self.take_target(width, height);
        self.write_globals(gains);
        let vertex_count = self.write_dynamic_boxes(dynamic);
        let draw_index = self.write_draws(views);

        let mut encoder = self.device.create_command_encoder(&Default::default());
        let subframes = views
            .iter()
            .map(|v| v.world_from_camera.len())
            .max()
            .unwrap_or(0);
        for subframe in 0..subframes {
            let first = subframe == 0;
            if !first {
                // Depth of this sub-frame first, so that the additive pass
                // adds exactly the visible surface once per pixel.
                let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("sub-frame depth"),
                    color_attachments: &[],
                    depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                        view: &target.depth_view,
                        depth_ops: Some(wgpu::Operations {
                            load: wgpu::LoadOp::Clear(0.0),
                            store: wgpu::StoreOp::Store,
                        }),
                        stencil_ops: None,
                    }),
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                });
                pass.set_pipeline(&self.depth_only);
                self.draw_views(&mut pass, views, &draw_index, subframe, vertex_count);
            }
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("sub-frame radiance"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &target.color_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: if first {
                            wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT)
                        } else {
                            wgpu::LoadOp::Load
                        },
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &target.depth_view,
                    depth_ops: Some(wgpu::Operations {
                        load: if first {
                            wgpu::LoadOp::Clear(0.0)
                        } else {
                            wgpu::LoadOp::Load
                        },
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(if first { &self.opaque } else { &self.additive });
            self.draw_views(&mut pass, views, &draw_index, subframe, vertex_count);
        }
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &target.color,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &target.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(target.padded_row_bytes),
                    rows_per_image: Some(target.height),
                },
            },
            wgpu::Extent3d {
                width: target.width,
                height: target.height,
                depth_or_array_layers: 1,
            },
        );
        self.queue.submit([encoder.finish()]);
        let images = self.read_back(&target, views);
        self.target = Some(target);
        images
    }

    /// Records the draws of one sub-frame of every view that has it, each
    /// through its viewport: near things first, so that depth testing
    /// spares the shading of what they hide (people, then the static scene,
    /// whose obstacles come before the room).
    fn draw_views(
        &self,
        pass: &mut wgpu::RenderPass<'_>,
        views: &[View<'_>],
        draw_index: &[usize],
        subframe: usize,
        vertex_count: usize,
    ) {
        pass.set_vertex_buffer(0, self.vertices.slice(..));
        let mut top = 0;
        for (view, first_draw) in views.iter().zip(draw_index) {
            let camera = view.camera;
            if subframe < view.world_from_camera.len() {
                pass.set_viewport(
                    0.0,
                    top as f32,
                    camera.width as f32,
                    camera.height as f32,
                    0.0,
                    1.0,
                );
                pass.set_scissor_rect(0, top, camera.width, camera.height);
                let offset = (first_draw + subframe) as u64 * self.draw_stride;
                pass.set_bind_group(0, &self.bind_group, &[offset as u32]);
                pass.draw(self.static_vertex_count as u32..vertex_count as u32, 0..1);
                pass.draw(0..self.static_vertex_count as u32, 0..1);
            }
            top += camera.height;
        }
    }

    /// Validates a frame's inputs against the scene.
    fn check_inputs(
        &self,
        views: &[View<'_>],
        gains: &LightGains,
        dynamic: &[DynamicBox],
    ) -> Result<(), RenderError> {
        if gains.lights.len() != self.lighting.lights.len() {
            return Err(RenderError::GainCount {
                expected: self.lighting.lights.len(),
                got: gains.lights.len(),
            });
        }
        let named = std::iter::once(("ambient".to_owned(), gains.ambient)).chain(
            gains
                .lights
                .iter()
                .enumerate()
                .map(|(i, g)| (format!("lights[{i}]"), *g)),
        );
        for (field, value) in named {
            if !value.is_finite() || value < 0.0 {
                return Err(RenderError::BadGain { field, value });
            }
        }
        for (view, v) in views.iter().enumerate() {
            if let Some(reason) = v.camera.invalid_reason() {
                return Err(RenderError::BadView { view, reason });
            }
            if v.world_from_camera.is_empty() {
                return Err(RenderError::BadView {
                    view,
                    reason: "world_from_camera has no pose".to_owned(),
                });
            }
            if let Some(k) = v.world_from_camera.iter().position(|p| !check_pose(p)) {
                return Err(RenderError::BadView {
                    view,
                    reason: format!("world_from_camera[{k}] is not finite"),
                });
            }
        }
        for (index, b) in dynamic.iter().enumerate() {
            if !check_pose(&b.world_from_box) {
                return Err(RenderError::BadDynamicBox {
                    index,
                    reason: "world_from_box is not finite".to_owned(),
                });
            }
            if b.half_extents_m.iter().any(|h| !h.is_finite() || *h < 0.0) {
                return Err(RenderError::BadDynamicBox {
                    index,
                    reason: format!(
                        "half_extents_m {:?} must be finite and >= 0",
                        b.half_extents_m
                    ),
                });
            }
        }
        Ok(())
    }

    /// The targets for a `width` x `height` layout: the last ones if they
    /// fit, else new ones.
    fn take_target(&mut self, width: u32, height: u32) -> Target {
        if let Some(target) = self
            .target
            .take_if(|t| t.width == width && t.height == height)
        {
            return target;
        }
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let texture = |label, format, usage| {
            self.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let color = texture(
            "radiance target",
            TARGET_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = texture(
            "depth",
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        let padded_row_bytes =
            (width * TARGET_TEXEL_BYTES).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("read-back"),
            size: u64::from(padded_row_bytes) * u64::from(height),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Target {
            width,
            height,
            color_view: color.create_view(&Default::default()),
            color,
            depth_view: depth.create_view(&Default::default()),
            readback,
            padded_row_bytes,
        }
    }

    /// Uploads the ambient term and light weights with this frame's gains,
    /// 1/pi folded in (layout of [`globals_size`]).
    fn write_globals(&self, gains: &LightGains) {
        let inv_pi = 1.0 / std::f64::consts::PI;
        let mut globals = vec![0f32; globals_size(self.lighting.lights.len()) as usize / 4];
        globals[0] = (gains.ambient * self.lighting.ambient * inv_pi) as f32;
        for ((slot, light), gain) in globals[4..]
            .iter_mut()
            .zip(&self.lighting.lights)
            .zip(&gains.lights)
        {
            *slot = (gain * light.intensity * inv_pi) as f32;
        }
        self.queue
            .write_buffer(&self.globals, 0, bytemuck::cast_slice(&globals));
    }

    /// Uploads the dynamic boxes after the static triangles, growing the
    /// vertex buffer if needed; returns the vertices to draw.
    fn write_dynamic_boxes(&mut self, dynamic: &[DynamicBox]) -> usize {
        self.scratch_vertices.clear();
        for b in dynamic {
            push_dynamic_box(b, self.clothing_uv, &mut self.scratch_vertices);
        }
        let needed = self.static_vertex_count + self.scratch_vertices.len();
        if needed > self.vertex_capacity {
            let capacity = needed.next_power_of_two();
            let grown = vertex_buffer(&self.device, capacity);
            let mut encoder = self.device.create_command_encoder(&Default::default());
            let static_bytes = (self.static_vertex_count * std::mem::size_of::<Vertex>()) as u64;
            encoder.copy_buffer_to_buffer(&self.vertices, 0, &grown, 0, static_bytes);
            self.queue.submit([encoder.finish()]);
            self.vertices = grown;
            self.vertex_capacity = capacity;
        }
        if !self.scratch_vertices.is_empty() {
            let offset = (self.static_vertex_count * std::mem::size_of::<Vertex>()) as u64;
            self.queue.write_buffer(
                &self.vertices,
                offset,
                bytemuck::cast_slice(&self.scratch_vertices),
            );
        }
        needed
    }

    /// Uploads every (view, sub-frame) draw uniform, growing the buffer if
    /// needed; returns the index of each view's first sub-frame.
    fn write_draws(&mut self, views: &[View<'_>]) -> Vec<usize> {
        let mut first = Vec::with_capacity(views.len());
        let stride = self.draw_stride as usize;
        self.scratch_draws.clear();
        for view in views {
            first.push(self.scratch_draws.len() / stride);
            let clip_from_camera = view.camera.clip_from_camera();
            let weight = 1.0 / view.world_from_camera.len() as f32;
            for world_from_camera in view.world_from_camera {
                let clip_from_world =
                    clip_from_camera * world_from_camera.inverse().to_homogeneous();
                let draw = Draw {
                    clip_from_world: to_columns(&clip_from_world),
                    weight,
                    pad: [0.0; 3],
                };
                let start = self.scratch_draws.len();
                self.scratch_draws.resize(start + stride, 0);
                self.scratch_draws[start..start + std::mem::size_of::<Draw>()]
                    .copy_from_slice(bytemuck::bytes_of(&draw));
            }
        }
        let count = self.scratch_draws.len() / stride;
        if count > self.draw_capacity {
            self.draw_capacity = count.next_power_of_two();
            self.draws = draw_buffer(&self.device, self.draw_capacity, self.draw_stride);
            self.bind_group = bind_group(
                &self.device,
                &self.layout,
                &self.globals,
                &self.draws,
                &self.atlas_view,
            );
        }
        self.queue.write_buffer(&self.draws, 0, &self.scratch_draws);
        first
    }

    /// Waits for the submission, maps the read-back buffer and converts each
    /// view's rows to f32.
    fn read_back(
        &self,
        target: &Target,
        views: &[View<'_>],
    ) -> Result<Vec<RadianceImage>, RenderError> {
        let (sender, receiver) = mpsc::channel();
        target
            .readback
            .map_async(wgpu::MapMode::Read, .., move |result| {
                // A failed send only means read_back has already given up.
                let _ = sender.send(result);
            });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::ReadBack(e.to_string()))?;
        receiver
            .recv()
            .map_err(|e| RenderError::ReadBack(e.to_string()))?
            .map_err(|e| RenderError::ReadBack(e.to_string()))?;
        let images = match target.readback.get_mapped_range(..) {
            Ok(mapped) => decode_views(&mapped, target.padded_row_bytes, views),
            Err(e) => Err(RenderError::ReadBack(e.to_string())),
        };
        target.readback.unmap();
        images
    }
}

/// Splits the read-back rows (f16, `padded_row_bytes` apart) into one f32
/// image per view, views stacked top to bottom.
fn decode_views(
    mapped: &[u8],
    padded_row_bytes: u32,
    views: &[View<'_>],
) -> Result<Vec<RadianceImage>, RenderError> {
    // Rows start at multiples of 256 bytes of a mapping aligned to
    // wgpu::MAP_ALIGNMENT, so the cast to u16 does not fail.
    let bits: &[u16] =
        bytemuck::try_cast_slice(mapped).map_err(|e| RenderError::ReadBack(e.to_string()))?;
    let row_texels = (padded_row_bytes / TARGET_TEXEL_BYTES) as usize;
    let mut top = 0usize;
    let images = views
        .iter()
        .map(|view| {
            let (w, h) = (view.camera.width as usize, view.camera.height as usize);
            let mut pixels = vec![0f32; w * h];
            for (row, out) in pixels.chunks_exact_mut(w).enumerate() {
                let start = (top + row) * row_texels;
                bits[start..start + w]
                    .reinterpret_cast::<half::f16>()
                    .convert_to_f32_slice(out);
            }
            top += h;
            RadianceImage {
                width: view.camera.width,
                height: view.camera.height,
                pixels,
            }
        })
        .collect();
    Ok(images)
}

fn describe(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
}

fn vertex_buffer(device: &wgpu::Device, capacity: usize) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("vertices"),
        size: (capacity * std::mem::size_of::<Vertex>()) as u64,
        usage: wgpu::BufferUsages::VERTEX
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    })
}

fn draw_buffer(device: &wgpu::Device, capacity: usize, stride: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("draw uniforms"),
        size: capacity as u64 * stride,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

fn bind_group(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    globals: &wgpu::Buffer,
    draws: &wgpu::Buffer,
    atlas: &wgpu::TextureView,
) -> wgpu::BindGroup {
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("arena bind group"),
        layout,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: globals.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: draws,
                    offset: 0,
                    size: wgpu::BufferSize::new(std::mem::size_of::<Draw>() as u64),
                }),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: wgpu::BindingResource::TextureView(atlas),
            },
        ],
    })
}

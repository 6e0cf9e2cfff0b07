// The 3D preview on wgpu (ui/src/avatar_gpu.rs): the posed avatar with a depth test into an offscreen target,
// shaded exactly as the CPU preview (avatar.rs `render`): albedo in sRGB bytes times 0.45 + 0.65 max(n.l, 0).
// Then a blit of that target into egui's render pass, at the paint callback's viewport.

struct Scene {
    world_to_camera: mat4x4<f32>,
    // fx, fy, cx, cy: the pinhole of core's Camera (pixels, y down, z forward).
    intrinsics: vec4<f32>,
    // width, height (pixels), near, far (metres).
    size: vec4<f32>,
    light: vec4<f32>,
};

@group(0) @binding(0) var<uniform> scene: Scene;
@group(0) @binding(1) var albedo: texture_2d<f32>;
@group(0) @binding(2) var albedo_sampler: sampler;

struct Shaded {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) uv: vec2<f32>,
};

@vertex
fn vs_scene(@location(0) position: vec3<f32>, @location(1) normal: vec3<f32>, @location(2) uv: vec2<f32>) -> Shaded {
    let c = scene.world_to_camera * vec4<f32>(position, 1.0);
    let u = scene.intrinsics.x * c.x / c.z + scene.intrinsics.z;
    let v = scene.intrinsics.y * c.y / c.z + scene.intrinsics.w;
    let x = 2.0 * u / scene.size.x - 1.0;
    let y = 1.0 - 2.0 * v / scene.size.y;
    let near = scene.size.z;
    let far = scene.size.w;
    var out: Shaded;
    // clip.w = z: perspective-correct attributes; depth far/(far-near) (1 - near/z), in [0, 1].
    out.clip = vec4<f32>(x * c.z, y * c.z, far / (far - near) * (c.z - near), c.z);
    out.normal = normal;
    out.uv = uv;
    return out;
}

@fragment
fn fs_scene(i: Shaded) -> @location(0) vec4<f32> {
    let length2 = dot(i.normal, i.normal);
    var lit = 0.45;
    if (length2 > 0.0) {
        lit = 0.45 + 0.65 * max(dot(i.normal * inverseSqrt(length2), scene.light.xyz), 0.0);
    }
    let a = textureSample(albedo, albedo_sampler, i.uv).rgb;
    return vec4<f32>(min(a * lit, vec3<f32>(1.0)), 1.0);
}

@group(0) @binding(0) var frame: texture_2d<f32>;
@group(0) @binding(1) var frame_sampler: sampler;
// x: 1 when egui's target encodes to sRGB itself (the frame holds sRGB values, so they are decoded first).
@group(0) @binding(2) var<uniform> blit: vec4<f32>;

struct Blitted {
    @builtin(position) position: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

@vertex
fn vs_blit(@builtin(vertex_index) k: u32) -> Blitted {
    // One triangle over the whole viewport.
    let uv = vec2<f32>(f32((k << 1u) & 2u), f32(k & 2u));
    var out: Blitted;
    out.position = vec4<f32>(uv.x * 2.0 - 1.0, 1.0 - uv.y * 2.0, 0.0, 1.0);
    out.uv = uv;
    return out;
}

fn srgb_to_linear(c: vec3<f32>) -> vec3<f32> {
    let low = c / 12.92;
    let high = pow((c + 0.055) / 1.055, vec3<f32>(2.4));
    return select(high, low, c <= vec3<f32>(0.04045));
}

@fragment
fn fs_blit(i: Blitted) -> @location(0) vec4<f32> {
    let c = textureSample(frame, frame_sampler, i.uv).rgb;
    if (blit.x > 0.5) {
        return vec4<f32>(srgb_to_linear(c), 1.0);
    }
    return vec4<f32>(c, 1.0);
}

// Lambertian shading of the textured arena, linear radiance out.
//
// radiance = albedo * (ambient + sum_i w_i max(0, n . l_i) / d_i^2) * weight
// with 1/pi and the per-frame gains folded into `ambient` and `w_i` on the
// CPU, and `weight` = 1/N for one of the N sub-frames of a blurred image
// (they are summed by additive blending). No shadows.
//
// The renderer fills in the constants below and the lighting code at
// `// LIGHTS`: the lights' positions are constants of the shader, four
// lights per vec4 group (llvmpipe runs constant vec4 arithmetic about three
// times faster than a loop over a uniform array), and their per-frame
// weights come from `globals.weights[group]`.

const ATLAS_SIZE: vec2<f32> = vec2<f32>(1.0, 1.0);
const MAX_LOD: f32 = 5.0;
const LIGHT_GROUPS: u32 = 1u;

struct Globals {
    // gain * ambient / pi
    ambient: f32,
    pad0: f32,
    pad1: f32,
    pad2: f32,
    // gain * intensity / pi of lights 4 g .. 4 g + 3
    weights: array<vec4<f32>, LIGHT_GROUPS>,
};

struct Draw {
    clip_from_world: mat4x4<f32>,
    weight: f32,
};

@group(0) @binding(0) var<uniform> globals: Globals;
@group(0) @binding(1) var<uniform> draw: Draw;
// The atlas's mip chain in one image (see `PackedChain` in texture.rs):
// level k >= 1 at (ATLAS_SIZE.x, ATLAS_SIZE.y * (1 - 2^(1 - k))); texel
// (i, j) of level k holds, as 4 x unorm8 each, the level-k albedo of texels
// (i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1) in x and level k + 1's
// bilinear albedo at the same points in y: trilinear filtering from one
// load.
@group(0) @binding(2) var albedo_chain: texture_2d<u32>;

struct VertexOut {
    @builtin(position) @invariant clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) @interpolate(flat) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
};

@vertex
fn vs_main(
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
) -> VertexOut {
    var out: VertexOut;
    out.clip = draw.clip_from_world * vec4<f32>(position, 1.0);
    out.world = position;
    out.normal = normal;
    out.uv = uv;
    return out;
}

// Four unorm8 values (first in the low byte) to floats, through signed
// integers: unsigned-to-float conversion is several instructions on AVX2.
fn unpack_unorm8(x: u32) -> vec4<f32> {
    let bytes = (vec4<i32>(bitcast<i32>(x)) >> vec4<u32>(0u, 8u, 16u, 24u)) & vec4<i32>(255);
    return vec4<f32>(bytes) * (1.0 / 255.0);
}

// Trilinear albedo at level-0 texel coordinates `texel` (texel centres at
// half-integers) whose screen derivatives are `dx` and `dy`.
fn albedo_at(texel: vec2<f32>, dx: vec2<f32>, dy: vec2<f32>) -> f32 {
    // Level of detail 0.5 log2(rho^2) of the larger footprint axis, as a
    // GPU sampler takes it, with log2 taken piecewise linearly between
    // powers of two (exponent + mantissa - 1: continuous and monotone, so
    // the mip blend has no seams) from the float's bits: far cheaper than
    // log2 and exp2 on a CPU rasteriser. rho^2 >= 1 selects level 0 when
    // magnifying.
    let rho2 = max(max(dot(dx, dx), dot(dy, dy)), 1.0);
    let bits = bitcast<u32>(rho2);
    let mantissa = bitcast<f32>((bits & 0x007fffffu) | 0x3f800000u);
    let lod = min(0.5 * (f32(bits >> 23u) - 128.0 + mantissa), MAX_LOD);
    let level = floor(lod);
    let level_bits = u32(level);
    let scale = bitcast<f32>((127u - level_bits) << 23u);
    let origin = select(vec2<f32>(ATLAS_SIZE.x, ATLAS_SIZE.y * (1.0 - 2.0 * scale)), vec2<f32>(0.0), level_bits == 0u);
    let p = texel * scale - vec2<f32>(0.5);
    let base = floor(p);
    let f = p - base;
    let packed = textureLoad(albedo_chain, vec2<i32>(base + origin), 0);
    let quad = mix(unpack_unorm8(packed.x), unpack_unorm8(packed.y), lod - level);
    return mix(mix(quad.x, quad.y, f.x), mix(quad.z, quad.w, f.x), f.y);
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    // Trilinear filtering by hand, level of detail from the pixel's
    // footprint as a GPU sampler computes it.
    let texel = in.uv * ATLAS_SIZE;
    let albedo = albedo_at(texel, dpdx(texel), dpdy(texel));

    let p = in.world;
    let n = in.normal;
    var irradiance = globals.ambient;
    // LIGHTS
    return vec4<f32>(albedo * irradiance * draw.weight, 0.0, 0.0, 1.0);
}

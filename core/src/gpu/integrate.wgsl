// Projective TSDF and colour update of the touched blocks: the per-voxel rule of
// `integrate/update.rs` (sample, then InfiniTAM's running average), one workgroup per block,
// one invocation per row of 8 voxels along x.

struct Params {
    // Camera-frame displacement of one voxel step along world x, y, z (xyz used).
    e0: vec4<f32>,
    e1: vec4<f32>,
    e2: vec4<f32>,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: u32,
    height: u32,
    blocks: u32,
    grid_x: u32,
    depth_unit_m: f32,
    min_depth_m: f32,
    max_depth_m: f32,
    inv_mu: f32,
    max_weight: f32,
    colour_band: f32,
    has_colour: u32,
    pad: u32,
}

// Words of one block's record in `out`: 64 row masks, 512 state words, 512 colour words.
const RECORD: u32 = 1088u;
const TSDF_SCALE: f32 = 32767.0;

@group(0) @binding(0) var<uniform> p: Params;
// Depth in sensor units, two u16 pixels per word (pixel 2i in the low half).
@group(0) @binding(1) var<storage, read> depth: array<u32>;
// Colour, 3 bytes per pixel, packed little-endian into words.
@group(0) @binding(2) var<storage, read> colour: array<u32>;
// Per touched block: voxel (0,0,0) in the camera frame (xyz, f32 bits) and the block's slot (w).
@group(0) @binding(3) var<storage, read> blocks: array<vec4<u32>>;
// Resident voxels, 512 per slot: tsdf (i16, low half) | weight << 16 | colour weight << 24.
@group(0) @binding(4) var<storage, read_write> state: array<u32>;
// Resident colour, 512 per slot: r | g << 8 | b << 16.
@group(0) @binding(5) var<storage, read_write> rgb: array<u32>;
// Per touched block, its record: updated | negative << 8 per row, then state, then colour.
@group(0) @binding(6) var<storage, read_write> out: array<u32>;

fn colour_byte(i: u32) -> f32 {
    return f32((colour[i / 4u] >> (8u * (i % 4u))) & 0xffu);
}

@compute @workgroup_size(64)
fn integrate(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) row: u32) {
    let j = wid.y * p.grid_x + wid.x;
    if (j >= p.blocks) {
        return;
    }
    let b = blocks[j];
    let slot = b.w;
    let pz = bitcast<vec3<f32>>(b.xyz) + p.e2.xyz * f32(row / 8u);
    let py = pz + p.e1.xyz * f32(row % 8u);
    let base = slot * 512u + row * 8u;
    let record = j * RECORD;
    var updated = 0u;
    var negative = 0u;
    for (var x = 0u; x < 8u; x++) {
        let i = base + x;
        var s = state[i];
        var c = rgb[i];
        let pos = py + p.e0.xyz * f32(x);
        var take = pos.z > 0.0;
        var pixel = 0u;
        var f = 0.0;
        if (take) {
            let inv_z = 1.0 / pos.z;
            let uf = p.fx * pos.x * inv_z + p.cx + 0.5;
            let vf = p.fy * pos.y * inv_z + p.cy + 0.5;
            take = uf >= 0.0 && vf >= 0.0 && uf < f32(p.width) && vf < f32(p.height);
            if (take) {
                pixel = u32(vf) * p.width + u32(uf);
                let raw = (depth[pixel / 2u] >> (16u * (pixel % 2u))) & 0xffffu;
                let d = f32(raw) * p.depth_unit_m;
                take = !(raw == 0u || d < p.min_depth_m || d > p.max_depth_m);
                let f_raw = (d - pos.z) * p.inv_mu;
                take = take && !(f_raw < -1.0);
                f = min(f_raw, 1.0);
            }
        }
        if (take) {
            let tsdf_old = bitcast<i32>(s << 16u) >> 16u;
            let w_old = f32((s >> 16u) & 0xffu);
            var wc = f32(s >> 24u);
            let sdf = (f32(tsdf_old) / TSDF_SCALE * w_old + f) / (w_old + 1.0);
            let tsdf = i32(floor(sdf * TSDF_SCALE + 0.5));
            let w = min(w_old + 1.0, p.max_weight);
            if (p.has_colour != 0u && abs(f) <= p.colour_band) {
                var packed = 0u;
                for (var ch = 0u; ch < 3u; ch++) {
                    let stored = f32((c >> (8u * ch)) & 0xffu);
                    let avg = (stored * wc + colour_byte(3u * pixel + ch)) / (wc + 1.0);
                    packed |= u32(floor(avg + 0.5)) << (8u * ch);
                }
                c = packed;
                wc = min(wc + 1.0, p.max_weight);
            }
            s = (u32(tsdf) & 0xffffu) | (u32(w) << 16u) | (u32(wc) << 24u);
            state[i] = s;
            rgb[i] = c;
            updated |= 1u << x;
            negative |= u32(tsdf < 0) << x;
        }
        out[record + 64u + row * 8u + x] = s;
        out[record + 576u + row * 8u + x] = c;
    }
    out[record + row] = updated | (negative << 8u);
}

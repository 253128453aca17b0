// One dense layer, `out = act(input · W + bias)`. Each invocation computes one row's 16
// outputs of one column panel, accumulating four vec4s; a workgroup is 64 rows of one panel,
// so every invocation of it reads the same weights. W is the CPU kernels' packed layout:
// column panels of 16 outputs, `weight[(o / 16 · inputs + i) · 16 + o % 16]`, the bias zero
// padded. No workgroup memory or barrier: software rasterisers run those slowly, and the
// weights of one panel stay in cache on every device.

struct Layer {
    rows: u32,
    inputs: u32,
    outputs: u32,
    relu: u32,
}

@group(0) @binding(0) var<uniform> layer: Layer;
@group(0) @binding(1) var<storage, read> input: array<f32>;
@group(0) @binding(2) var<storage, read> weight: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(64)
fn dense(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let r = gid.x;
    let panel = wid.y;
    if (r >= layer.rows) {
        return;
    }
    var acc = array<vec4<f32>, 4>(vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0));
    let a_row = r * layer.inputs;
    let w_panel = panel * layer.inputs * 4u;
    for (var i = 0u; i < layer.inputs; i++) {
        let a = input[a_row + i];
        let w = w_panel + i * 4u;
        acc[0] += a * weight[w];
        acc[1] += a * weight[w + 1u];
        acc[2] += a * weight[w + 2u];
        acc[3] += a * weight[w + 3u];
    }
    for (var q = 0u; q < 4u; q++) {
        var v = acc[q] + bias[panel * 4u + q];
        if (layer.relu != 0u) {
            v = max(v, vec4(0.0));
        }
        for (var j = 0u; j < 4u; j++) {
            let o = panel * 16u + q * 4u + j;
            if (o < layer.outputs) {
                out[r * layer.outputs + o] = v[j];
            }
        }
    }
}

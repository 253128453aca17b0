// One dense layer, `out = act(input · W + bias)`, as a 16×16-tiled matrix product: each
// invocation computes one output, each workgroup a 16×16 tile of them, staging 16-wide tiles
// of the input rows and of W in workgroup memory. W is the CPU kernels' packed layout: column
// panels of 16 outputs, `weight[(o / 16 · inputs + i) · 16 + o % 16]`, the bias zero padded.

struct Layer {
    rows: u32,
    inputs: u32,
    outputs: u32,
    relu: u32,
}

const TILE: u32 = 16u;

@group(0) @binding(0) var<uniform> layer: Layer;
@group(0) @binding(1) var<storage, read> input: array<f32>;
@group(0) @binding(2) var<storage, read> weight: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

var<workgroup> a_tile: array<array<f32, 16>, 16>;
var<workgroup> w_tile: array<array<f32, 16>, 16>;

@compute @workgroup_size(16, 16)
fn dense(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let o = wid.x * TILE + lid.x;
    let r = wid.y * TILE + lid.y;
    let panel = wid.x * layer.inputs * TILE;
    var acc = 0.0;
    for (var t = 0u; t < layer.inputs; t += TILE) {
        let ia = t + lid.x;
        var a = 0.0;
        if (r < layer.rows && ia < layer.inputs) {
            a = input[r * layer.inputs + ia];
        }
        a_tile[lid.y][lid.x] = a;
        let iw = t + lid.y;
        var w = 0.0;
        if (iw < layer.inputs) {
            w = weight[panel + iw * TILE + lid.x];
        }
        w_tile[lid.y][lid.x] = w;
        workgroupBarrier();
        for (var k = 0u; k < TILE; k++) {
            acc += a_tile[lid.y][k] * w_tile[k][lid.x];
        }
        workgroupBarrier();
    }
    if (r < layer.rows && o < layer.outputs) {
        var v = acc + bias[o];
        if (layer.relu != 0u) {
            v = max(v, 0.0);
        }
        out[r * layer.outputs + o] = v;
    }
}

// The SVConv product `block_s = X_sᵀ · W_s` per supervoxel s, with the features X normalised
// per channel: `block[s, f, c] = Σ_k (x[s, k, f] − mean[f]) / std[f] · w[s, k, c]`, one
// invocation per output element.

struct Sizes {
    n: u32,
    k: u32,
    f: u32,
    c: u32,
    grid_x: u32,
}

@group(0) @binding(0) var<uniform> sizes: Sizes;
@group(0) @binding(1) var<storage, read> features: array<f32>;
@group(0) @binding(2) var<storage, read> weights: array<f32>;
// mean[f] at f, std[f] at F + f.
@group(0) @binding(3) var<storage, read> normalisation: array<f32>;
@group(0) @binding(4) var<storage, read_write> block: array<f32>;

@compute @workgroup_size(64)
fn combine(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let e = (wid.y * sizes.grid_x + wid.x) * 64u + lid;
    let fc = sizes.f * sizes.c;
    if (e >= sizes.n * fc) {
        return;
    }
    let s = e / fc;
    let f = (e % fc) / sizes.c;
    let c = e % sizes.c;
    let mean = normalisation[f];
    let sigma = normalisation[sizes.f + f];
    var acc = 0.0;
    for (var k = 0u; k < sizes.k; k++) {
        let x = (features[(s * sizes.k + k) * sizes.f + f] - mean) / sigma;
        acc += x * weights[(s * sizes.k + k) * sizes.c + c];
    }
    block[e] = acc;
}

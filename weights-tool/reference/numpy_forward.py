"""Independent NumPy (float64) forward of the Supervoxel-CNN in `svconv.py`, and the generator
of the committed test vectors in `weights-tool/tests/data/`.

BatchNorm is evaluated unfolded (eval mode: running statistics), so the Rust side, which folds
it at conversion, is checked against a different computation. Run:

    python -m venv /tmp/venv && /tmp/venv/bin/pip install numpy safetensors
    /tmp/venv/bin/python weights-tool/reference/numpy_forward.py weights-tool/tests/data

It writes `small_state_dict.safetensors` and `small_state_dict.npz` (the same `state_dict`,
names as in `svconv.py`) and `small_vectors.npz` (displacements, features, probabilities).
The architecture is small so the files stay well under 1 MB: weight net 3-8-16-32-64 as in the
paper, MLP F*64-32-32-M with K = 10 and M = 20.
"""

import sys
from pathlib import Path

import numpy as np
from safetensors.numpy import save_file

EPS = 1e-5
K, M = 10, 20
F = 9 + M
WEIGHT_NET = (3, 8, 16, 32, 64)
MLP_HIDDEN = (32, 32)
BATCH = 48


def dense_bn(rng, prefix, inputs, outputs, sd):
    scale = np.sqrt(2.0 / inputs)
    sd[f"{prefix}.linear.weight"] = rng.normal(0, scale, (outputs, inputs)).astype(np.float32)
    sd[f"{prefix}.linear.bias"] = rng.normal(0, 0.1, outputs).astype(np.float32)
    sd[f"{prefix}.bn.weight"] = rng.uniform(0.5, 1.5, outputs).astype(np.float32)
    sd[f"{prefix}.bn.bias"] = rng.normal(0, 0.1, outputs).astype(np.float32)
    sd[f"{prefix}.bn.running_mean"] = rng.normal(0, 0.1, outputs).astype(np.float32)
    sd[f"{prefix}.bn.running_var"] = rng.uniform(0.5, 2.0, outputs).astype(np.float32)
    sd[f"{prefix}.bn.num_batches_tracked"] = np.array(100, dtype=np.int64)


def make_state_dict(rng, features):
    sd = {}
    for i, (a, b) in enumerate(zip(WEIGHT_NET[:-1], WEIGHT_NET[1:])):
        dense_bn(rng, f"weight_net.{i}", a, b, sd)
    widths = [F * WEIGHT_NET[-1], *MLP_HIDDEN]
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        dense_bn(rng, f"mlp.{i}", a, b, sd)
    sd["classifier.weight"] = rng.normal(0, 2.0 / np.sqrt(widths[-1]), (M, widths[-1])).astype(np.float32)
    sd["classifier.bias"] = rng.normal(0, 0.1, M).astype(np.float32)
    flat = features.reshape(-1, F).astype(np.float64)
    sd["feature_mean"] = flat.mean(axis=0).astype(np.float32)
    sd["feature_std"] = (flat.std(axis=0) + 1e-3).astype(np.float32)
    sd["class_map_nyu40"] = np.array([1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 14, 16, 24, 28, 33,
                                      34, 36, 39], dtype=np.int64)
    sd["k_neighbours"] = np.array([K], dtype=np.int64)
    return sd


def dense_bn_relu(sd, prefix, x):
    g = lambda name: sd[f"{prefix}.{name}"].astype(np.float64)
    y = x @ g("linear.weight").T + g("linear.bias")
    y = (y - g("bn.running_mean")) / np.sqrt(g("bn.running_var") + EPS) * g("bn.weight") + g("bn.bias")
    return np.maximum(y, 0.0)


def forward(sd, displacements, features):
    w = displacements.astype(np.float64)
    for i in range(len(WEIGHT_NET) - 1):
        w = dense_bn_relu(sd, f"weight_net.{i}", w)
    x = (features.astype(np.float64) - sd["feature_mean"].astype(np.float64)) \
        / sd["feature_std"].astype(np.float64)
    block = np.einsum("bkf,bkc->bfc", x, w).reshape(len(x), -1)
    h = block
    for i in range(len(MLP_HIDDEN)):
        h = dense_bn_relu(sd, f"mlp.{i}", h)
    logits = h @ sd["classifier.weight"].astype(np.float64).T + sd["classifier.bias"]
    e = np.exp(logits - logits.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


def make_inputs(rng):
    centroids = rng.uniform(0, 4, (BATCH, K, 3))
    centroids[:, 1:] = centroids[:, :1] + rng.normal(0, 0.25, (BATCH, K - 1, 3))
    displacements = centroids[:, :1] - centroids                      # row 0 is zero
    normals = rng.normal(0, 1, (BATCH, K, 3))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    labels = rng.dirichlet(np.full(M, 0.3), (BATCH, K))
    colours = rng.uniform(0, 1, (BATCH, K, 3))
    features = np.concatenate([centroids, colours, normals, labels], axis=2)
    return displacements.astype(np.float32), features.astype(np.float32)


def main(out_dir):
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(20210406)
    displacements, features = make_inputs(rng)
    sd = make_state_dict(rng, features)
    save_file(sd, str(out / "small_state_dict.safetensors"))
    np.savez(out / "small_state_dict.npz", **sd)
    probabilities = forward(sd, displacements, features)
    np.savez(out / "small_vectors.npz", displacements=displacements, features=features,
             probabilities=probabilities)
    top = np.sort(probabilities, axis=1)
    print(f"wrote {out}: batch {BATCH}, max prob mean {top[:, -1].mean():.3f}, "
          f"min top-2 gap {(top[:, -1] - top[:, -2]).min():.4f}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "weights-tool/tests/data")

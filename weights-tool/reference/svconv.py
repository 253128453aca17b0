"""Reference PyTorch definition of the svseg Supervoxel-CNN (Huang et al., TOG 2021, §3.2).

This module defines the tensor names and shapes that `svseg-weights convert` reads from a
`state_dict` saved with `safetensors.torch.save_file(model.state_dict(), path)` (or `.npz`).
It is documentation and a training starting point; CI does not run it (torch is not installed
there). `numpy_forward.py` is an independent NumPy forward of the same network.

Inputs per supervoxel s_0 with K neighbours (neighbour 0 is s_0 itself):
  displacements (B, K, 3): centroid_0 - centroid_k in metres (the paper's sc_0 - sc_k);
  features (B, K, F), F = 9 + M: [position xyz (m), colour rgb (0..1), normal xyz,
  label distribution (M)], raw; the module normalises them with its feature_mean/std buffers.
Output: (B, M) class probabilities.
"""

import torch
from torch import nn


class DenseBnRelu(nn.Module):
    """Linear -> BatchNorm1d -> ReLU on the last axis (a 1x1 convolution in the paper)."""

    def __init__(self, inputs: int, outputs: int):
        super().__init__()
        self.linear = nn.Linear(inputs, outputs)
        self.bn = nn.BatchNorm1d(outputs)

    def forward(self, x):
        y = self.linear(x)
        shape = y.shape
        y = self.bn(y.reshape(-1, shape[-1])).reshape(shape)
        return torch.relu(y)


class SupervoxelCNN(nn.Module):
    """Weight net on displacements, X^T W per supervoxel, MLP, softmax."""

    def __init__(self, k_neighbours=10, classes=20, weight_net=(3, 8, 16, 32, 64),
                 mlp_hidden=(1024, 256, 128, 64), class_map_nyu40=None, residual=True,
                 fusion_weighting=True):
        super().__init__()
        self.classes = classes
        features = 9 + classes
        self.weight_net = nn.ModuleList(
            DenseBnRelu(a, b) for a, b in zip(weight_net[:-1], weight_net[1:]))
        widths = [features * weight_net[-1], *mlp_hidden]
        self.mlp = nn.ModuleList(DenseBnRelu(a, b) for a, b in zip(widths[:-1], widths[1:]))
        self.classifier = nn.Linear(widths[-1], classes)
        if class_map_nyu40 is None:
            class_map_nyu40 = list(range(1, classes + 1))
        self.register_buffer("feature_mean", torch.zeros(features))
        self.register_buffer("feature_std", torch.ones(features))
        self.register_buffer("class_map_nyu40", torch.tensor(class_map_nyu40, dtype=torch.int64))
        self.register_buffer("k_neighbours", torch.tensor([k_neighbours], dtype=torch.int64))
        # Residual label path (svseg_core::model::label_path): logits + alpha * ln(P_0 + 0.01).
        # alpha = 0 is the paper's network; label_weighting 1 = P(s) weighted by 1 + max(W, 0),
        # 2 = P(s) is the supervoxel Bayes posterior (computed by the engine, not here).
        self.label_residual_alpha = nn.Parameter(torch.tensor([1.0 if residual else 0.0]),
                                                 requires_grad=residual)
        self.register_buffer("label_weighting",
                             torch.tensor([int(fusion_weighting)], dtype=torch.int64))

    def forward(self, displacements, features):
        w = displacements
        for layer in self.weight_net:
            w = layer(w)                                    # (B, K, C)
        x = (features - self.feature_mean) / self.feature_std  # (B, K, F)
        block = torch.matmul(x.transpose(1, 2), w)          # (B, F, C), flattened f*C + c
        h = block.reshape(block.shape[0], -1)
        for layer in self.mlp:
            h = layer(h)
        prior = torch.log(features[:, 0, -self.classes:] + 0.01)  # (B, M), raw P_0
        logits = self.classifier(h) + self.label_residual_alpha.clamp(min=0) * prior
        return torch.softmax(logits, dim=-1)

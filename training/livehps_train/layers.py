"""Building blocks written with plain Linear/MatMul/Softmax/LayerNorm so the ONNX graph holds
only ops tract-onnx 0.23 loads (no fused attention kernels, no fast paths that the exporter
turns into custom ops)."""

from __future__ import annotations

import math

import torch
from torch import nn


class MLP(nn.Module):
    """Linear+ReLU stack on the last dim; the last layer has no activation when `last_act` is
    False (a regression head). `norm` puts a LayerNorm before each ReLU: on the raw, small
    (std ~0.25 m) centred coordinates a plain PointNet trains several times slower (measured
    on one fixed batch: 195 vs 108 mm after 150 steps), which a CPU budget cannot afford."""

    def __init__(self, dims: list[int], last_act: bool = True, norm: bool = False):
        super().__init__()
        layers: list[nn.Module] = []
        for i in range(len(dims) - 1):
            layers.append(nn.Linear(dims[i], dims[i + 1]))
            if last_act or i < len(dims) - 2:
                if norm:
                    layers.append(nn.LayerNorm(dims[i + 1]))
                layers.append(nn.ReLU())
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class Attention(nn.Module):
    """softmax(Q K^T / sqrt(d_k)) V with `heads` heads (the paper's Eq. interaction)."""

    def __init__(self, dim: int, heads: int, kv_dim: int | None = None):
        super().__init__()
        if dim % heads:
            raise ValueError(f"width {dim} is not divisible by {heads} heads")
        self.heads = heads
        self.dk = dim // heads
        self.q = nn.Linear(dim, dim)
        self.k = nn.Linear(kv_dim or dim, dim)
        self.v = nn.Linear(kv_dim or dim, dim)
        self.o = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, kv: torch.Tensor | None = None) -> torch.Tensor:
        kv = x if kv is None else kv
        n, lq, _ = x.shape
        lk = kv.shape[1]
        h, dk = self.heads, self.dk
        q = self.q(x).reshape(n, lq, h, dk).transpose(1, 2)
        k = self.k(kv).reshape(n, lk, h, dk).transpose(1, 2)
        v = self.v(kv).reshape(n, lk, h, dk).transpose(1, 2)
        a = torch.softmax(torch.matmul(q, k.transpose(2, 3)) * (1.0 / math.sqrt(dk)), dim=-1)
        y = torch.matmul(a, v).transpose(1, 2).reshape(n, lq, h * dk)
        return self.o(y)


class EncoderLayer(nn.Module):
    """Pre-norm transformer layer: pre-norm trains stably without warm-up at lr 1e-3."""

    def __init__(self, dim: int, heads: int, ff_mult: int, dropout: float = 0.0):
        super().__init__()
        self.n1 = nn.LayerNorm(dim)
        self.att = Attention(dim, heads)
        self.n2 = nn.LayerNorm(dim)
        self.ff = nn.Sequential(nn.Linear(dim, ff_mult * dim), nn.ReLU(), nn.Linear(ff_mult * dim, dim))
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.drop(self.att(self.n1(x)))
        return x + self.drop(self.ff(self.n2(x)))


class Encoder(nn.Module):
    def __init__(self, dim: int, heads: int, layers: int, ff_mult: int, dropout: float = 0.0):
        super().__init__()
        self.layers = nn.ModuleList(EncoderLayer(dim, heads, ff_mult, dropout) for _ in range(layers))
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            x = layer(x)
        return self.norm(x)

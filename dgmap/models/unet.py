"""Diffusion Policy's 1-D convolutional UNet with FiLM conditioning (Chi et al. 2023).

The same class serves both DG-MAP models: it denoises a ``(B, T_p, 6)`` sequence of delta-joint
actions given the diffusion step and a global condition (the flattened observation frames)::

    step k --> sinusoidal(256) -> Linear(1024) -> Mish -> Linear(256) --+
                                                                         +--> cond
    observation frames (B, T_o * W) -------------------------------------+

    x (B, 6, T_p) -> [Res(6->d0) Res(d0) Down] -> [Res(d0->d1) Res(d1) Down] -> [Res(d1->d2) Res(d2)]
          skips:               s0                          s1                        s2
                  -> mid: Res(d2) Res(d2)
                  -> [cat s2, Res(2 d2->d1) Res(d1) Up] -> [cat s1, Res(2 d1->d0) Res(d0) Up]
                  -> Conv(d0) -> 1x1 -> 6          (s0 is not used, as in Diffusion Policy)

Each residual block: Conv1d(k=5) + GroupNorm(8) + Mish, FiLM (Mish -> Linear(cond, 2 C) ->
per-channel scale and bias), a second conv block, and a 1x1 conv on the skip where channels
change. With down_dims (256, 512, 1024) this is the paper's network (about 67 M parameters at
the dual-arm width).
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SinusoidalStepEmbedding(nn.Module):
    """``(B,)`` diffusion steps -> ``(B, dim)`` sin/cos features at geometric frequencies."""

    def __init__(self, dim: int):
        super().__init__()
        half = dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half) / (half - 1))
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, k: torch.Tensor) -> torch.Tensor:
        angles = k.float()[:, None] * self.freqs[None]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


class ConvBlock(nn.Sequential):
    """Conv1d (same length) -> GroupNorm -> Mish."""

    def __init__(self, c_in: int, c_out: int, kernel: int, groups: int):
        super().__init__(nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2),
                         nn.GroupNorm(groups, c_out), nn.Mish())


class FiLMResidualBlock(nn.Module):
    """Two conv blocks; the condition scales and shifts every channel between them."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel: int, groups: int):
        super().__init__()
        self.first = ConvBlock(c_in, c_out, kernel, groups)
        self.second = ConvBlock(c_out, c_out, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """x: ``(B, C_in, T)``; cond: ``(B, cond_dim)`` -> ``(B, C_out, T)``."""
        scale, bias = self.film(cond)[..., None].chunk(2, dim=1)
        return self.second(self.first(x) * scale + bias) + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """Noise predictor eps(x_k, k, obs): ``(B, T, action_dim)`` -> ``(B, T, action_dim)``."""

    def __init__(self, action_dim: int, cond_dim: int, down_dims=(256, 512, 1024),
                 step_embed_dim: int = 256, kernel: int = 5, groups: int = 8):
        super().__init__()
        self.step_encoder = nn.Sequential(
            SinusoidalStepEmbedding(step_embed_dim), nn.Linear(step_embed_dim, 4 * step_embed_dim),
            nn.Mish(), nn.Linear(4 * step_embed_dim, step_embed_dim))
        c = step_embed_dim + cond_dim
        dims = [action_dim, *down_dims]
        levels = list(zip(dims[:-1], dims[1:]))
        self.down = nn.ModuleList()
        for n, (a, b) in enumerate(levels):
            last = n == len(levels) - 1
            self.down.append(nn.ModuleList([
                FiLMResidualBlock(a, b, c, kernel, groups), FiLMResidualBlock(b, b, c, kernel, groups),
                nn.Identity() if last else nn.Conv1d(b, b, 3, stride=2, padding=1)]))
        mid = down_dims[-1]
        self.mid = nn.ModuleList([FiLMResidualBlock(mid, mid, c, kernel, groups),
                                  FiLMResidualBlock(mid, mid, c, kernel, groups)])
        self.up = nn.ModuleList()  # every up level doubles the length back
        for a, b in reversed(levels[1:]):
            self.up.append(nn.ModuleList([
                FiLMResidualBlock(2 * b, a, c, kernel, groups), FiLMResidualBlock(a, a, c, kernel, groups),
                nn.ConvTranspose1d(a, a, 4, stride=2, padding=1)]))
        self.final = nn.Sequential(ConvBlock(down_dims[0], down_dims[0], kernel, groups),
                                   nn.Conv1d(down_dims[0], action_dim, 1))

    def forward(self, x: torch.Tensor, k: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """x: ``(B, T, A)`` noisy actions; k: ``(B,)`` or scalar steps; obs: ``(B, cond_dim)``."""
        if k.dim() == 0:
            k = k.expand(x.shape[0])
        cond = torch.cat([self.step_encoder(k), obs], dim=-1)
        h = x.transpose(1, 2)
        skips = []
        for first, second, down in self.down:
            h = second(first(h, cond), cond)
            skips.append(h)
            h = down(h)
        for block in self.mid:
            h = block(h, cond)
        for first, second, up in self.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = up(second(first(h, cond), cond))
        return self.final(h).transpose(1, 2)

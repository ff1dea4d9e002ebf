"""Building blocks shared by the encoders and decoders (paper section III-B/C).

- :class:`FourierEmbedding`: the Fourier embedding used for agent steps (eq. 4) and for the
  positional embedding "FoPE" of token poses and anchors (eq. 6): per channel, learned
  frequencies give cos/sin features, concatenated with the raw value, projected per channel and
  summed, then LayerNorm-ReLU-Linear.
- :class:`MixerBlock`: an MLP-Mixer block (token mixing across time steps or polyline points,
  then channel mixing), used by the agent (eq. 4) and map (eq. 5) encoders.
- :class:`MultiHeadAttention` with :func:`masked_softmax`: attention whose padded keys get exactly
  zero weight and whose fully masked rows give zeros (never NaN, never a uniform mix of padding).
- :class:`TransformerLayer`: the pre-norm Transformer layer of the scene encoder.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

NEG = -1.0e30  # a finite "minus infinity": exp underflows to exactly 0, no inf - inf = NaN


class FourierEmbedding(nn.Module):
    """Embeds ``x[..., C]`` into ``[..., D]``.

    Summing per-channel linear projections of the features ``[cos(2 pi f x), sin(2 pi f x), x]``
    equals one linear map of the concatenated features, which is how it is computed (one MatMul).
    """

    def __init__(self, in_channels: int, d_model: int, bands: int):
        super().__init__()
        self.in_channels = in_channels
        # angular frequencies 2 pi f, f ~ N(0, 1), stored pre-multiplied: the phase is one Mul,
        # so PyTorch and ONNX Runtime round it identically (no constant folding of 2 pi)
        self.freqs = nn.Parameter(torch.randn(in_channels, bands) * (2.0 * math.pi))
        self.proj = nn.Linear(in_channels * (2 * bands + 1), d_model)
        self.out = nn.Sequential(nn.LayerNorm(d_model), nn.ReLU(), nn.Linear(d_model, d_model))

    def forward(self, x: Tensor) -> Tensor:
        # the phases x_c * w_cf as one MatMul with a block-diagonal [C, C F] matrix: each sum holds
        # one product and zeros, so it is the product bit for bit, and ONNX Runtime runs it far
        # faster than a Mul broadcast over the last axis of F (one kernel call per channel)
        c, f = self.freqs.shape
        blocks = (torch.eye(c, dtype=x.dtype, device=x.device).unsqueeze(-1) * self.freqs.unsqueeze(0)).reshape(c, c * f)
        phase = torch.matmul(x, blocks).reshape(*x.shape[:-1], c, f)  # [..., C, F]
        feats = torch.cat([phase.cos(), phase.sin(), x.unsqueeze(-1)], dim=-1)  # [..., C, 2F+1]
        return self.out(self.proj(feats.flatten(-2)))


class Mlp(nn.Sequential):
    def __init__(self, d_in: int, d_hidden: int, d_out: int, dropout: float = 0.0):
        super().__init__(nn.Linear(d_in, d_hidden), nn.GELU(), nn.Dropout(dropout), nn.Linear(d_hidden, d_out))


class MixerBlock(nn.Module):
    """MLP-Mixer block over ``[B, N, tokens, D]``: token mixing then channel mixing, residual."""

    def __init__(self, tokens: int, d_model: int, dropout: float = 0.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(d_model)
        self.token_mlp = Mlp(tokens, 2 * tokens, tokens, dropout)
        self.norm2 = nn.LayerNorm(d_model)
        self.channel_mlp = Mlp(d_model, 2 * d_model, d_model, dropout)

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.token_mlp(self.norm1(x).transpose(-1, -2)).transpose(-1, -2)
        return x + self.channel_mlp(self.norm2(x))


def masked_max(x: Tensor, mask: Tensor, dim: int) -> Tensor:
    """Max of ``x`` over ``dim`` where ``mask`` (broadcast over the last axis); 0 where none valid."""
    m = mask.unsqueeze(-1)
    pooled = torch.where(m, x, torch.full_like(x, NEG)).amax(dim=dim)
    return torch.where(m.any(dim=dim), pooled, torch.zeros_like(pooled))


def masked_softmax(scores: Tensor, key_mask: Tensor) -> Tensor:
    """Softmax over the last axis with ``key_mask`` (True = attend; broadcastable to ``scores``).

    Masked keys get weight exactly 0; a row with no valid key gets all zeros (its attention
    output is then the output projection's bias, independent of any padded content).
    """
    w = torch.where(key_mask, scores, torch.full_like(scores, NEG)).softmax(dim=-1)
    return w * key_mask.to(w.dtype)


class MultiHeadAttention(nn.Module):
    def __init__(self, d_model: int, num_heads: int, dropout: float = 0.0):
        super().__init__()
        self.h = num_heads
        self.dh = d_model // num_heads
        self.q = nn.Linear(d_model, d_model)
        self.k = nn.Linear(d_model, d_model)
        self.v = nn.Linear(d_model, d_model)
        self.o = nn.Linear(d_model, d_model)
        self.drop = nn.Dropout(dropout)

    def _split(self, x: Tensor) -> Tensor:
        b, n, _ = x.shape
        return x.reshape(b, n, self.h, self.dh).transpose(1, 2)  # [B, H, N, dh]

    def forward(self, query: Tensor, key_value: Tensor, key_mask: Tensor | None = None) -> Tensor:
        """``query [B, Nq, D]``, ``key_value [B, Nk, D]``, ``key_mask [B, Nk]`` bool or None."""
        q = self._split(self.q(query))
        k = self._split(self.k(key_value))
        v = self._split(self.v(key_value))
        scores = torch.matmul(q, k.transpose(-1, -2)) * (1.0 / math.sqrt(self.dh))
        if key_mask is None:
            w = scores.softmax(dim=-1)
        else:
            w = masked_softmax(scores, key_mask[:, None, None, :])
        out = torch.matmul(self.drop(w), v)  # [B, H, Nq, dh]
        b, _, nq, _ = out.shape
        return self.o(out.transpose(1, 2).reshape(b, nq, self.h * self.dh))


class TransformerLayer(nn.Module):
    """Pre-norm Transformer encoder layer: x + SA(LN(x)), then x + FFN(LN(x))."""

    def __init__(self, d_model: int, num_heads: int, ffn_hidden: int, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(d_model)
        self.attn = MultiHeadAttention(d_model, num_heads, dropout)
        self.norm2 = nn.LayerNorm(d_model)
        self.ffn = Mlp(d_model, ffn_hidden, d_model, dropout)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: Tensor, mask: Tensor) -> Tensor:
        h = self.norm1(x)
        x = x + self.drop(self.attn(h, h, mask))
        return x + self.drop(self.ffn(self.norm2(x)))

"""Batch-invariant inference: the trained net evaluated in exact float64 arithmetic.

**Why.**  The ROS agents (one process per robot, possibly on other hosts) must
reproduce the in-process simulator's trajectories and transfer counts exactly,
but the simulator evaluates everyone's observations and counterfactuals in one
batch while a robot evaluates only its own.  Plain float32 torch on CPU is *not*
batch-invariant: measured on this machine (torch 2.13, MKL/oneDNN), a sample's
CNN feature differs by up to ~5e-7 between batch size 1 and 600, and the MLP
logits by ~6e-8, because the GEMM/convolution kernels change their reduction
order (and kernel) with the batch size.  An arg-max on near-tied logits flips.

**How.**  Every reduction is made *exact*, so its result cannot depend on the
order of summation, blocking, FMA use, threads, BLAS library or the other rows
of the batch:

* **Matrix-vector products** (:class:`ExactLinear`; the convolutions are
  patches x weights).  Weights are rounded once to ``weight_bits`` (24)
  significant bits of the layer's largest weight, a grid ``2^-qw``.  Each input
  vector (a row; for a convolution, one sample's whole input map) is rounded to
  a power-of-two grid ``2^-q`` chosen *from its own largest entry* ``m`` so that
  ``(m * max_o sum_k |w_ok| + max|b|) * 2^(q + qw) < 2^51``: then every product
  and every partial sum is an integer multiple of ``2^-(q + qw)`` below
  ``2^52`` of them, i.e. exactly representable in float64, and the sum is the
  exact real value.  The bias is rounded onto the same per-row grid.  This is
  block floating point with ~20 significant bits per vector; with
  ``input_terms: 2`` the rounding remainder goes through a second exact product
  on its own grid and the two exact results are added (one rounding), which
  carries ~40 bits of the input.
* **Sums over neighbours** (attention-weighted sums, the GNN mean, MAGAT's
  query-key products): the terms are rounded to a grid chosen from the masked
  maximum over *that agent's own* slots, padded slots forced to zero first.
* **Softmax**: ``exp(e - max)`` rounded to ``2^-softmax_bits`` before summing.

The grid of a row depends only on that row (or on that agent's slots), never
on the batch.  Everything else is element-wise and uses only IEEE-754 correctly
rounded operations (``+ - * /``, ``round``, ``max``, comparisons, ``frexp``,
powers of two built from their bits).  ``exp`` and ``sigmoid`` from libm are
*not* used (torch's vectorised body and scalar tail can differ in the last
bit) but rebuilt from ``*`` and ``+`` (:func:`exp_det`).  Result: the same bits
for one agent alone or for all agents at once, on any IEEE-754 host.

**Numerics.**  BatchNorm is folded into the convolutions (eval statistics).
Outputs match :class:`gatgs_ros.policy.model.PolicyNet` in eval mode to ~1e-6
relative (tested); they are not meant to be bit-equal to it.  The CNN feature
is rounded to ``feature_bits`` (24) significant bits of its largest entry, so
it is exactly a float32: a ROS agent can send it as ``float32[]`` and the
receiver recovers the same number (GNN messages likewise).
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch
import torch.nn.functional as F

from .model import GATLayer, GraphFilter, MagatLayer, PolicyNet

DT = torch.float64
_MARGIN = 1.0 + 2.0 ** -30  # covers the rounding of the bound computations
_EXP_LIMIT = 1000  # grids stay within float64's normal range


def exponent(bound: float) -> int:
    """Return the smallest ``e`` with ``bound < 2^e`` (0 for a zero bound)."""
    if bound <= 0:
        return 0
    return math.frexp(float(bound))[1]


def pow2(bits: torch.Tensor) -> torch.Tensor:
    """``2.0 ** bits`` for an integer tensor, built from the exponent bits (exact)."""
    b = torch.clamp(bits.to(torch.int64), -_EXP_LIMIT, _EXP_LIMIT)
    return ((b + 1023) << 52).view(DT)


def quantize(x: torch.Tensor, bits) -> torch.Tensor:
    """Round ``x`` to the nearest multiple of ``2^-bits`` (ties to even), exactly scaled.

    ``bits`` is an int or an integer tensor broadcasting against ``x``.
    """
    if isinstance(bits, int):
        return torch.round(x * (2.0 ** bits)) * (2.0 ** -bits)
    return torch.round(x * pow2(bits)) * pow2(-bits)


def row_exponent(m: torch.Tensor) -> torch.Tensor:
    """Per entry of ``m >= 0``: the smallest ``e`` with ``m < 2^e`` (0 where ``m == 0``)."""
    e = torch.frexp(m).exponent.to(torch.int64)
    return torch.where(m > 0, e, torch.zeros_like(e))


def round_to_bits(x: torch.Tensor, bits: int, dims) -> torch.Tensor:
    """Round ``x`` to ``bits`` significant bits of its max-abs over ``dims`` (per group)."""
    m = x.abs().amax(dim=dims, keepdim=True)
    return quantize(x, bits - row_exponent(m))


def exp_det(x: torch.Tensor, clamp: float = 50.0) -> torch.Tensor:
    """``exp(x)`` for ``x <= 0`` from ``*`` and ``+`` only: the same bits on every host.

    ``x`` is clamped to ``[-clamp, 0]``, scaled by 2^-8 (exact), put through a
    degree-10 Taylor polynomial (truncation < 1e-15 for |y| <= 0.2) and squared
    eight times; relative error about 1e-13.
    """
    y = torch.clamp(x, min=-clamp, max=0.0) * (1.0 / 256.0)
    p = torch.ones_like(y)
    for k in range(10, 0, -1):
        p = p * (y * (1.0 / k)) + 1.0
    for _ in range(8):
        p = p * p
    return p


def sigmoid_det(z: torch.Tensor, clamp: float = 50.0) -> torch.Tensor:
    """``1 / (1 + exp(-z))`` built on :func:`exp_det` (stable on both signs)."""
    t = exp_det(-torch.abs(z), clamp)
    return torch.where(z >= 0, 1.0 / (1.0 + t), t / (1.0 + t))


class ExactLinear:
    """``y = x W^T + b`` with every partial sum exact (see the module doc)."""

    def __init__(self, weight: torch.Tensor, bias: Optional[torch.Tensor], cfg: Dict,
                 terms: Optional[int] = None):
        w = weight.detach().to(DT)
        self.budget = int(cfg["budget_bits"])
        self.terms = int(cfg.get("input_terms", 1) if terms is None else terms)
        if self.terms not in (1, 2):
            raise ValueError("input_terms must be 1 or 2")
        wmax = float(w.abs().max()) if w.numel() else 0.0
        self.qw = int(cfg["weight_bits"]) - exponent(wmax)
        wq = quantize(w, self.qw)
        self.weight_t = wq.t().contiguous()
        self.bias = None if bias is None else bias.detach().to(DT)
        self.rowsum = float(wq.abs().sum(1).max()) * _MARGIN if wq.numel() else 0.0
        self.bmax = 0.0 if self.bias is None else float(self.bias.abs().max()) * _MARGIN
        if self.rowsum * 2.0 ** self.qw >= 2.0 ** (self.budget - 2):
            raise ValueError("layer too wide for exact float64 products; lower weight_bits")

    def grid(self, m: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        """For inputs of max-abs ``m``: ``(q_in, q_out)``, input and product grid bits."""
        t = (m * self.rowsum + self.bmax) * _MARGIN
        q_out = torch.clamp(self.budget - 1 - row_exponent(t), max=_EXP_LIMIT)
        return q_out - self.qw, q_out

    def quantize_input(self, x: torch.Tensor, dims) -> Tuple[torch.Tensor, torch.Tensor]:
        """Split ``x`` into ``terms`` exact parts per group (max over ``dims``).

        Returns ``(parts [terms, *x.shape], q_out)``: part 0 is ``x`` on the grid
        of :meth:`grid`; part 1 (if ``input_terms`` is 2) is the remainder
        ``x - part0`` (exactly representable, at most half a grid step) on a
        grid of its own, so two exact products carry ~40 bits of ``x``.
        """
        q_in, q_out = self.grid(x.abs().amax(dim=dims, keepdim=True))
        hi = quantize(x, q_in)
        if self.terms == 1:
            return hi[None], q_out
        bound = pow2(-(q_in + 1)) * self.rowsum * _MARGIN
        q_lo = torch.clamp(self.budget - 1 - row_exponent(bound), max=_EXP_LIMIT) - self.qw
        return torch.stack([hi, quantize(x - hi, q_lo)]), q_out

    def product(self, parts: torch.Tensor, q_out: torch.Tensor) -> torch.Tensor:
        """Return ``parts[0] W^T + b`` (exact) plus ``parts[1] W^T`` (exact): one rounding."""
        y = torch.matmul(parts, self.weight_t)
        out = y[0]
        if self.bias is not None:
            out = out + quantize(self.bias, q_out)
        if y.shape[0] > 1:
            out = out + y[1]
        return out

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """Exact-sum ``x W^T + b``, each row on its own grid."""
        parts, q_out = self.quantize_input(x, -1)
        return self.product(parts, q_out)


def masked_softmax_det(e: torch.Tensor, full: torch.Tensor, cfg: Dict) -> torch.Tensor:
    """Softmax over dim 1 (slots) of ``e [Q, S, K]`` where ``full [Q, S]``; deterministic.

    The un-normalised terms are put on a ``2^-softmax_bits`` grid so that their
    sum is exact; masked slots get exactly zero.
    """
    mask = full[..., None]
    mx = torch.where(mask, e, torch.full_like(e, float("-inf"))).amax(1, keepdim=True)
    p = exp_det(e - mx, float(cfg["exp_clamp"]))
    p = quantize(torch.where(mask, p, torch.zeros_like(p)), int(cfg["softmax_bits"]))
    return p / p.sum(1, keepdim=True)


def weighted_sum_det(alpha: torch.Tensor, values: torch.Tensor, full: torch.Tensor,
                     cfg: Dict) -> torch.Tensor:
    """Exact ``sum_s alpha[q, s, k] * values[q, s, k, :]`` over the unmasked slots.

    ``alpha`` (in [0, 1]) goes to a ``2^-alpha_bits`` grid; the values to a grid
    chosen from their max over the agent's own slots, so products and sums are
    exact (the sum of the rounded alphas is below 2).
    """
    budget, qa = int(cfg["budget_bits"]), int(cfg["alpha_bits"])
    v = torch.where(full[:, :, None, None], values, torch.zeros_like(values))
    m = v.abs().amax(dim=(1, 3), keepdim=True)
    q_v = budget - 2 - qa - row_exponent(m * _MARGIN)
    return (quantize(alpha, qa)[..., None] * quantize(v, q_v)).sum(1)


def masked_mean_det(values: torch.Tensor, full: torch.Tensor, cfg: Dict) -> torch.Tensor:
    """Mean over the unmasked slots of ``values [Q, S, D]`` (zero without any), exact sum."""
    budget = int(cfg["budget_bits"])
    q = values.shape[0]
    if values.shape[1] == 0:
        return torch.zeros(q, values.shape[2], dtype=DT)
    v = torch.where(full[..., None], values, torch.zeros_like(values))
    m = v.abs().amax(dim=(1, 2), keepdim=True)
    n = full.to(DT).sum(1, keepdim=True)  # the agent's own count, not the padded width
    q_v = budget - 1 - row_exponent(n)[..., None] - row_exponent(m * _MARGIN)
    total = quantize(v, q_v).sum(1)
    return total / n.clamp(min=1.0)


def dot_det(a: torch.Tensor, b: torch.Tensor, cfg: Dict) -> torch.Tensor:
    """Exact-sum ``(a * b).sum(-1)``, each vector rounded to its own grid first."""
    d = a.shape[-1]
    bits = (int(cfg["budget_bits"]) - 1 - exponent(d)) // 2
    return (round_to_bits(a, bits, -1) * round_to_bits(b, bits, -1)).sum(-1)


def _to_tensor(x) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(DT)
    return torch.as_tensor(np.asarray(x), dtype=DT)


def _to_mask(mask) -> torch.Tensor:
    if isinstance(mask, torch.Tensor):
        return mask.to(torch.bool)
    return torch.as_tensor(np.asarray(mask), dtype=torch.bool)


class ExactEngine:
    """The inference side of a :class:`PolicyNet`: exact, batch-invariant, float64."""

    def __init__(self, net: PolicyNet, cfg: Dict):
        self.cfg = dict(cfg)
        self.kind = net.aggregator_kind
        self.feature_bits = int(cfg["feature_bits"])
        self.clamp = float(cfg["exp_clamp"])
        cnn = net.cnn
        blocks = list(cnn.blocks)
        self.convs: List[Tuple[ExactLinear, int, int, int, int]] = []
        for i in range(0, len(blocks), 4):
            conv, bn, pool = blocks[i], blocks[i + 1], blocks[i + 3]
            scale = bn.weight.detach().to(DT) / torch.sqrt(
                bn.running_var.detach().to(DT) + bn.eps)
            w = conv.weight.detach().to(DT) * scale[:, None, None, None]
            b = conv.bias.detach().to(DT) if conv.bias is not None else torch.zeros_like(scale)
            b = (b - bn.running_mean.detach().to(DT)) * scale + bn.bias.detach().to(DT)
            # patches are laid out (kh, kw, c_in): match the weight to it.  The
            # observation is binary, so the first layer's input is exact on any
            # grid 2^-q with q >= 0: no remainder term is needed.
            first = not self.convs
            lin = ExactLinear(w.permute(0, 2, 3, 1).reshape(w.shape[0], -1), b, cfg,
                              terms=1 if first else None)
            if first and int(lin.grid(torch.ones((), dtype=DT))[0]) < 0:
                raise ValueError("first convolution too large for exact binary inputs")
            pk = pool.kernel_size if isinstance(pool.kernel_size, int) else pool.kernel_size[0]
            self.convs.append((lin, conv.kernel_size[0], conv.stride[0], conv.padding[0], pk))
        ch = blocks[-4].out_channels
        h, w_ = cnn.sizes[-1]
        fcw = cnn.fc.weight.detach().to(DT).view(-1, ch, h, w_).permute(0, 2, 3, 1)
        self.fc = ExactLinear(fcw.reshape(fcw.shape[0], -1), cnn.fc.bias, cfg)
        self.features = int(cnn.fc.out_features)
        agg = net.aggregator
        if isinstance(agg, GATLayer):
            self.heads, self.head_features, self.slope = agg.heads, agg.head_features, agg.slope
            self.gat_w = ExactLinear(agg.W.weight, None, cfg)
            k, hf = agg.heads, agg.head_features
            a = torch.zeros(2 * k, k * hf, dtype=DT)
            for head in range(k):
                a[head, head * hf:(head + 1) * hf] = agg.a_self.detach()[head].to(DT)
                a[k + head, head * hf:(head + 1) * hf] = agg.a_neigh.detach()[head].to(DT)
            self.gat_a = ExactLinear(a, None, cfg)
        elif isinstance(agg, GraphFilter):
            self.taps = agg.taps
            self.gf = ExactLinear(agg.lin.weight, agg.lin.bias, cfg)
        elif isinstance(agg, MagatLayer):
            self.heads, self.head_features = agg.heads, agg.head_features
            self.mq = ExactLinear(agg.q.weight, None, cfg)
            self.mk = ExactLinear(agg.k.weight, None, cfg)
            self.mv = ExactLinear(agg.v.weight, None, cfg)
            self.score_scale = 1.0 / math.sqrt(agg.head_features)
        else:
            raise ValueError(f"unsupported aggregator {type(agg).__name__}")
        self.mlp = [ExactLinear(layer.weight, layer.bias, cfg) for layer in net.mlp.layers]

    # -- information extraction ------------------------------------------------
    def embed(self, obs) -> torch.Tensor:
        """CNN features ``[B, H]`` (float64, each exactly a float32) of ``obs [B, 4, h, w]``."""
        x = _to_tensor(obs)
        if x.dim() == 3:
            x = x[None]
        n = x.shape[0]
        if n == 0:
            return torch.zeros(0, self.features, dtype=DT)
        x = x.permute(0, 2, 3, 1)  # NHWC
        for lin, k, stride, pad, pk in self.convs:
            # one grid per sample: its whole input map (every patch of it is exact)
            parts, q_out = lin.quantize_input(x, (1, 2, 3))
            t = parts.shape[0]
            xq = parts.reshape(t * n, *parts.shape[2:])
            xp = F.pad(xq, (0, 0, pad, pad, pad, pad)) if pad else xq.contiguous()
            hh = (xp.shape[1] - k) // stride + 1
            ww = (xp.shape[2] - k) // stride + 1
            s0, s1, s2, s3 = xp.stride()
            patches = xp.as_strided((t * n, hh, ww, k, k, xp.shape[3]),
                                    (s0, s1 * stride, s2 * stride, s1, s2, s3))
            y = torch.relu(lin.product(patches.reshape(t, n, hh, ww, -1), q_out))
            # max-pool, kernel = stride = pk, ceil_mode: values are >= 0 after the
            # ReLU, so padding with zeros does not change any window's maximum
            ph, pw = -hh % pk, -ww % pk
            if ph or pw:
                y = F.pad(y, (0, 0, 0, pw, 0, ph))
            out = None
            for dr in range(pk):
                for dc in range(pk):
                    part = y[:, dr::pk, dc::pk]
                    out = part if out is None else torch.maximum(out, part)
            x = out
        feats = torch.relu(self.fc(x.reshape(n, -1)))
        return round_to_bits(feats, self.feature_bits, -1)

    def _mlp(self, x: torch.Tensor) -> torch.Tensor:
        for i, lin in enumerate(self.mlp):
            x = lin(x)
            if i < len(self.mlp) - 1:
                x = torch.relu(x)
        return x

    def skip_logits(self, features) -> torch.Tensor:
        """Logits ``[B, 5]`` of the MLP fed the CNN feature directly (GAT variants)."""
        if self.kind != "gat":
            raise ValueError("skipping the aggregation is defined for the gat aggregator only")
        return self._mlp(_to_tensor(features))

    # -- information aggregation -----------------------------------------------
    def aggregate(self, own, neigh, mask, return_attention: bool = False):
        """GAT or MAGAT output ``[Q, D]`` for ``own [Q, H]``, ``neigh [Q, M, H]``, ``mask [Q, M]``.

        Padded slots (``mask`` false) may hold anything finite; they get weight 0.
        With ``return_attention`` also ``alpha [Q, K, 1 + M]`` (slot 0 = self).
        """
        own, neigh = _to_tensor(own), _to_tensor(neigh)
        q = own.shape[0]
        neigh = neigh.reshape(q, -1, own.shape[1])
        x = torch.cat([own[:, None], neigh], 1)
        full = torch.cat([torch.ones(q, 1, dtype=torch.bool), _to_mask(mask).reshape(q, -1)], 1)
        s = x.shape[1]
        k, hf = self.heads, self.head_features
        if self.kind == "gat":
            h = self.gat_w(x)  # [Q, S, K H']
            sc = self.gat_a(h)  # [Q, S, 2K]
            e = sc[:, :1, :k] + sc[:, :, k:]
            e = torch.where(e > 0, e, e * self.slope)
            alpha = masked_softmax_det(e, full, self.cfg)
            agg = weighted_sum_det(alpha, h.view(q, s, k, hf), full, self.cfg)
            out = sigmoid_det(agg, self.clamp).reshape(q, -1)
        elif self.kind == "magat":
            query = self.mq(own).view(q, 1, k, hf)
            key = self.mk(x).view(q, s, k, hf)
            value = self.mv(x).view(q, s, k, hf)
            e = dot_det(query.expand(q, s, k, hf), key, self.cfg) * self.score_scale
            alpha = masked_softmax_det(e, full, self.cfg)
            att = torch.relu(weighted_sum_det(alpha, value, full, self.cfg))
            out = torch.cat([own, att.reshape(q, -1)], -1)
        else:
            raise ValueError("aggregate() is for the gat and magat aggregators; the graph "
                             "filter uses shift() and graph_filter()")
        if return_attention:
            return out, alpha.permute(0, 2, 1)
        return out

    def shift(self, neigh, mask) -> torch.Tensor:
        """One graph-filter exchange round: the mean of the neighbours' messages, ``[Q, H]``.

        Rounded to ``feature_bits`` significant bits per row (exactly a float32).
        """
        mean = masked_mean_det(_to_tensor(neigh), _to_mask(mask), self.cfg)
        return round_to_bits(mean, self.feature_bits, -1)

    def graph_filter(self, taps: Sequence) -> torch.Tensor:
        """``relu(Linear(x^(0) ++ ... ++ x^(K)))`` of the GNN baseline, ``[Q, F]``."""
        return torch.relu(self.gf(torch.cat([_to_tensor(t) for t in taps], -1)))

    # -- action output ---------------------------------------------------------
    def logits(self, aggregated) -> torch.Tensor:
        """MLP logits ``[Q, 5]`` of aggregated features."""
        return self._mlp(_to_tensor(aggregated))


def argmax_actions(logits: torch.Tensor) -> List[int]:
    """Arg-max per row; the first maximal index on ties (the softmax is monotone)."""
    if logits.shape[0] == 0:
        return []
    return [int(a) for a in torch.argmax(logits, dim=-1).tolist()]

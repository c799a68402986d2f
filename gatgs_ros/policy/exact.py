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

**Implementation.**  numpy float64 for the element-wise work (its per-call
overhead is a third of torch's on the tiny arrays of one agent); the matrix
products of a batch go through ``torch.matmul`` on the same memory (MKL, and
torch's thread setting), small ones through numpy.  The weights are read once from the torch net.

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

from .model import GATLayer, GraphFilter, MagatLayer, PolicyNet

DT = np.float64
_MARGIN = 1.0 + 2.0 ** -30  # covers the rounding of the bound computations
_EXP_LIMIT = 1000  # grids stay within float64's normal range
_TORCH_MATMUL_FLOPS = 200_000  # products above this many multiply-adds go to torch


def exponent(bound: float) -> int:
    """Return the smallest ``e`` with ``bound < 2^e`` (0 for a zero bound)."""
    if bound <= 0:
        return 0
    return math.frexp(float(bound))[1]


def pow2(bits: np.ndarray) -> np.ndarray:
    """``2.0 ** bits`` for an integer array, built from the exponent bits (exact)."""
    b = np.clip(np.asarray(bits, dtype=np.int64), -_EXP_LIMIT, _EXP_LIMIT)
    return ((b + 1023) << 52).view(DT)


def quantize(x: np.ndarray, bits) -> np.ndarray:
    """Round ``x`` to the nearest multiple of ``2^-bits`` (ties to even), exactly scaled.

    ``bits`` is an int or an integer array broadcasting against ``x``.
    """
    if isinstance(bits, (int, np.integer)):
        s = 2.0 ** int(bits)
        return np.round(x * s) / s
    s = pow2(bits)
    return np.round(x * s) / s


def row_exponent(m: np.ndarray) -> np.ndarray:
    """Per entry of ``m >= 0``: the smallest ``e`` with ``m < 2^e`` (0 where ``m == 0``)."""
    return np.frexp(m)[1].astype(np.int64)


def round_to_bits(x: np.ndarray, bits: int, axis) -> np.ndarray:
    """Round ``x`` to ``bits`` significant bits of its max-abs over ``axis`` (per group)."""
    m = np.abs(x).max(axis=axis, keepdims=True) if x.size else np.zeros((), DT)
    return quantize(x, bits - row_exponent(m))


def exp_det(x: np.ndarray, clamp: float = 50.0) -> np.ndarray:
    """``exp(x)`` for ``x <= 0`` from ``*`` and ``+`` only: the same bits on every host.

    ``x`` is clamped to ``[-clamp, 0]``, scaled by 2^-8 (exact), put through a
    degree-10 Taylor polynomial (truncation < 1e-15 for |y| <= 0.2) and squared
    eight times; relative error about 1e-13.
    """
    y = np.clip(np.asarray(x, dtype=DT), -clamp, 0.0) * (1.0 / 256.0)
    p = np.ones_like(y)
    for k in range(10, 0, -1):
        p = p * (y * (1.0 / k)) + 1.0
    for _ in range(8):
        p = p * p
    return p


def sigmoid_det(z: np.ndarray, clamp: float = 50.0) -> np.ndarray:
    """``1 / (1 + exp(-z))`` built on :func:`exp_det` (stable on both signs)."""
    t = exp_det(-np.abs(z), clamp)
    return np.where(z >= 0, 1.0 / (1.0 + t), t / (1.0 + t))


def _np(x) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy().astype(DT)
    return np.asarray(x, dtype=DT)


class ExactLinear:
    """``y = x W^T + b`` with every partial sum exact (see the module doc)."""

    def __init__(self, weight, bias, cfg: Dict, terms: Optional[int] = None):
        w = _np(weight)
        self.budget = int(cfg["budget_bits"])
        self.terms = int(cfg.get("input_terms", 1) if terms is None else terms)
        if self.terms not in (1, 2):
            raise ValueError("input_terms must be 1 or 2")
        wmax = float(np.abs(w).max()) if w.size else 0.0
        self.qw = int(cfg["weight_bits"]) - exponent(wmax)
        wq = quantize(w, self.qw)
        self.weight_t = np.ascontiguousarray(wq.T)
        self._weight_t = torch.from_numpy(self.weight_t)
        self.out_features = w.shape[0]
        self.bias = None if bias is None else _np(bias)
        self.rowsum = float(np.abs(wq).sum(1).max()) * _MARGIN if wq.size else 0.0
        self.bmax = 0.0 if self.bias is None else float(np.abs(self.bias).max()) * _MARGIN
        if self.rowsum * 2.0 ** self.qw >= 2.0 ** (self.budget - 2):
            raise ValueError("layer too wide for exact float64 products; lower weight_bits")

    def grid(self, m: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """For inputs of max-abs ``m``: ``(q_in, q_out)``, input and product grid bits."""
        t = (m * self.rowsum + self.bmax) * _MARGIN
        q_out = np.minimum(self.budget - 1 - row_exponent(t), _EXP_LIMIT)
        return q_out - self.qw, q_out

    def quantize_input(self, x: np.ndarray, axis) -> Tuple[np.ndarray, np.ndarray]:
        """Split ``x`` into ``terms`` exact parts per group (max over ``axis``).

        Returns ``(parts [terms, *x.shape], q_out)``: part 0 is ``x`` on the grid
        of :meth:`grid`; part 1 (if ``input_terms`` is 2) is the remainder
        ``x - part0`` (exactly representable, at most half a grid step) on a
        grid of its own, so two exact products carry ~40 bits of ``x``.
        """
        q_in, q_out = self.grid(np.abs(x).max(axis=axis, keepdims=True))
        hi = quantize(x, q_in)
        if self.terms == 1:
            return hi[None], q_out
        bound = pow2(-(q_in + 1)) * self.rowsum * _MARGIN
        q_lo = np.minimum(self.budget - 1 - row_exponent(bound), _EXP_LIMIT) - self.qw
        return np.stack([hi, quantize(x - hi, q_lo)]), q_out

    def product(self, parts: np.ndarray, q_out: np.ndarray) -> np.ndarray:
        """Return ``parts[0] W^T + b`` (exact) plus ``parts[1] W^T`` (exact): one rounding."""
        k = parts.shape[-1]
        flat = parts.reshape(-1, k)
        # Exact sums make the BLAS library moot, so pick the fastest: numpy for
        # one agent's tiny products, torch (MKL, torch's thread setting) for
        # batches, where numpy's OpenBLAS is several times slower here.
        if flat.shape[0] * k * self.out_features < _TORCH_MATMUL_FLOPS:
            y = flat @ self.weight_t
        else:
            y = torch.matmul(torch.from_numpy(np.ascontiguousarray(flat)), self._weight_t).numpy()
        y = y.reshape(parts.shape[:-1] + (self.out_features,))
        out = y[0]
        if self.bias is not None:
            out = out + quantize(self.bias, q_out)
        if y.shape[0] > 1:
            out = out + y[1]
        return out

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Exact-sum ``x W^T + b``, each row on its own grid."""
        parts, q_out = self.quantize_input(x, -1)
        return self.product(parts, q_out)


def masked_softmax_det(e: np.ndarray, full: np.ndarray, cfg: Dict) -> np.ndarray:
    """Softmax over axis 1 (slots) of ``e [Q, S, K]`` where ``full [Q, S]``; deterministic.

    The un-normalised terms are put on a ``2^-softmax_bits`` grid so that their
    sum is exact; masked slots get exactly zero.
    """
    mask = full[..., None]
    mx = np.where(mask, e, -np.inf).max(axis=1, keepdims=True)
    p = exp_det(e - mx, float(cfg["exp_clamp"]))
    p = quantize(np.where(mask, p, 0.0), int(cfg["softmax_bits"]))
    return p / p.sum(axis=1, keepdims=True)


def weighted_sum_det(alpha: np.ndarray, values: np.ndarray, full: np.ndarray,
                     cfg: Dict) -> np.ndarray:
    """Exact ``sum_s alpha[q, s, k] * values[q, s, k, :]`` over the unmasked slots.

    ``alpha`` (in [0, 1]) goes to a ``2^-alpha_bits`` grid; the values to a grid
    chosen from their max over the agent's own slots, so products and sums are
    exact (the sum of the rounded alphas is below 2).
    """
    budget, qa = int(cfg["budget_bits"]), int(cfg["alpha_bits"])
    v = np.where(full[:, :, None, None], values, 0.0)
    m = np.abs(v).max(axis=(1, 3), keepdims=True)
    q_v = budget - 2 - qa - row_exponent(m * _MARGIN)
    return (quantize(alpha, qa)[..., None] * quantize(v, q_v)).sum(axis=1)


def masked_mean_det(values: np.ndarray, full: np.ndarray, cfg: Dict) -> np.ndarray:
    """Mean over the unmasked slots of ``values [Q, S, D]`` (zero without any), exact sum."""
    budget = int(cfg["budget_bits"])
    if values.shape[1] == 0:
        return np.zeros((values.shape[0], values.shape[2]), dtype=DT)
    v = np.where(full[..., None], values, 0.0)
    m = np.abs(v).max(axis=(1, 2), keepdims=True)
    n = full.sum(axis=1, keepdims=True).astype(DT)  # the agent's own count, not the width
    q_v = budget - 1 - row_exponent(n)[..., None] - row_exponent(m * _MARGIN)
    total = quantize(v, q_v).sum(axis=1)
    return total / np.maximum(n, 1.0)


def dot_det(a: np.ndarray, b: np.ndarray, cfg: Dict) -> np.ndarray:
    """Exact-sum ``(a * b).sum(-1)``, each vector rounded to its own grid first."""
    d = a.shape[-1]
    bits = (int(cfg["budget_bits"]) - 1 - exponent(d)) // 2
    return (round_to_bits(a, bits, -1) * round_to_bits(b, bits, -1)).sum(axis=-1)


def _mask(mask) -> np.ndarray:
    if isinstance(mask, torch.Tensor):
        return mask.detach().cpu().numpy().astype(bool)
    return np.asarray(mask, dtype=bool)


def _pool(y: np.ndarray, pk: int) -> np.ndarray:
    """Max-pool NHWC ``y >= 0`` with kernel = stride = ``pk`` and ceil mode.

    Values are >= 0 after the ReLU, so padding with zeros changes no maximum.
    """
    n, hh, ww, c = y.shape
    ph, pw = -hh % pk, -ww % pk
    if ph or pw:
        padded = np.zeros((n, hh + ph, ww + pw, c), dtype=DT)
        padded[:, :hh, :ww] = y
        y = padded
    out = None
    for dr in range(pk):
        for dc in range(pk):
            part = y[:, dr::pk, dc::pk]
            out = part if out is None else np.maximum(out, part)
    return out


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
            scale = _np(bn.weight) / np.sqrt(_np(bn.running_var) + bn.eps)
            w = _np(conv.weight) * scale[:, None, None, None]
            b = _np(conv.bias) if conv.bias is not None else np.zeros_like(scale)
            b = (b - _np(bn.running_mean)) * scale + _np(bn.bias)
            # patches are laid out (kh, kw, c_in): match the weight to it.  The
            # observation is binary, so the first layer's input is exact on any
            # grid 2^-q with q >= 0: no remainder term is needed.
            first = not self.convs
            lin = ExactLinear(w.transpose(0, 2, 3, 1).reshape(w.shape[0], -1), b, cfg,
                              terms=1 if first else None)
            if first and int(lin.grid(np.ones((), dtype=DT))[0]) < 0:
                raise ValueError("first convolution too large for exact binary inputs")
            pk = pool.kernel_size if isinstance(pool.kernel_size, int) else pool.kernel_size[0]
            self.convs.append((lin, conv.kernel_size[0], conv.stride[0], conv.padding[0], pk))
        ch = blocks[-4].out_channels
        h, w_ = cnn.sizes[-1]
        fcw = _np(cnn.fc.weight).reshape(-1, ch, h, w_).transpose(0, 2, 3, 1)
        self.fc = ExactLinear(fcw.reshape(fcw.shape[0], -1), cnn.fc.bias, cfg)
        self.features = int(cnn.fc.out_features)
        agg = net.aggregator
        if isinstance(agg, GATLayer):
            self.heads, self.head_features, self.slope = agg.heads, agg.head_features, agg.slope
            self.gat_w = ExactLinear(agg.W.weight, None, cfg)
            k, hf = agg.heads, agg.head_features
            a = np.zeros((2 * k, k * hf), dtype=DT)
            a_self, a_neigh = _np(agg.a_self), _np(agg.a_neigh)
            for head in range(k):
                a[head, head * hf:(head + 1) * hf] = a_self[head]
                a[k + head, head * hf:(head + 1) * hf] = a_neigh[head]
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
    def embed(self, obs) -> np.ndarray:
        """CNN features ``[B, H]`` (float64, each exactly a float32) of ``obs [B, 4, h, w]``."""
        x = _np(obs)
        if x.ndim == 3:
            x = x[None]
        n = x.shape[0]
        if n == 0:
            return np.zeros((0, self.features), dtype=DT)
        x = x.transpose(0, 2, 3, 1)  # NHWC
        for lin, k, stride, pad, pk in self.convs:
            # one grid per sample: its whole input map (every patch of it is exact)
            parts, q_out = lin.quantize_input(x, (1, 2, 3))
            t, _, hi, wi, c = parts.shape
            xp = np.zeros((t * n, hi + 2 * pad, wi + 2 * pad, c), dtype=DT)
            xp[:, pad:pad + hi, pad:pad + wi] = parts.reshape(t * n, hi, wi, c)
            hh = (xp.shape[1] - k) // stride + 1
            ww = (xp.shape[2] - k) // stride + 1
            s0, s1, s2, s3 = xp.strides
            patches = np.lib.stride_tricks.as_strided(
                xp, (t * n, hh, ww, k, k, c), (s0, s1 * stride, s2 * stride, s1, s2, s3),
                writeable=False)
            y = lin.product(patches.reshape(t, n, hh, ww, k * k * c), q_out)
            x = _pool(np.maximum(y, 0.0), pk)
        feats = np.maximum(self.fc(x.reshape(n, -1)), 0.0)
        return round_to_bits(feats, self.feature_bits, -1)

    def _mlp(self, x: np.ndarray) -> np.ndarray:
        for i, lin in enumerate(self.mlp):
            x = lin(x)
            if i < len(self.mlp) - 1:
                x = np.maximum(x, 0.0)
        return x

    def skip_logits(self, features) -> np.ndarray:
        """Logits ``[B, 5]`` of the MLP fed the CNN feature directly (GAT variants)."""
        if self.kind != "gat":
            raise ValueError("skipping the aggregation is defined for the gat aggregator only")
        return self._mlp(_np(features))

    # -- information aggregation -----------------------------------------------
    def aggregate(self, own, neigh, mask, return_attention: bool = False):
        """GAT or MAGAT output ``[Q, D]`` for ``own [Q, H]``, ``neigh [Q, M, H]``, ``mask [Q, M]``.

        Padded slots (``mask`` false) may hold anything finite; they get weight 0.
        With ``return_attention`` also ``alpha [Q, K, 1 + M]`` (slot 0 = self).
        """
        own, neigh = _np(own), _np(neigh)
        q = own.shape[0]
        neigh = neigh.reshape(q, -1, own.shape[1])
        x = np.concatenate([own[:, None], neigh], axis=1)
        full = np.concatenate([np.ones((q, 1), dtype=bool), _mask(mask).reshape(q, -1)], 1)
        s = x.shape[1]
        k, hf = self.heads, self.head_features
        if self.kind == "gat":
            h = self.gat_w(x)  # [Q, S, K H']
            sc = self.gat_a(h)  # [Q, S, 2K]
            e = sc[:, :1, :k] + sc[:, :, k:]
            e = np.where(e > 0, e, e * self.slope)
            alpha = masked_softmax_det(e, full, self.cfg)
            agg = weighted_sum_det(alpha, h.reshape(q, s, k, hf), full, self.cfg)
            out = sigmoid_det(agg, self.clamp).reshape(q, -1)
        elif self.kind == "magat":
            query = self.mq(own).reshape(q, 1, k, hf)
            key = self.mk(x).reshape(q, s, k, hf)
            value = self.mv(x).reshape(q, s, k, hf)
            e = dot_det(np.broadcast_to(query, (q, s, k, hf)), key, self.cfg) * self.score_scale
            alpha = masked_softmax_det(e, full, self.cfg)
            att = np.maximum(weighted_sum_det(alpha, value, full, self.cfg), 0.0)
            out = np.concatenate([own, att.reshape(q, -1)], axis=-1)
        else:
            raise ValueError("aggregate() is for the gat and magat aggregators; the graph "
                             "filter uses shift() and graph_filter()")
        if return_attention:
            return out, alpha.transpose(0, 2, 1)
        return out

    def shift(self, neigh, mask) -> np.ndarray:
        """One graph-filter exchange round: the mean of the neighbours' messages, ``[Q, H]``.

        Rounded to ``feature_bits`` significant bits per row (exactly a float32).
        """
        mean = masked_mean_det(_np(neigh), _mask(mask), self.cfg)
        return round_to_bits(mean, self.feature_bits, -1)

    def graph_filter(self, taps: Sequence) -> np.ndarray:
        """``relu(Linear(x^(0) ++ ... ++ x^(K)))`` of the GNN baseline, ``[Q, F]``."""
        return np.maximum(self.gf(np.concatenate([_np(t) for t in taps], axis=-1)), 0.0)

    # -- action output ---------------------------------------------------------
    def logits(self, aggregated) -> np.ndarray:
        """MLP logits ``[Q, 5]`` of aggregated features."""
        return self._mlp(_np(aggregated))


def argmax_actions(logits) -> List[int]:
    """Arg-max per row; the first maximal index on ties (the softmax is monotone)."""
    logits = np.asarray(logits)
    if logits.shape[0] == 0:
        return []
    return [int(a) for a in np.argmax(logits, axis=-1)]

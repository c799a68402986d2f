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

**Implementation.**  The arithmetic lives in :mod:`.exact_math`: numpy float64 for
the element-wise work (its per-call overhead is a third of torch's on the tiny
arrays of one agent); the matrix products of a batch go through ``torch.matmul`` on
the same memory (MKL, and torch's thread setting), small ones through numpy.  The
weights are read once from the torch net.

**What it runs.**  The engine is built from the net's named modules, each
checked: the CNN must be ``Conv2d - BatchNorm2d - ReLU - MaxPool2d`` blocks
(square kernels, no dilation or groups, zero padding; BatchNorm with running
statistics; pooling with stride = kernel, no padding, ceil mode on or off) and
a ``Linear`` + ReLU, the aggregator one of the three of
:mod:`gatgs_ros.policy.model`, the MLP ``Linear`` layers with ReLU between.
Any other module or setting is one :class:`UnsupportedModelError` naming it,
never a silently different function.

**Numerics.**  BatchNorm is folded into the convolutions (eval statistics).
Outputs match :class:`gatgs_ros.policy.model.PolicyNet` in eval mode to ~1e-6
relative (tested); they are not meant to be bit-equal to it.  The CNN feature
is rounded to ``feature_bits`` (24) significant bits of its largest entry, so
it is exactly a float32: a ROS agent can send it as ``float32[]`` and the
receiver recovers the same number (GNN messages likewise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from torch import nn

from gatgs_ros.core.grid import NUM_ACTIONS

from .exact_math import (
    DT, ExactLinear, as_float64, as_mask, dot_det, masked_mean_det, masked_softmax_det,
    max_pool, round_to_bits, sigmoid_det, weighted_sum_det,
)
from .model import CNN, MLP, GATLayer, GraphFilter, MagatLayer, PolicyNet, pool_size
from .observation import NUM_CHANNELS, fov_shape


class UnsupportedModelError(ValueError):
    """A net with a module or setting the exact engine does not reproduce."""


def _square(value, name: str, what: str) -> int:
    values = (value,) * 2 if isinstance(value, int) else tuple(value)
    if len(values) != 2 or values[0] != values[1] or not isinstance(values[0], int):
        raise UnsupportedModelError(f"{name}: {what} {value!r} is not square; the exact "
                                    "engine runs square kernels, strides and paddings")
    return values[0]


def _expect(module, kind, name: str, role: str):
    if type(module) is not kind:
        raise UnsupportedModelError(f"{name} is {type(module).__name__}, not {kind.__name__}: "
                                    f"the exact engine runs {role}")
    return module


@dataclass(frozen=True)
class ConvBlock:
    """One checked ``Conv2d - BatchNorm2d - ReLU - MaxPool2d`` block of the CNN."""

    name: str
    conv: nn.Conv2d
    bn: nn.BatchNorm2d
    kernel: int
    stride: int
    padding: int
    pool_kernel: int
    pool_ceil_mode: bool

    def out_size(self, h: int, w: int) -> Tuple[int, int]:
        """Return the block's output size for an ``h x w`` input."""
        h = (h + 2 * self.padding - self.kernel) // self.stride + 1
        w = (w + 2 * self.padding - self.kernel) // self.stride + 1
        out = (pool_size(h, self.pool_kernel, self.pool_ceil_mode),
               pool_size(w, self.pool_kernel, self.pool_ceil_mode))
        if min(h, w, *out) < 1:
            raise UnsupportedModelError(f"{self.name}: the input is too small for the "
                                        "convolution and pooling")
        return out


CNN_BLOCK = (nn.Conv2d, nn.BatchNorm2d, nn.ReLU, nn.MaxPool2d)


def conv_blocks(cnn: CNN, prefix: str = "cnn.blocks") -> List[ConvBlock]:
    """Read the CNN's modules as checked blocks (see the module doc); raise on anything else."""
    children = list(cnn.blocks.named_children())
    role = "Conv2d-BatchNorm2d-ReLU-MaxPool2d blocks"
    if not children:
        raise UnsupportedModelError(f"{prefix} is empty: the exact engine runs {role}")
    blocks, channels = [], NUM_CHANNELS
    for start in range(0, len(children), len(CNN_BLOCK)):
        group = children[start:start + len(CNN_BLOCK)]
        if len(group) < len(CNN_BLOCK):
            kinds = "-".join(type(m).__name__ for _, m in group)
            raise UnsupportedModelError(f"{prefix}.{group[0][0]}: an incomplete block "
                                        f"({kinds}); the exact engine runs {role}")
        conv, bn, _, pool = (_expect(m, kind, f"{prefix}.{n}", role)
                             for (n, m), kind in zip(group, CNN_BLOCK))
        name = f"{prefix}.{group[0][0]}"
        if conv.groups != 1 or _square(conv.dilation, name, "dilation") != 1:
            raise UnsupportedModelError(f"{name}: grouped or dilated convolutions are not "
                                        "supported")
        if isinstance(conv.padding, str) or conv.padding_mode != "zeros":
            raise UnsupportedModelError(f"{name}: padding {conv.padding!r} "
                                        f"({conv.padding_mode}) is not supported; give "
                                        "an integer zero padding")
        if conv.in_channels != channels:
            raise UnsupportedModelError(f"{name}: {conv.in_channels} input channels, but "
                                        f"{channels} arrive")
        bname = f"{prefix}.{group[1][0]}"
        if bn.num_features != conv.out_channels:
            raise UnsupportedModelError(f"{bname}: {bn.num_features} features after "
                                        f"{conv.out_channels} channels")
        if bn.running_mean is None or bn.running_var is None:
            raise UnsupportedModelError(f"{bname}: no running statistics "
                                        "(track_running_stats) to fold into the convolution")
        pname = f"{prefix}.{group[3][0]}"
        pk = _square(pool.kernel_size, pname, "kernel")
        if _square(pool.stride, pname, "stride") != pk:
            raise UnsupportedModelError(f"{pname}: stride {pool.stride} differs from the "
                                        f"kernel {pk}; the exact engine pools stride = kernel")
        if _square(pool.padding, pname, "padding") != 0 or \
                _square(pool.dilation, pname, "dilation") != 1 or pool.return_indices:
            raise UnsupportedModelError(f"{pname}: padded, dilated or index-returning "
                                        "pooling is not supported")
        blocks.append(ConvBlock(name, conv, bn, _square(conv.kernel_size, name, "kernel"),
                                _square(conv.stride, name, "stride"),
                                _square(conv.padding, name, "padding"), pk,
                                bool(pool.ceil_mode)))
        channels = conv.out_channels
    return blocks


def _linear(module, name: str, in_features: int, bias: Optional[bool] = None) -> nn.Linear:
    lin = _expect(module, nn.Linear, name, "Linear layers there")
    if lin.in_features != in_features:
        raise UnsupportedModelError(f"{name}: {lin.in_features} inputs, but {in_features} "
                                    "arrive")
    if bias is not None and (lin.bias is not None) != bias:
        raise UnsupportedModelError(f"{name}: the exact engine needs it "
                                    f"{'with' if bias else 'without'} a bias")
    return lin


def _check_modules(net: PolicyNet, used: Sequence[str]) -> None:
    """Raise unless every module of ``net`` is one the engine read (or a container of them)."""
    used = set(used)
    containers = {"", "cnn", "cnn.blocks", "aggregator", "mlp", "mlp.layers"}
    extra = [n for n, _ in net.named_modules() if n not in used and n not in containers]
    if extra:
        raise UnsupportedModelError(f"the exact engine does not run module(s) "
                                    f"{', '.join(extra)} of the net")


class ExactEngine:
    """The inference side of a :class:`PolicyNet`: exact, batch-invariant, float64."""

    def __init__(self, net: PolicyNet, cfg: Dict):
        self.cfg = dict(cfg)
        self.kind = net.aggregator_kind
        self.feature_bits = int(cfg["feature_bits"])
        self.clamp = float(cfg["exp_clamp"])
        for name, kind in (("cnn", CNN), ("mlp", MLP)):
            _expect(getattr(net, name), kind, name, f"the {kind.__name__} of gatgs_ros."
                    "policy.model")
        used = self._build_cnn(net)
        used += self._build_aggregator(net)
        width = self.aggregated_features
        self.mlp = []
        for i, layer in enumerate(net.mlp.layers):
            lin = _linear(layer, f"mlp.layers.{i}", width)
            self.mlp.append(ExactLinear(lin.weight, lin.bias, cfg))
            width = lin.out_features
            used.append(f"mlp.layers.{i}")
        if width != NUM_ACTIONS:
            raise UnsupportedModelError(f"the MLP gives {width} outputs, not {NUM_ACTIONS} "
                                        "action logits")
        _check_modules(net, used)

    def _build_cnn(self, net: PolicyNet) -> List[str]:
        """Fold each checked block into an exact convolution; return the modules read."""
        cnn, cfg = net.cnn, self.cfg
        h, w = fov_shape(net.architecture["model"]["observation"]["fov"])
        self.convs: List[Tuple[ExactLinear, ConvBlock]] = []
        used = []
        for block in conv_blocks(cnn):
            conv, bn = block.conv, block.bn
            gamma = as_float64(bn.weight) if bn.weight is not None else np.ones(bn.num_features)
            beta = as_float64(bn.bias) if bn.bias is not None else np.zeros(bn.num_features)
            scale = gamma / np.sqrt(as_float64(bn.running_var) + bn.eps)
            wt = as_float64(conv.weight) * scale[:, None, None, None]
            b = as_float64(conv.bias) if conv.bias is not None else np.zeros_like(scale)
            b = (b - as_float64(bn.running_mean)) * scale + beta
            # patches are laid out (kh, kw, c_in): match the weight to it.  The
            # observation is binary, so the first layer's input is exact on any
            # grid 2^-q with q >= 0: no remainder term is needed.
            first = not self.convs
            lin = ExactLinear(wt.transpose(0, 2, 3, 1).reshape(wt.shape[0], -1), b, cfg,
                              terms=1 if first else None)
            if first and int(lin.grid(np.ones((), dtype=DT))[0]) < 0:
                raise ValueError("first convolution too large for exact binary inputs")
            self.convs.append((lin, block))
            h, w = block.out_size(h, w)
            index = int(block.name.rsplit(".", 1)[1])
            used += [f"cnn.blocks.{index + k}" for k in range(len(CNN_BLOCK))]
        ch = self.convs[-1][1].conv.out_channels
        fc = _linear(cnn.fc, "cnn.fc", ch * h * w)
        fcw = as_float64(fc.weight).reshape(-1, ch, h, w).transpose(0, 2, 3, 1)
        self.fc = ExactLinear(fcw.reshape(fcw.shape[0], -1), fc.bias, cfg)
        self.features = int(fc.out_features)
        return used + ["cnn.fc"]

    def _build_aggregator(self, net: PolicyNet) -> List[str]:
        """Read the aggregator the net's kind names; return the modules read."""
        agg, cfg, h = net.aggregator, self.cfg, self.features
        kinds = {"gat": GATLayer, "graph_filter": GraphFilter, "magat": MagatLayer}
        if self.kind not in kinds:
            raise UnsupportedModelError(f"unsupported aggregator kind {self.kind!r}")
        _expect(agg, kinds[self.kind], "aggregator", f"the {self.kind} aggregator")
        if self.kind == "gat":
            k, hf = agg.heads, agg.head_features
            self.heads, self.head_features, self.slope = k, hf, agg.slope
            self.gat_w = ExactLinear(_linear(agg.W, "aggregator.W", h, False).weight, None,
                                     cfg)
            if agg.W.out_features != k * hf or tuple(agg.a_self.shape) != (k, hf) or \
                    tuple(agg.a_neigh.shape) != (k, hf):
                raise UnsupportedModelError(f"aggregator: W and the attention vectors do "
                                            f"not have {k} heads of {hf} features")
            a = np.zeros((2 * k, k * hf), dtype=DT)
            a_self, a_neigh = as_float64(agg.a_self), as_float64(agg.a_neigh)
            for head in range(k):
                a[head, head * hf:(head + 1) * hf] = a_self[head]
                a[k + head, head * hf:(head + 1) * hf] = a_neigh[head]
            self.gat_a = ExactLinear(a, None, cfg)
            self.aggregated_features = k * hf
            return ["aggregator", "aggregator.W"]
        if self.kind == "graph_filter":
            self.taps = agg.taps
            lin = _linear(agg.lin, "aggregator.lin", (agg.taps + 1) * h)
            self.gf = ExactLinear(lin.weight, lin.bias, cfg)
            self.aggregated_features = lin.out_features
            return ["aggregator", "aggregator.lin"]
        k, hf = agg.heads, agg.head_features
        self.heads, self.head_features = k, hf
        for name in ("q", "k", "v"):
            lin = _linear(getattr(agg, name), f"aggregator.{name}", h, False)
            if lin.out_features != k * hf:
                raise UnsupportedModelError(f"aggregator.{name}: {lin.out_features} outputs, "
                                            f"not {k} heads of {hf}")
            setattr(self, f"m{name}", ExactLinear(lin.weight, None, cfg))
        self.score_scale = 1.0 / math.sqrt(hf)
        self.aggregated_features = h + k * hf
        return ["aggregator", "aggregator.q", "aggregator.k", "aggregator.v"]

    # -- information extraction ------------------------------------------------
    def embed(self, obs) -> np.ndarray:
        """CNN features ``[B, H]`` (float64, each exactly a float32) of ``obs [B, 4, h, w]``."""
        x = as_float64(obs)
        if x.ndim == 3:
            x = x[None]
        n = x.shape[0]
        if n == 0:
            return np.zeros((0, self.features), dtype=DT)
        x = x.transpose(0, 2, 3, 1)  # NHWC
        for lin, block in self.convs:
            k, stride, pad = block.kernel, block.stride, block.padding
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
            x = max_pool(np.maximum(y, 0.0), block.pool_kernel, block.pool_ceil_mode)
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
        return self._mlp(as_float64(features))

    # -- information aggregation -----------------------------------------------
    def aggregate(self, own, neigh, mask, return_attention: bool = False):
        """GAT or MAGAT output ``[Q, D]`` for ``own [Q, H]``, ``neigh [Q, M, H]``, ``mask [Q, M]``.

        Padded slots (``mask`` false) may hold anything finite; they get weight 0.
        With ``return_attention`` also ``alpha [Q, K, 1 + M]`` (slot 0 = self).
        """
        own, neigh = as_float64(own), as_float64(neigh)
        q = own.shape[0]
        neigh = neigh.reshape(q, -1, own.shape[1])
        x = np.concatenate([own[:, None], neigh], axis=1)
        full = np.concatenate([np.ones((q, 1), dtype=bool), as_mask(mask).reshape(q, -1)], 1)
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
        mean = masked_mean_det(as_float64(neigh), as_mask(mask), self.cfg)
        return round_to_bits(mean, self.feature_bits, -1)

    def graph_filter(self, taps: Sequence) -> np.ndarray:
        """``relu(Linear(x^(0) ++ ... ++ x^(K)))`` of the GNN baseline, ``[Q, F]``."""
        return np.maximum(self.gf(np.concatenate([as_float64(t) for t in taps], axis=-1)), 0.0)

    # -- action output ---------------------------------------------------------
    def logits(self, aggregated) -> np.ndarray:
        """MLP logits ``[Q, 5]`` of aggregated features."""
        return self._mlp(as_float64(aggregated))


def argmax_actions(logits) -> List[int]:
    """Arg-max per row; the first maximal index on ties (the softmax is monotone)."""
    logits = np.asarray(logits)
    if logits.shape[0] == 0:
        return []
    return [int(a) for a in np.argmax(logits, axis=-1)]

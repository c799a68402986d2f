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

from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from torch import nn

from gatgs_ros.core.grid import NUM_ACTIONS

from .exact_engine import ConvGeometry, EngineSpec
from .exact_math import DT, as_float64
from .model import CNN, MLP, GATLayer, GraphFilter, MagatLayer, PolicyNet, pool_size
from .observation import NUM_CHANNELS, fov_shape
from .variants import GAT, GRAPH_FILTER, MAGAT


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


def read_net(net: PolicyNet) -> EngineSpec:
    """Check ``net``'s modules and read them into an :class:`EngineSpec` (float64 arrays).

    BatchNorm is folded into each convolution (eval statistics); the convolution
    weights are laid out for the engine's patches ``(kh, kw, c_in)`` and the fc
    weight for its NHWC input.  Any module or setting the engine does not
    reproduce is one :class:`UnsupportedModelError`.
    """
    for name, kind in (("cnn", CNN), ("mlp", MLP)):
        _expect(getattr(net, name), kind, name, f"the {kind.__name__} of gatgs_ros."
                "policy.model")
    arrays: Dict[str, np.ndarray] = {}
    convs, used, features = _read_cnn(net, arrays)
    kind = net.aggregator_kind
    params, width, more = _read_aggregator(net, kind, features, arrays)
    used += more
    for i, layer in enumerate(net.mlp.layers):
        lin = _linear(layer, f"mlp.layers.{i}", width)
        arrays[f"mlp{i}.weight"] = as_float64(lin.weight)
        if lin.bias is not None:
            arrays[f"mlp{i}.bias"] = as_float64(lin.bias)
        width = lin.out_features
        used.append(f"mlp.layers.{i}")
    if width != NUM_ACTIONS:
        raise UnsupportedModelError(f"the MLP gives {width} outputs, not {NUM_ACTIONS} "
                                    "action logits")
    _check_modules(net, used)
    return EngineSpec(kind, convs, arrays, params)


def _read_cnn(net: PolicyNet, arrays: Dict[str, np.ndarray]
              ) -> Tuple[List[ConvGeometry], List[str], int]:
    """Fold each checked block into a convolution's arrays; ``(geometry, modules, H)``."""
    cnn = net.cnn
    h, w = fov_shape(net.architecture["model"]["observation"]["fov"])
    convs: List[ConvGeometry] = []
    used = []
    blocks = conv_blocks(cnn)
    for i, block in enumerate(blocks):
        conv, bn = block.conv, block.bn
        gamma = as_float64(bn.weight) if bn.weight is not None else np.ones(bn.num_features)
        beta = as_float64(bn.bias) if bn.bias is not None else np.zeros(bn.num_features)
        scale = gamma / np.sqrt(as_float64(bn.running_var) + bn.eps)
        wt = as_float64(conv.weight) * scale[:, None, None, None]
        b = as_float64(conv.bias) if conv.bias is not None else np.zeros_like(scale)
        arrays[f"conv{i}.weight"] = wt.transpose(0, 2, 3, 1).reshape(wt.shape[0], -1)
        arrays[f"conv{i}.bias"] = (b - as_float64(bn.running_mean)) * scale + beta
        convs.append(ConvGeometry(block.kernel, block.stride, block.padding,
                                  block.pool_kernel, block.pool_ceil_mode))
        h, w = block.out_size(h, w)
        index = int(block.name.rsplit(".", 1)[1])
        used += [f"cnn.blocks.{index + k}" for k in range(len(CNN_BLOCK))]
    ch = blocks[-1].conv.out_channels
    fc = _linear(cnn.fc, "cnn.fc", ch * h * w)
    fcw = as_float64(fc.weight).reshape(-1, ch, h, w).transpose(0, 2, 3, 1)
    arrays["fc.weight"] = fcw.reshape(fcw.shape[0], -1)
    if fc.bias is not None:
        arrays["fc.bias"] = as_float64(fc.bias)
    return convs, used + ["cnn.fc"], int(fc.out_features)


def _read_aggregator(net: PolicyNet, kind: str, h: int, arrays: Dict[str, np.ndarray]
                     ) -> Tuple[Dict[str, float], int, List[str]]:
    """Read the aggregator ``kind`` names: ``(params, output width, modules read)``."""
    agg = net.aggregator
    kinds = {GAT: GATLayer, GRAPH_FILTER: GraphFilter, MAGAT: MagatLayer}
    if kind not in kinds:
        raise UnsupportedModelError(f"unsupported aggregator kind {kind!r}")
    _expect(agg, kinds[kind], "aggregator", f"the {kind} aggregator")
    if kind == GAT:
        k, hf = agg.heads, agg.head_features
        arrays["gat.W"] = as_float64(_linear(agg.W, "aggregator.W", h, False).weight)
        if agg.W.out_features != k * hf or tuple(agg.a_self.shape) != (k, hf) or \
                tuple(agg.a_neigh.shape) != (k, hf):
            raise UnsupportedModelError(f"aggregator: W and the attention vectors do "
                                        f"not have {k} heads of {hf} features")
        a = np.zeros((2 * k, k * hf), dtype=DT)
        a_self, a_neigh = as_float64(agg.a_self), as_float64(agg.a_neigh)
        for head in range(k):
            a[head, head * hf:(head + 1) * hf] = a_self[head]
            a[k + head, head * hf:(head + 1) * hf] = a_neigh[head]
        arrays["gat.a"] = a
        params = {"heads": k, "head_features": hf, "slope": float(agg.slope)}
        return params, k * hf, ["aggregator", "aggregator.W"]
    if kind == GRAPH_FILTER:
        lin = _linear(agg.lin, "aggregator.lin", (agg.taps + 1) * h)
        arrays["gf.weight"] = as_float64(lin.weight)
        if lin.bias is not None:
            arrays["gf.bias"] = as_float64(lin.bias)
        return {"taps": int(agg.taps)}, int(lin.out_features), ["aggregator", "aggregator.lin"]
    k, hf = agg.heads, agg.head_features
    for name in ("q", "k", "v"):
        lin = _linear(getattr(agg, name), f"aggregator.{name}", h, False)
        if lin.out_features != k * hf:
            raise UnsupportedModelError(f"aggregator.{name}: {lin.out_features} outputs, "
                                        f"not {k} heads of {hf}")
        arrays[f"magat.{name}"] = as_float64(lin.weight)
    return ({"heads": k, "head_features": hf}, h + k * hf,
            ["aggregator", "aggregator.q", "aggregator.k", "aggregator.v"])

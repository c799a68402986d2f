"""The exact inference engine over plain arrays: what a robot runs, with or without torch.

:mod:`gatgs_ros.policy.exact` says why the arithmetic is exact and reads a torch
:class:`~gatgs_ros.policy.model.PolicyNet` into an :class:`EngineSpec`: the CNN
blocks' geometry and the float64 arrays of every layer (BatchNorm folded into the
convolutions, weights laid out for the engine's products).  :class:`ExactEngine`
runs a spec with numpy alone (:mod:`.exact_math`), so the same spec, read from a
checkpoint through torch or from its ``.npz`` export without it
(:mod:`gatgs_ros.policy.export`), gives the same bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Sequence, Tuple

import numpy as np

from gatgs_ros.core.grid import NUM_ACTIONS

from .exact_math import (
    DT, ExactLinear, as_float64, as_mask, dot_det, masked_mean_det, masked_softmax_det,
    max_pool, round_to_bits, sigmoid_det, weighted_sum_det,
)
from .variants import AGGREGATORS, GAT, GRAPH_FILTER, MAGAT


@dataclass(frozen=True)
class ConvGeometry:
    """One CNN block: a square convolution, then max-pooling with stride = kernel."""

    kernel: int
    stride: int
    padding: int
    pool_kernel: int
    pool_ceil_mode: bool


@dataclass
class EngineSpec:
    """What :class:`ExactEngine` runs: the aggregator kind, the block geometry, the arrays.

    ``arrays`` (float64) holds ``conv<i>.weight`` ``[C_out, k*k*C_in]`` (patch order
    ``(kh, kw, c_in)``, BatchNorm folded) and ``conv<i>.bias``, ``fc.weight`` (inputs
    in NHWC order) and ``fc.bias``, the aggregator's (``gat.W``, ``gat.a``;
    ``gf.weight``, ``gf.bias``; ``magat.q``/``k``/``v``) and ``mlp<i>.weight`` /
    ``mlp<i>.bias``.  ``params`` holds the aggregator's sizes (``heads``,
    ``head_features``, ``slope``, ``taps``).
    """

    kind: str
    convs: List[ConvGeometry]
    arrays: Dict[str, np.ndarray]
    params: Dict[str, float] = field(default_factory=dict)

    @property
    def mlp_layers(self) -> int:
        """How many Linear layers the MLP has."""
        return sum(1 for k in self.arrays if k.startswith("mlp") and k.endswith(".weight"))


class ExactEngine:
    """The inference side of a policy net: exact, batch-invariant, float64, numpy only."""

    def __init__(self, spec: EngineSpec, cfg: Dict):
        if spec.kind not in AGGREGATORS:
            raise ValueError(f"unsupported aggregator kind {spec.kind!r}")
        self.spec = spec
        self.cfg = dict(cfg)
        self.kind = spec.kind
        self.feature_bits = int(cfg["feature_bits"])
        self.clamp = float(cfg["exp_clamp"])
        arrays = spec.arrays

        def linear(name: str, terms=None) -> ExactLinear:
            return ExactLinear(arrays[f"{name}.weight"], arrays.get(f"{name}.bias"), cfg, terms)

        self.convs: List[Tuple[ExactLinear, ConvGeometry]] = []
        for i, geometry in enumerate(spec.convs):
            # The observation is binary, so the first layer's input is exact on any
            # grid 2^-q with q >= 0: no remainder term is needed.
            lin = linear(f"conv{i}", terms=1 if i == 0 else None)
            if i == 0 and int(lin.grid(np.ones((), dtype=DT))[0]) < 0:
                raise ValueError("first convolution too large for exact binary inputs")
            self.convs.append((lin, geometry))
        self.fc = linear("fc")
        self.features = self.fc.out_features
        p = spec.params
        if self.kind == GAT:
            self.heads, self.head_features = int(p["heads"]), int(p["head_features"])
            self.slope = float(p["slope"])
            self.gat_w = ExactLinear(arrays["gat.W"], None, cfg)
            self.gat_a = ExactLinear(arrays["gat.a"], None, cfg)
            self.aggregated_features = self.heads * self.head_features
        elif self.kind == GRAPH_FILTER:
            self.taps = int(p["taps"])
            self.gf = linear("gf")
            self.aggregated_features = self.gf.out_features
        else:
            self.heads, self.head_features = int(p["heads"]), int(p["head_features"])
            for name in ("q", "k", "v"):
                setattr(self, f"m{name}", ExactLinear(arrays[f"magat.{name}"], None, cfg))
            self.score_scale = 1.0 / math.sqrt(self.head_features)
            self.aggregated_features = self.features + self.heads * self.head_features
        self.mlp = [linear(f"mlp{i}") for i in range(spec.mlp_layers)]
        if not self.mlp or self.mlp[-1].out_features != NUM_ACTIONS:
            raise ValueError(f"the MLP must end in {NUM_ACTIONS} action logits")

    @classmethod
    def from_net(cls, net, cfg: Dict) -> "ExactEngine":
        """Read a torch :class:`~gatgs_ros.policy.model.PolicyNet` (checked) into an engine."""
        from .exact import read_net  # noqa: PLC0415 (imports torch)

        return cls(read_net(net), cfg)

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
        if self.kind != GAT:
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
        if self.kind == GAT:
            h = self.gat_w(x)  # [Q, S, K H']
            sc = self.gat_a(h)  # [Q, S, 2K]
            e = sc[:, :1, :k] + sc[:, :, k:]
            e = np.where(e > 0, e, e * self.slope)
            alpha = masked_softmax_det(e, full, self.cfg)
            agg = weighted_sum_det(alpha, h.reshape(q, s, k, hf), full, self.cfg)
            out = sigmoid_det(agg, self.clamp).reshape(q, -1)
        elif self.kind == MAGAT:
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

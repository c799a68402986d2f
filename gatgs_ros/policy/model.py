"""The network (paper sections 4.3-4.5, 5.1) as differentiable torch modules.

``PolicyNet`` = CNN (information extraction) -> aggregator (information
aggregation) -> MLP (action output, 5 logits; softmax + arg-max outside).
These float32 modules are what training optimises and what checkpoints store.
Inference in the simulator and the ROS agents runs the *same weights* through
:class:`gatgs_ros.policy.exact.ExactEngine`, which reproduces this forward pass
(to ~1e-6) in exact, batch-invariant arithmetic; the tests check the two agree.

* **CNN**: three ``Conv2d(k, stride, padding) - BatchNorm2d - ReLU - MaxPool2d``
  modules, then ``Linear(flat, H) - ReLU``.  With the default 7x7 FOV, padding
  1 and ``MaxPool2d(2, ceil_mode=True)`` the sizes are 7 -> 4 -> 2 -> 1 (the
  paper's "no padding" cannot survive three poolings; see config/policy.yaml).
* **GAT** (Eq. 4-10): per head ``k`` a shared ``W^k`` (``H' x H``, no bias),
  ``e_ij = LeakyReLU(a^k . [h_i ++ h_j])`` with ``a^k`` split into the self and
  neighbour halves, softmax over ``S_i`` plus the agent itself, then
  ``sigmoid(sum_j alpha_ij W^k o_j)``; heads concatenated to ``K H' = H``
  features.  (Eq. 9 of the paper writes ``W^k o_i`` inside the sum; we follow
  Eq. 8 and the GAT paper: the neighbour's transformed feature.)
* **Skipping the aggregation layer** (4.4.1): the H-dim CNN feature goes
  straight into the same MLP (``skip_logits``); defined because ``K H' = H``.
* **GraphFilter** (GNN baseline): ``x^(0)`` = CNN feature, ``x^(k)`` = the mean
  of the neighbours' ``x^(k-1)`` (row-normalised adjacency, zero without
  neighbours), ``relu(Linear(x^(0) ++ ... ++ x^(K)))``.  Li et al. normalise by
  the spectral radius, which no robot can compute locally; the mean can.
* **MagatLayer** (MAGAT-B): per head ``q = W_Q o_i``, ``k_j = W_K o_j``,
  ``v_j = W_V o_j``, ``alpha = softmax_j(q . k_j / sqrt(d))`` over the
  neighbours plus itself, ``relu(sum alpha v)``; 4 heads x 8 = a 32-feature
  bottleneck, concatenated with the agent's own CNN feature before the MLP.

Batched training input: ``obs [Q, 4, r_h, r_w]`` for ``Q`` agents (any number
of cases stacked) and ``neighbours [Q, M]`` long, each row the indexes (into
``Q``) of that agent's communication set, ``-1`` padding.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any, Dict, List, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.nn.utils.fusion import fuse_conv_bn_weights

from gatgs_ros.core.grid import NUM_ACTIONS

from .observation import NUM_CHANNELS, fov_shape
from .variants import GAT, GRAPH_FILTER, MAGAT


def pool_size(size: int, kernel: int, ceil_mode: bool) -> int:
    """Return the size ``MaxPool2d(kernel, ceil_mode=...)`` gives one axis (stride = kernel)."""
    if ceil_mode:
        out = -(-(size - kernel) // kernel) + 1
        if (out - 1) * kernel >= size:
            out -= 1
        return out
    return (size - kernel) // kernel + 1


def cnn_sizes(model: Dict[str, Any]) -> List[Tuple[int, int]]:
    """Spatial size after each CNN module, e.g. ``[(4, 4), (2, 2), (1, 1)]`` for 7x7."""
    c = model["cnn"]
    h, w = fov_shape(model["observation"]["fov"])
    k, s, p = int(c["kernel_size"]), int(c["stride"]), int(c["padding"])
    pk, ceil = int(c["pool_kernel"]), bool(c["pool_ceil_mode"])
    sizes = []
    for _ in c["channels"]:
        h, w = (h + 2 * p - k) // s + 1, (w + 2 * p - k) // s + 1
        if h < 1 or w < 1:
            raise ValueError("the FOV is too small for the convolutions")
        h, w = pool_size(h, pk, ceil), pool_size(w, pk, ceil)
        if h < 1 or w < 1:
            raise ValueError("the FOV is too small for the poolings: change padding or "
                             "pool settings in config/policy.yaml")
        sizes.append((h, w))
    return sizes


def dense_taps(size_in: Tuple[int, int], conv: nn.Conv2d) -> "torch.Tensor | None":
    """Kernel tap of every (input cell, output cell) pair, for a convolution on a tiny input.

    Returns ``[ih, iw, oh, ow]`` indexes into the kernel's ``k * k`` taps
    (``k * k`` = none: the pair is out of reach), or ``None`` when the input has
    more cells than the kernel: only then is the convolution as one dense
    matrix (:func:`dense_conv`) no more multiplications than the convolution,
    and oneDNN's convolution on a 2x2 input is mostly overhead.
    """
    k, s, p = conv.kernel_size[0], conv.stride[0], conv.padding[0]
    h, w = size_in
    if h * w > k * k or conv.kernel_size[1] != k or conv.stride[1] != s \
            or conv.padding[1] != p or conv.dilation != (1, 1) or conv.groups != 1:
        return None
    axes = []
    for n in (h, w):
        out = torch.arange((n + 2 * p - k) // s + 1)
        tap = torch.arange(n)[:, None] + p - out[None, :] * s  # [in, out]
        axes.append(torch.where((tap >= 0) & (tap < k), tap, -1))
    rows, cols = axes
    both = (rows[:, None, :, None] >= 0) & (cols[None, :, None, :] >= 0)
    return torch.where(both, rows[:, None, :, None] * k + cols[None, :, None, :], k * k)


def dense_conv(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor,
               taps: torch.Tensor) -> torch.Tensor:
    """``conv2d(x, weight, bias)`` as one matrix product, with :func:`dense_taps`' ``taps``.

    The result is channels-last, as oneDNN's convolution of a channels-last input is.
    """
    co, ci, k, _ = weight.shape
    ih, iw, oh, ow = taps.shape
    flat = torch.cat([weight.permute(2, 3, 1, 0).reshape(k * k, ci * co),
                      weight.new_zeros(1, ci * co)])
    dense = flat[taps.to(weight.device)].reshape(ih, iw, oh, ow, ci, co)
    dense = dense.permute(0, 1, 4, 2, 3, 5).reshape(ih * iw * ci, oh * ow * co)
    rows = x.permute(0, 2, 3, 1).reshape(len(x), -1)
    y = rows @ dense if bias is None else torch.addmm(bias.repeat(oh * ow), rows, dense)
    return y.reshape(len(x), oh, ow, co).permute(0, 3, 1, 2)


class CNN(nn.Module):
    """Information extraction: observation ``[B, 4, r_h, r_w]`` -> feature ``[B, H]``.

    A block whose input is no larger than its kernel (the last, 2x2, of the
    default 7x7 FOV) convolves as one matrix product (:func:`dense_conv`):
    the same function, its forward and backward 1.8x as fast as oneDNN's
    convolution on this 2x2 input (bench/training.py, docs/training.md).
    """

    def __init__(self, model: Dict[str, Any]):
        super().__init__()
        c = model["cnn"]
        self.sizes = cnn_sizes(model)
        layers = []
        cin = NUM_CHANNELS
        for cout in c["channels"]:
            layers += [
                nn.Conv2d(cin, int(cout), int(c["kernel_size"]), int(c["stride"]),
                          int(c["padding"])),
                nn.BatchNorm2d(int(cout)),
                nn.ReLU(),
                nn.MaxPool2d(int(c["pool_kernel"]), ceil_mode=bool(c["pool_ceil_mode"])),
            ]
            cin = int(cout)
        self.blocks = nn.Sequential(*layers)
        inputs = [fov_shape(model["observation"]["fov"])] + self.sizes[:-1]
        # Plain attributes, not buffers: checkpoints hold only the weights.
        self.taps = [dense_taps(size, layers[4 * b]) for b, size in enumerate(inputs)]
        h, w = self.sizes[-1]
        self.fc = nn.Linear(cin * h * w, int(c["features"]))

    def _blocks(self):
        """Yield each block's ``(convolve, Conv2d, BatchNorm2d, ReLU, MaxPool2d)``.

        ``convolve(x, weight, bias)`` is the block's convolution with those weights.
        """
        layers = list(self.blocks)
        for b, taps in enumerate(self.taps):
            conv = layers[4 * b]
            convolve = conv._conv_forward if taps is None else partial(dense_conv, taps=taps)
            yield (convolve, *layers[4 * b:4 * b + 4])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Return the H-dim feature of each observation.

        Each block pools before its ReLU: the two commute (ReLU is monotone and
        the pooling takes maxima), so values and gradients are exactly those of
        Conv-BN-ReLU-Pool, with the ReLU and its backward on a quarter of the values.
        """
        x = obs
        for convolve, conv, bn, relu, pool in self._blocks():
            x = relu(pool(bn(convolve(x, conv.weight, conv.bias))))
        return F.relu(self.fc(x.flatten(1)))

    def folded_forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Return ``forward`` in eval mode, each BatchNorm folded into its convolution.

        The same function as ``self.eval()(obs)`` up to float rounding, with one
        operation less per block and nothing copied: training's selection pass
        runs it on every minibatch (:mod:`gatgs_ros.training.samples`).
        """
        x = obs
        for convolve, conv, bn, relu, pool in self._blocks():
            w, b = fuse_conv_bn_weights(conv.weight, conv.bias, bn.running_mean,
                                        bn.running_var, bn.eps, bn.weight, bn.bias)
            x = relu(pool(convolve(x, w, b)))
        return F.relu(self.fc(x.flatten(1)))


class GATLayer(nn.Module):
    """One multi-head graph-attention layer (Eq. 4-10), ``H -> K * H'``."""

    def __init__(self, in_features: int, heads: int, head_features: int, slope: float):
        super().__init__()
        self.heads, self.head_features, self.slope = int(heads), int(head_features), float(slope)
        self.W = nn.Linear(in_features, self.heads * self.head_features, bias=False)
        bound = 1.0 / math.sqrt(2 * self.head_features)
        self.a_self = nn.Parameter(torch.empty(self.heads, self.head_features).uniform_(
            -bound, bound))
        self.a_neigh = nn.Parameter(torch.empty(self.heads, self.head_features).uniform_(
            -bound, bound))

    @property
    def out_features(self) -> int:
        """``K * H'``."""
        return self.heads * self.head_features

    def project(self, x: torch.Tensor):
        """Per node ``h = W x`` ``[..., K, H']`` and its two attention scores ``[..., K]``.

        ``e_ij`` is ``a_self . h_i + a_neigh . h_j``, so both halves are a
        node's own: :meth:`on_graph` computes them once per node, not per edge.
        """
        h = self.W(x).unflatten(-1, (self.heads, self.head_features))
        return h, (h * self.a_self).sum(-1), (h * self.a_neigh).sum(-1)

    def attend(self, own, neigh, mask: torch.Tensor, return_attention: bool = False):
        """Eq. 4-10 from :meth:`project` of the agents (``own``) and of their slots (``neigh``)."""
        (h_own, self_own, neigh_own), (h, _, neigh_score) = own, neigh
        e = self_own[:, None] + torch.cat([neigh_own[:, None], neigh_score], 1)  # [Q, 1+M, K]
        full = torch.cat([torch.ones_like(mask[:, :1]), mask], 1)
        e = F.leaky_relu(e, self.slope).masked_fill(~full[..., None], float("-inf"))
        alpha = torch.softmax(e, dim=1)
        total = alpha[:, 0, :, None] * h_own + (alpha[:, 1:, :, None] * h).sum(1)
        out = torch.sigmoid(total).flatten(1)
        if return_attention:
            return out, alpha.permute(0, 2, 1)
        return out

    def forward(self, own: torch.Tensor, neigh: torch.Tensor, mask: torch.Tensor,
                return_attention: bool = False):
        """``own [Q, H]``, ``neigh [Q, M, H]``, ``mask [Q, M]`` -> ``[Q, K H']``.

        With ``return_attention`` also ``alpha [Q, K, 1 + M]`` (slot 0: the agent).
        """
        return self.attend(self.project(own), self.project(neigh), mask, return_attention)

    def on_graph(self, feats: torch.Tensor, idx: torch.Tensor, mask: torch.Tensor,
                 rows: torch.Tensor = None) -> torch.Tensor:
        """``forward(feats[rows], feats[idx], mask)``, each node projected once.

        ``idx [Q, M]`` rows of ``feats`` (any value where ``mask`` is false),
        ``rows`` the agents (default every row).  The same function: in
        training most of the layer's work was ``W`` on the ``1 + M`` slots of
        every agent, repeating each node's product for every agent that hears it.
        """
        h, self_score, neigh_score = self.project(feats)
        own = (h, self_score, neigh_score) if rows is None else \
            (h[rows], self_score[rows], neigh_score[rows])
        return self.attend(own, (h[idx], None, neigh_score[idx]), mask)


class GraphFilter(nn.Module):
    """The GNN baseline's K-tap graph filter, ``(K + 1) H -> F``."""

    def __init__(self, in_features: int, taps: int, out_features: int):
        super().__init__()
        self.taps = int(taps)
        self.out_features = int(out_features)
        self.lin = nn.Linear((self.taps + 1) * in_features, self.out_features)

    @staticmethod
    def shift(neigh: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """One exchange round: the mean of the neighbours' signals (zero without any)."""
        m = mask.to(neigh.dtype)[..., None]
        return (neigh * m).sum(1) / m.sum(1).clamp(min=1)

    def forward(self, taps: List[torch.Tensor]) -> torch.Tensor:
        """``taps = [x^(0), ..., x^(K)]`` each ``[Q, H]`` -> ``[Q, F]``."""
        return F.relu(self.lin(torch.cat(taps, -1)))


class MagatLayer(nn.Module):
    """MAGAT-B's key-query attention with a bottleneck and skip concatenation."""

    def __init__(self, in_features: int, heads: int, head_features: int):
        super().__init__()
        self.heads, self.head_features = int(heads), int(head_features)
        width = self.heads * self.head_features
        self.q = nn.Linear(in_features, width, bias=False)
        self.k = nn.Linear(in_features, width, bias=False)
        self.v = nn.Linear(in_features, width, bias=False)
        self.in_features = in_features

    @property
    def out_features(self) -> int:
        """``H + K d``: own feature ++ attention output."""
        return self.in_features + self.heads * self.head_features

    def project(self, x: torch.Tensor):
        """Per node key and value ``[..., K, d]`` (:meth:`GATLayer.project`'s role)."""
        shape = (self.heads, self.head_features)
        return self.k(x).unflatten(-1, shape), self.v(x).unflatten(-1, shape)

    def attend(self, own: torch.Tensor, own_kv, neigh_kv, mask: torch.Tensor,
               return_attention: bool = False):
        """Attention of ``own [Q, H]`` over itself (``own_kv``) and its slots (``neigh_kv``)."""
        query = self.q(own).unflatten(-1, (self.heads, self.head_features))[:, None]
        key, value = (torch.cat([a[:, None], b], 1) for a, b in zip(own_kv, neigh_kv))
        full = torch.cat([torch.ones_like(mask[:, :1]), mask], 1)
        e = (query * key).sum(-1) / math.sqrt(self.head_features)
        e = e.masked_fill(~full[..., None], float("-inf"))
        alpha = torch.softmax(e, dim=1)
        out = F.relu((alpha[..., None] * value).sum(1)).flatten(1)
        out = torch.cat([own, out], -1)
        if return_attention:
            return out, alpha.permute(0, 2, 1)
        return out

    def forward(self, own: torch.Tensor, neigh: torch.Tensor, mask: torch.Tensor,
                return_attention: bool = False):
        """``own [Q, H]``, ``neigh [Q, M, H]``, ``mask [Q, M]`` -> ``[Q, H + K d]``."""
        return self.attend(own, self.project(own), self.project(neigh), mask, return_attention)

    def on_graph(self, feats: torch.Tensor, idx: torch.Tensor, mask: torch.Tensor,
                 rows: torch.Tensor = None) -> torch.Tensor:
        """``forward(feats[rows], feats[idx], mask)``, each node projected once."""
        key, value = self.project(feats)
        own = (key, value) if rows is None else (key[rows], value[rows])
        return self.attend(feats if rows is None else feats[rows], own,
                           (key[idx], value[idx]), mask)


class MLP(nn.Module):
    """Action output layer: ``in -> hidden... -> 5`` logits (ReLU between)."""

    def __init__(self, in_features: int, hidden: List[int]):
        super().__init__()
        sizes = [int(in_features), *[int(h) for h in hidden], NUM_ACTIONS]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits ``[Q, 5]``."""
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = F.relu(x)
        return x


class PolicyNet(nn.Module):
    """CNN -> aggregator -> MLP for one architecture (``VariantConfig.architecture()``)."""

    def __init__(self, architecture: Dict[str, Any]):
        super().__init__()
        self.architecture = architecture
        model = architecture["model"]
        self.aggregator_kind = architecture["aggregator"]
        self.cnn = CNN(model)
        h = int(model["cnn"]["features"])
        if self.aggregator_kind == GAT:
            g = model["gat"]
            self.aggregator = GATLayer(h, g["heads"], g["head_features"], g["leaky_relu_slope"])
        elif self.aggregator_kind == GRAPH_FILTER:
            g = model["graph_filter"]
            self.aggregator = GraphFilter(h, g["taps"], g["features"])
        elif self.aggregator_kind == MAGAT:
            g = model["magat"]
            self.aggregator = MagatLayer(h, g["heads"], g["head_features"])
        else:
            raise ValueError(f"unknown aggregator {self.aggregator_kind!r}")
        self.mlp = MLP(self.aggregator.out_features, model["mlp"]["hidden"])

    def skip_logits(self, features: torch.Tensor) -> torch.Tensor:
        """MLP on the CNN feature, aggregation skipped (section 4.4.1)."""
        return self.mlp(features)

    def forward(self, obs: torch.Tensor, neighbours: torch.Tensor) -> torch.Tensor:
        """Batched logits ``[Q, 5]`` (see the module doc for the layout)."""
        return self.aggregate_logits(self.cnn(obs), neighbours)

    def logits_and_skip(self, obs: torch.Tensor, neighbours: torch.Tensor):
        """Return ``forward``'s logits and ``skip_logits`` of the same CNN features."""
        feats = self.cnn(obs)
        return self.aggregate_logits(feats, neighbours), self.skip_logits(feats)

    def aggregate_logits(self, feats: torch.Tensor, neighbours: torch.Tensor) -> torch.Tensor:
        """Return the logits from CNN features ``[Q, H]`` and neighbour rows (-1 = none)."""
        mask = neighbours >= 0
        idx = neighbours.clamp(min=0)
        if self.aggregator_kind == GRAPH_FILTER:
            taps = [feats]
            for _ in range(self.aggregator.taps):
                taps.append(self.aggregator.shift(taps[-1][idx], mask))
            return self.mlp(self.aggregator(taps))
        return self.mlp(self.aggregator.on_graph(feats, idx, mask))


def build_net(architecture: Dict[str, Any], seed: int = None, gain: float = 1.0) -> PolicyNet:
    """Build a fresh (untrained) net; with ``seed`` its weights are reproducible.

    ``gain`` multiplies every weight matrix and attention vector of the fresh
    net.  At the default init a random policy barely reacts to its neighbours;
    with ``gain`` around 8 its actions do, which exercises the communication
    paths in smoke tests (and in the ROS equivalence test).
    """
    def make():
        net = PolicyNet(architecture)
        if gain != 1.0:
            with torch.no_grad():
                for name, p in net.named_parameters():
                    if p.dim() > 1 or name.endswith(("a_self", "a_neigh")):
                        p.mul_(float(gain))
        return net

    if seed is None:
        return make()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return make()

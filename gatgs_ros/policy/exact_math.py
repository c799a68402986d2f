"""The exact arithmetic of :mod:`gatgs_ros.policy.exact`: sums that cannot depend on order.

Numpy only (see that module's doc for why and how): power-of-two grids, exact
matrix products (:class:`ExactLinear`), deterministic ``exp``/sigmoid, softmax,
weighted sums and means over a robot's own slots.  Written by hand because no
library offers batch-invariant float arithmetic.  Torch speeds up the products
of big batches when the process has loaded it; the bits are the same without it.
"""

from __future__ import annotations

import math
import sys
from typing import Dict, Optional, Tuple

import numpy as np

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
    # np.minimum/np.maximum, not np.clip: the same values, without np.clip's per-call
    # overhead (several microseconds, and this runs dozens of times an agent step).
    b = np.minimum(np.maximum(np.asarray(bits, dtype=np.int64), -_EXP_LIMIT), _EXP_LIMIT)
    return ((b + 1023) << 52).view(DT)


def quantize(x: np.ndarray, bits) -> np.ndarray:
    """Round ``x`` to the nearest multiple of ``2^-bits`` (ties to even), exactly scaled.

    ``bits`` is an int or an integer array broadcasting against ``x``.
    """
    if isinstance(bits, (int, np.integer)):
        s = 2.0 ** int(bits)
        return np.rint(x * s) / s
    s = pow2(bits)
    return np.rint(x * s) / s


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
    y = np.minimum(np.maximum(np.asarray(x, dtype=DT), -clamp), 0.0) * (1.0 / 256.0)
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


def as_float64(x) -> np.ndarray:
    """Return ``x`` (an array, or a torch tensor) as a float64 numpy array."""
    if hasattr(x, "detach"):  # a torch tensor, without importing torch here
        return x.detach().cpu().numpy().astype(DT)
    return np.asarray(x, dtype=DT)


class ExactLinear:
    """``y = x W^T + b`` with every partial sum exact (see the module doc)."""

    def __init__(self, weight, bias, cfg: Dict, terms: Optional[int] = None):
        w = as_float64(weight)
        self.budget = int(cfg["budget_bits"])
        self.terms = int(cfg.get("input_terms", 1) if terms is None else terms)
        if self.terms not in (1, 2):
            raise ValueError("input_terms must be 1 or 2")
        wmax = float(np.abs(w).max()) if w.size else 0.0
        self.qw = int(cfg["weight_bits"]) - exponent(wmax)
        wq = quantize(w, self.qw)
        self.weight_t = np.ascontiguousarray(wq.T)
        self._weight_t = None  # its torch view, made on the first batch product
        self.out_features = w.shape[0]
        self.bias = None if bias is None else as_float64(bias)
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
        # batches, where numpy's OpenBLAS is several times slower here.  Torch
        # only when the process has it loaded already: a torch-free agent never
        # imports it, and gets the same bits from numpy.
        torch = sys.modules.get("torch")
        if torch is None or flat.shape[0] * k * self.out_features < _TORCH_MATMUL_FLOPS:
            y = flat @ self.weight_t
        else:
            if self._weight_t is None:
                self._weight_t = torch.from_numpy(self.weight_t)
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


def as_mask(mask) -> np.ndarray:
    """Return ``mask`` (an array, or a torch tensor) as a boolean numpy array."""
    if hasattr(mask, "detach"):
        return mask.detach().cpu().numpy().astype(bool)
    return np.asarray(mask, dtype=bool)


def max_pool(y: np.ndarray, pk: int, ceil_mode: bool) -> np.ndarray:
    """Max-pool NHWC ``y >= 0`` with kernel = stride = ``pk``, as ``MaxPool2d`` does.

    Ceil mode keeps a last, partial window (values are >= 0 after the ReLU, so
    padding with zeros changes no maximum); floor mode drops it.
    """
    n, hh, ww, c = y.shape
    if ceil_mode:
        ph, pw = -hh % pk, -ww % pk
        if ph or pw:
            padded = np.zeros((n, hh + ph, ww + pw, c), dtype=DT)
            padded[:, :hh, :ww] = y
            y = padded
    else:
        y = y[:, :hh - hh % pk, :ww - ww % pk]
    out = None
    for dr in range(pk):
        for dc in range(pk):
            part = y[:, dr::pk, dc::pk]
            out = part if out is None else np.maximum(out, part)
    return out

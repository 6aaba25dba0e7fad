"""Sums, means and discounted sums whose value no SIMD width changes.

numpy's ``sum``, ``mean`` and ``power`` pick their kernels by the CPU (AVX2, AVX-512, ...),
and a reduction's order, so its last bits, follows the vector width: a discounted return
computed on an AVX-512 machine can differ by one unit in the last place from the same
return computed on an AVX2 one. The floats that a stage ships and ``lander verify``
compares are reduced here instead: :func:`math.fsum` is correctly rounded (the exact sum,
rounded once, in any order), and the discount weights are built by repeated
multiplication, each product an IEEE operation that every kernel rounds alike.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def exact_sum(values: Any) -> float:
    """The sum of ``values`` rounded once (:func:`math.fsum`): the same on every CPU."""
    return math.fsum(np.asarray(values, dtype=np.float64).ravel().tolist())


def exact_mean(values: Any) -> float:
    """The mean of ``values`` (non-empty) as :func:`exact_sum` divided by their count."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        raise ValueError("the mean of no values")
    return math.fsum(v.tolist()) / v.size


def discount_weights(gamma: float, n: int) -> np.ndarray:
    """gamma^0, gamma^1, ..., gamma^(n-1) (dimensionless), each the previous times gamma
    (the same bits on every CPU, unlike ``gamma ** np.arange(n)``)."""
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}")
    w = np.empty(int(n), dtype=np.float64)
    g = 1.0
    for i in range(w.size):
        w[i] = g
        g *= gamma
    return w


def discounted_sum(values: Any, gamma: float) -> float:
    """sum_i gamma^i x_i over the 1-d ``values``, from the first (undiscounted), with
    :func:`discount_weights` and :func:`exact_sum`."""
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"values must be one-dimensional, got shape {x.shape}")
    return exact_sum(x * discount_weights(gamma, x.size))

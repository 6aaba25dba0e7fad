"""What a re-derivation on this machine can reproduce of a shipped record: the kernels.

torch, numpy and the BLAS pick their arithmetic kernels by the CPU (AVX2, AVX-512, ...),
and two machines of the same *kind* (the same kernels) give the same floats bit for bit;
machines of different kinds can differ in the last bits of a float that went through a
network or a reduction. ``lander verify`` compares exactly where the shipped record was
made on this machine's kind, and otherwise asks discrete fields to be identical and floats
to agree within :data:`ULP_BOUND` units in the last place, and says how many differ
(:func:`compare_columns`, :func:`judge`).

A record's kind is read from the hardware its provenance (or a seed's run segment) holds
(:func:`lander.artifacts.hardware`); a record older than that kernel record is of an
unknown kind, compared within the bound as well.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Floats re-derived on other kernels (or against a record of unknown kernels) must agree
#: within this many units in the last place of the larger of the two values, in the
#: shipped column's own precision (float32 or float64).
ULP_BOUND = 8

#: The environment that emulates an AVX2 machine's kernels on an AVX-512 one (numpy's and
#: torch's AVX-512 paths switched off, MKL held to AVX2, OpenBLAS to its Haswell core),
#: set before numpy and torch load (``lander verify --kernels avx2``).
EMULATE_AVX2 = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
    "OPENBLAS_CORETYPE": "Haswell",
}
#: Set in the process that runs under :data:`EMULATE_AVX2`, so that it says so.
EMULATED_MARK = "LANDER_EMULATED_KERNELS"


@dataclass(frozen=True)
class Kernels:
    """The kernels that decide a machine's last bits."""

    torch: str
    """torch's CPU capability ('AVX2', 'AVX512', ...)."""
    numpy: str
    """numpy's widest SIMD level in use: 'AVX512', 'AVX2' or 'baseline'."""
    blas: tuple[str, ...]
    """The BLAS cores loaded (OpenBLAS's architecture, e.g. 'Haswell')."""
    cpu: str = ""
    """The CPU model (not part of the kind: two models of one kind run the same kernels)."""

    def kind(self) -> tuple[str, str, tuple[str, ...]]:
        return (self.torch, self.numpy, self.blas)

    def label(self) -> str:
        blas = "/".join(self.blas) or "none"
        where = f"{self.cpu}: " if self.cpu else ""
        return f"{where}torch {self.torch}, numpy {self.numpy}, BLAS {blas}"


def _numpy_level(targets: list[str]) -> str:
    if any(t == "X86_V4" or t.startswith("AVX512") for t in targets):
        return "AVX512"
    if any(t in ("X86_V3", "AVX2") for t in targets):
        return "AVX2"
    return "baseline"


def kernels_of(hardware: dict[str, Any] | None) -> Kernels | None:
    """The kernels a hardware record names, or None for a record that predates the kernel
    record (no torch capability). A record without numpy's dispatch targets (written
    before they were recorded) has numpy's level read off its CPU flags, as numpy picks it
    when nothing switches a target off."""
    if not hardware or not hardware.get("torch_cpu_capability"):
        return None
    dispatch = hardware.get("numpy_dispatch")
    if dispatch is None:
        flags = set(hardware.get("cpu_flags") or ())
        dispatch = ["X86_V4"] if "avx512f" in flags else ["X86_V3"] if "avx2" in flags else []
    blas = sorted(
        {
            str(lib["architecture"])
            for lib in hardware.get("libraries") or ()
            if lib.get("internal_api") in ("openblas", "mkl", "blis") and lib.get("architecture")
        }
    )
    return Kernels(
        torch=str(hardware["torch_cpu_capability"]),
        numpy=_numpy_level(list(dispatch)),
        blas=tuple(blas),
        cpu=str(hardware.get("cpu") or ""),
    )


@functools.cache
def this_machine() -> Kernels:
    """The kernels of this process (an emulated run says so in its CPU label); they are
    fixed when numpy and torch load, so read once."""
    import os

    from lander import artifacts

    k = kernels_of(artifacts.hardware())
    if k is None:  # torch not importable: nothing of this project runs
        raise RuntimeError("torch reports no CPU capability")
    if os.environ.get(EMULATED_MARK):
        return Kernels(k.torch, k.numpy, k.blas, f"{k.cpu} (emulated {os.environ[EMULATED_MARK]})")
    return k


def segment_hardware(segments: list[dict[str, Any]], episode: int = 0) -> dict[str, Any] | None:
    """The hardware of the run segment (:func:`lander.learn.dqn.run_segment`) that made
    ``episode``; None when no segment with a hardware record covers it."""
    for seg in segments or ():
        if seg.get("from_episode", 0) <= episode < seg.get("to_episode", 0):
            return seg.get("hardware")
    return None


@dataclass
class Comparison:
    """Shipped against re-derived values, column by column."""

    values: int = 0
    """Values compared."""
    differ: int = 0
    """Float values not bitwise equal."""
    max_abs: float = 0.0
    """The largest absolute difference of those."""
    max_ulps: float = 0.0
    """The largest difference in units in the last place."""
    first_bad: str | None = None
    """The first record beyond what the comparison allows, described."""


def _ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    scale = np.maximum(np.abs(a), np.abs(b))
    return np.abs(a - b) / np.spacing(scale)


def compare_columns(
    shipped: dict[str, Any], derived: dict[str, Any], *, exact: bool, ulps: float = ULP_BOUND
) -> Comparison:
    """Compare each column of ``shipped`` with ``derived``'s (same length, record order).
    Discrete columns (integers, booleans, strings) must be identical; float columns must be
    bitwise equal (``exact``) or within ``ulps`` units in the last place of the shipped
    column's precision (NaN only where NaN). Counts every float that differs."""
    out = Comparison()
    for col, s in shipped.items():
        a, b = np.asarray(s), np.asarray(derived[col])
        if a.shape != b.shape:
            out.first_bad = out.first_bad or f"{col}: {a.shape} shipped, {b.shape} re-derived"
            continue
        out.values += a.size
        if a.dtype.kind != "f" or b.dtype.kind != "f":
            bad = np.flatnonzero(a.astype(str) != b.astype(str))
            if bad.size and out.first_bad is None:
                i = int(bad[0])
                out.first_bad = f"{col}, record {i}: {a.flat[i]!r} shipped, {b.flat[i]!r} again"
            continue
        dtype = a.dtype if a.dtype.itemsize <= b.dtype.itemsize else b.dtype
        x, y = a.astype(dtype).ravel(), b.astype(dtype).ravel()
        nan = np.isnan(x) | np.isnan(y)
        both_nan = np.isnan(x) & np.isnan(y)
        diff = ~both_nan & (nan | (x != y))
        out.differ += int(diff.sum())
        if not diff.any():
            continue
        with np.errstate(invalid="ignore", over="ignore"):
            u = np.where(nan, np.inf, _ulps(x, y))
            d = np.where(nan, np.inf, np.abs(x - y))
        out.max_abs = max(out.max_abs, float(d[diff].max()))
        out.max_ulps = max(out.max_ulps, float(u[diff].max()))
        bad = np.flatnonzero(diff if exact else diff & (u > ulps))
        if bad.size and out.first_bad is None:
            i = int(bad[0])
            out.first_bad = (
                f"{col}, record {i}: {x[i]!r} shipped, {y[i]!r} again ({float(u[i]):.3g} ulp)"
            )
    return out


def judge(label: str, cmp: Comparison, shipped: Kernels | None, here: Kernels) -> tuple[bool, str]:
    """The verdict of one check and its line: exact where ``shipped`` is ``here``'s kind,
    within the bound otherwise (the comparison must have been made accordingly:
    :func:`is_exact`)."""
    if cmp.first_bad is not None:
        where = "" if is_exact(shipped, here) else f" ({_kinds(shipped, here)})"
        return False, f"{label}: differs at {cmp.first_bad}{where}"
    if is_exact(shipped, here):
        return True, f"{label}: {cmp.values} values identical"
    if cmp.differ == 0:
        return True, f"{label}: {cmp.values} values identical ({_kinds(shipped, here)})"
    return True, (
        f"{label}: {cmp.differ} of {cmp.values} values differ, the largest by "
        f"{cmp.max_abs:.3g} ({cmp.max_ulps:.3g} ulp; bound {ULP_BOUND}), discrete fields "
        f"identical ({_kinds(shipped, here)})"
    )


def is_exact(shipped: Kernels | None, here: Kernels) -> bool:
    """Whether a record made on ``shipped`` kernels must be reproduced bit for bit here."""
    return shipped is not None and shipped.kind() == here.kind()


def _kinds(shipped: Kernels | None, here: Kernels) -> str:
    made = (
        "shipped on unknown kernels (its provenance predates the kernel record)"
        if shipped is None
        else f"shipped on {shipped.label()}"
    )
    return f"{made}; here {here.label()}"

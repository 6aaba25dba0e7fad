"""Micro-benchmark of the EQLM online update (equations 12-14) at the paper's problem size.

Run as ``python bench/bench_eqlm_algebra.py [--threads N] [--repeats R]``.

For k=80 samples per update, N~=300 hidden units and m=147 actions it times
:func:`lander.learn.eqlm.algebra.update` in float32 and float64 (both the general LU path and the
``assume_symmetric`` Cholesky path) next to the bare matrix products and factorisations that
the general path is made of, all measured in the same run, and prints the ratio of each row's
median to the sum of the bare parts' medians (for ``update`` rows: the overhead of validation,
condition estimation and Python glue; the ``[alt]`` row is the ``?getrs`` solve that
``update`` deliberately avoids, shown for comparison). It then chains 500 updates from the
same :func:`ridge_init` start in both precisions and prints how far the float32 weights drift
from the float64 ones.

Threads: with ``--threads 0`` the libraries' defaults apply, as in a user's own script. pip's
numpy and scipy wheels each bundle an OpenBLAS with its own thread pool; with both pools at
two threads, numpy's spinning gemm threads and scipy's LAPACK threads fought over the cores
and ``update`` took 8 ms against 1.3 ms for its bare parts (ratio 6). ``update`` therefore
runs scipy's LAPACK (the k x k LU and inverse) on one thread, restoring the setting after
(``lander.learn.eqlm.algebra.lapack_single_thread``): same results, ratio back near 1.

BLAS threads default to 1 because the replication targets a single-core onboard processor;
multi-threaded BLAS would also make the small k x k pieces noisy on a shared machine. The
thread variables must be set before numpy is imported, hence the argument parsing and
environment setup ahead of the imports. Timings are printed only; nothing is asserted.
"""

from __future__ import annotations

import argparse
import os


def _parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="BLAS/OpenMP threads (default 1; 0 = the libraries' defaults, as a user's script)",
    )
    parser.add_argument("--repeats", type=int, default=2000, help="timed calls per row")
    parser.add_argument("--chain", type=int, default=500, help="chained updates for drift")
    parser.add_argument("--seed", type=int, default=0)
    return parser.parse_args()


ARGS = _parse_args()
if ARGS.threads > 0:
    for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_var] = str(ARGS.threads)

import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402
from scipy.linalg import lapack  # noqa: E402

from lander.learn.eqlm.algebra import lapack_single_thread, ridge_init, update  # noqa: E402

K, N_HIDDEN, M = 80, 300, 147
GAMMA_REG = 1.0


def _time_interleaved(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, np.ndarray]:
    """Per-call times in microseconds, calling the functions round-robin.

    Round-robin sampling exposes every row to the same background load and to the cache state
    left by the other operations, so medians of different rows stay comparable on a shared
    machine (timing each row in its own block gave update/bare ratios anywhere from 1.3 to 1.8
    across runs here).
    """
    for _ in range(min(20, repeats)):  # warm caches, BLAS buffers and the allocator
        for fn in fns.values():
            fn()
    samples = {label: np.empty(repeats) for label in fns}
    for i in range(repeats):
        for label, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            samples[label][i] = time.perf_counter() - t0
    return {label: t * 1e6 for label, t in samples.items()}


def _batch(rng: np.random.Generator, k: int = K) -> tuple[np.ndarray, np.ndarray]:
    # tanh rows stand in for bounded hidden-layer activations; targets are O(1) Q-values.
    return np.tanh(rng.standard_normal((k, N_HIDDEN))), rng.standard_normal((k, M))


def _one_thread(fn: Callable[..., object], *args: object, **kw: object) -> object:
    with lapack_single_thread():
        return fn(*args, **kw)


def _bench_dtype(dtype: type[np.floating], repeats: int, seed: int) -> list[tuple[str, ...]]:
    rng = np.random.default_rng(seed)
    H0, T0 = _batch(rng, 4 * K)
    A, beta = (x.astype(dtype) for x in ridge_init(H0, T0, GAMMA_REG))
    H, T = (x.astype(dtype) for x in _batch(rng))
    getrf, getri, getrs = lapack.get_lapack_funcs(("getrf", "getri", "getrs"), (A,))

    # Operands of the bare pieces, precomputed so each row times one operation only.
    HA = H @ A
    AHt = A @ H.T
    S = HA @ H.T + np.eye(K, dtype=dtype)
    lu, piv, _ = getrf(S.T)
    s_inv_t, _ = getri(lu, piv, lwork=64 * K)
    G = AHt @ s_inv_t.T
    resid = T - H @ beta

    pieces: dict[str, Callable[[], object]] = {
        "H @ A": lambda: H @ A,
        "A @ H^T": lambda: A @ H.T,
        "(HA) @ H^T": lambda: HA @ H.T,
        # the k x k LAPACK pieces at their best setting, one thread (see the module docstring)
        "LU factor S": lambda: _one_thread(getrf, S.T),
        "S^-1 from LU": lambda: _one_thread(getri, lu, piv, lwork=64 * K),
        "G = (AH^T) S^-1": lambda: AHt @ s_inv_t.T,
        "H @ beta": lambda: H @ beta,
        "G @ (T-Hb)": lambda: G @ resid,
        "G @ (HA)": lambda: G @ HA,
    }
    # Not part of update: the getrs alternative to the two rows above, for comparison.
    alternatives: dict[str, Callable[[], object]] = {
        "[alt] getrs, N~ rhs": lambda: _one_thread(getrs, lu, piv, AHt.T),
    }
    full: dict[str, Callable[[], object]] = {
        "update": lambda: update(A, beta, H, T),
        "update(assume_symmetric)": lambda: update(A, beta, H, T, assume_symmetric=True),
    }
    times = _time_interleaved({**pieces, **alternatives, **full}, repeats)

    name = np.dtype(dtype).name
    bare_median = sum(float(np.median(times[label])) for label in pieces)
    rows: list[tuple[str, ...]] = [(name, label, *_stats(times[label]), "") for label in pieces]
    rows.append((name, "sum of bare parts", f"{bare_median:.1f}", "", "", "1.00"))
    for label in (*alternatives, *full):
        t = times[label]
        rows.append((name, label, *_stats(t), f"{np.median(t) / bare_median:.2f}"))
    RATIOS[name] = float(np.median(times["update"])) / bare_median
    return rows


#: update / bare-parts ratio of the general path per dtype, printed as the summary line
RATIOS: dict[str, float] = {}


def _stats(t: np.ndarray) -> tuple[str, str, str]:
    return f"{np.median(t):.1f}", f"{np.percentile(t, 99):.1f}", f"{t.max():.1f}"


def _drift(n_updates: int, seed: int) -> list[tuple[str, str, str]]:
    out = []
    for assume_symmetric in (False, True):
        rng = np.random.default_rng(seed + 1)
        H0, T0 = _batch(rng, 4 * K)
        A64, b64 = ridge_init(H0, T0, GAMMA_REG)
        A32, b32 = A64.astype(np.float32), b64.astype(np.float32)
        for _ in range(n_updates):
            H, T = _batch(rng)
            A64, b64 = update(A64, b64, H, T, assume_symmetric=assume_symmetric)
            A32, b32 = update(
                A32,
                b32,
                H.astype(np.float32),
                T.astype(np.float32),
                assume_symmetric=assume_symmetric,
            )
        diff = float(np.abs(b32.astype(np.float64) - b64).max())
        scale = float(np.abs(b64).max())
        path = "assume_symmetric" if assume_symmetric else "general (LU)"
        out.append((path, f"{diff:.3e}", f"{diff / scale:.3e}"))
    return out


def _print_table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> None:
    widths = [max(len(r[i]) for r in (header, *rows)) for i in range(len(header))]

    def fmt(row: tuple[str, ...]) -> str:
        # Text columns left-aligned, numeric columns right-aligned.
        return "  ".join(
            cell.ljust(w) if i < 2 else cell.rjust(w)
            for i, (cell, w) in enumerate(zip(row, widths, strict=True))
        )

    print(fmt(header))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print(fmt(r))


def main() -> None:
    print(
        f"EQLM update benchmark: k={K}, N~={N_HIDDEN}, m={M}, threads={ARGS.threads}, "
        f"repeats={ARGS.repeats}, numpy {np.__version__}"
    )
    rows: list[tuple[str, ...]] = []
    for dtype in (np.float32, np.float64):
        rows.extend(_bench_dtype(dtype, ARGS.repeats, ARGS.seed))
    print("\ntimes in microseconds; ratio = median / median sum of bare parts (same dtype)")
    _print_table(("dtype", "operation", "median", "p99", "max", "ratio"), rows)
    print(f"\nfloat32 vs float64 beta after {ARGS.chain} chained updates from the same ridge_init")
    _print_table(("path", "max|b32-b64|", "relative to max|b64|"), _drift(ARGS.chain, ARGS.seed))
    threads = "library default" if ARGS.threads == 0 else str(ARGS.threads)
    print(
        f"\nRATIO eqlm update / bare parts (float64, threads {threads}): {RATIOS['float64']:.2f}"
        " (target <= 1.3)"
    )


if __name__ == "__main__":
    main()

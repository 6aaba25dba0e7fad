"""Linear algebra of the Extreme Q-Learning Machine (EQLM) output-layer updates.

This module implements, in plain numpy/scipy, the closed-form pieces of section 2.3-2.4 of
Wilson & Riccardi, "Enabling Intelligent Onboard Guidance, Navigation, and Control Using
Near-Term Flight Hardware":

* :func:`q_targets` -- the target action-values of equation 1 arranged as the target matrix of
  equations 5 / 11;
* :func:`ridge_init` -- the regularised least-squares start of equations 7-8;
* :func:`pretrained_init` -- the start from pretrained output weights of equation 9;
* :func:`update` -- the recursive update of equations 12-14 in an algebraically equal, cheaper
  form; :func:`update_reference` is the literal transcription, kept for tests.

Notation follows the paper: ``H`` is the ``(k, N~)`` matrix of final-hidden-layer outputs
(equations 4 / 10, one row per sample), ``T`` the ``(k, m)`` target matrix (equations 5 / 11),
``beta`` the ``(N~, m)`` output weights and ``A`` the ``(N~, N~)`` matrix written
:math:`A^\\dagger` in the paper. All quantities are dimensionless (network activations and
Q-values in reward units).

Dtype policy: the working dtype is the numpy result type of the array arguments, so float64 by
default and float32 only when every array argument is float32 (or narrower); integer inputs are
promoted to float64. Outputs always carry the working dtype.

Every public function checks its inputs and outputs for non-finite entries and raises
:class:`EQLMNumericalError` naming the offending quantity; shape mismatches raise
:class:`ValueError` quoting the shapes; a badly conditioned linear system triggers an
:class:`IllConditionedWarning`.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

__all__ = [
    "EQLMNumericalError",
    "IllConditionedWarning",
    "eq9_factors",
    "lowrank_closed_form",
    "pretrained_init",
    "q_targets",
    "ridge_init",
    "update",
    "update_reference",
]

FloatArray = NDArray[np.floating]

DEFAULT_COND_WARN = 1e12


class EQLMNumericalError(ValueError):
    """Raised when an EQLM quantity is non-finite or a required factorisation fails."""


class IllConditionedWarning(RuntimeWarning):
    """Issued when a matrix that EQLM inverts has a condition number above ``cond_warn``."""


class _Kernels(NamedTuple):
    getrf: object
    getri: object
    gecon: object
    potrf: object
    potrs: object
    potri: object
    pocon: object
    trtri: object


# Resolved once per dtype: scipy's generic get_lapack_funcs costs a few microseconds per call,
# which is noticeable against an update that takes about a millisecond.
_KERNELS: dict[np.dtype, _Kernels] = {
    np.dtype(np.float32): _Kernels(
        lapack.sgetrf,
        lapack.sgetri,
        lapack.sgecon,
        lapack.spotrf,
        lapack.spotrs,
        lapack.spotri,
        lapack.spocon,
        lapack.strtri,
    ),
    np.dtype(np.float64): _Kernels(
        lapack.dgetrf,
        lapack.dgetri,
        lapack.dgecon,
        lapack.dpotrf,
        lapack.dpotrs,
        lapack.dpotri,
        lapack.dpocon,
        lapack.dtrtri,
    ),
}


# --------------------------------------------------------------------------------------------
# threads
# --------------------------------------------------------------------------------------------

_SCIPY_BLAS: list[object] | None = None


def _scipy_blas_controllers() -> list[object]:
    """threadpoolctl controllers of the OpenBLAS that scipy's LAPACK wrappers call, when it
    is a different library from numpy's (pip wheels bundle one each); found once."""
    global _SCIPY_BLAS
    if _SCIPY_BLAS is None:
        try:
            from threadpoolctl import ThreadpoolController

            libs = ThreadpoolController().select(user_api="blas").lib_controllers
            numpy_files = {lib.filepath for lib in libs if "numpy" in lib.filepath}
            _SCIPY_BLAS = [
                lib for lib in libs if "scipy" in lib.filepath and lib.filepath not in numpy_files
            ]
        except Exception:  # no threadpoolctl, or an unknown BLAS: nothing to limit
            _SCIPY_BLAS = []
    return _SCIPY_BLAS


class lapack_single_thread:
    """Run scipy's LAPACK on one thread inside the block, then restore its setting.

    Why: numpy and scipy wheels each bundle an OpenBLAS with its own thread pool. With
    default threads, numpy's gemm threads are still spinning when scipy's getrf/getri of the
    small k x k matrix start theirs, and the two pools fight over the cores: the update took
    8 ms idle (17 ms loaded) against 1.1-1.5 ms with either pool on one thread (measured on
    the 2-core machine; bench/bench_eqlm_algebra.py). An 80 x 80 factorisation gains nothing
    from threads, and the stages already run it on one thread, so the results are the same.
    Setting the thread count is a function call of about a microsecond.
    """

    __slots__ = ("saved",)

    def __enter__(self) -> None:
        self.saved = []
        for lib in _scipy_blas_controllers():
            n = lib.get_num_threads()
            if n != 1:
                lib.set_num_threads(1)
                self.saved.append((lib, n))

    def __exit__(self, *exc: object) -> None:
        for lib, n in self.saved:
            lib.set_num_threads(n)


# --------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------


def _working_dtype(*arrays: np.ndarray) -> np.dtype:
    dtype = np.result_type(*arrays)
    if dtype.kind in "biu":
        return np.dtype(np.float64)
    if dtype.kind == "f":
        # LAPACK only offers single and double precision; half precision is widened to single.
        if dtype.itemsize <= 4:
            return np.dtype(np.float32)
        if dtype.itemsize == 8:
            return np.dtype(np.float64)
    raise TypeError(f"unsupported dtype {dtype}; EQLM algebra needs real float32 or float64")


def _as_matrix(name: str, value: ArrayLike, dtype: np.dtype) -> FloatArray:
    arr = np.asarray(value, dtype=dtype)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be 2-D, got shape {arr.shape}")
    return arr


def _count_nonfinite(arr: np.ndarray) -> int:
    return int(arr.size - np.count_nonzero(np.isfinite(arr)))


def _check_input(name: str, arr: np.ndarray) -> None:
    if not np.isfinite(arr).all():
        raise EQLMNumericalError(f"non-finite values in {name} ({_count_nonfinite(arr)} entries)")


def _check_output(func: str, name: str, arr: np.ndarray) -> None:
    if not np.isfinite(arr).all():
        raise EQLMNumericalError(
            f"{func} produced non-finite {name} ({_count_nonfinite(arr)} entries)"
        )


def _check_cond_warn(cond_warn: float | None) -> None:
    if cond_warn is not None and not (cond_warn > 0):
        raise ValueError(f"cond_warn must be positive or None, got {cond_warn!r}")


def _warn_if_ill_conditioned(
    what: str, rcond: float, cond_warn: float | None, stacklevel: int = 3
) -> None:
    if cond_warn is None:
        return
    cond = np.inf if rcond <= 0 else 1.0 / rcond
    if cond > cond_warn:
        warnings.warn(
            f"{what} is ill-conditioned (condition number estimate {cond:.3e} > "
            f"cond_warn={cond_warn:.3e}); EQLM results may be inaccurate",
            IllConditionedWarning,
            stacklevel=stacklevel,
        )


def _check_update_shapes(A: np.ndarray, beta: np.ndarray, H: np.ndarray, T: np.ndarray) -> None:
    n_hidden = A.shape[0]
    if A.shape != (n_hidden, n_hidden):
        raise ValueError(f"A must be square (N~, N~), got shape {A.shape}")
    if beta.shape[0] != n_hidden:
        raise ValueError(
            f"beta must have N~={n_hidden} rows to match A {A.shape}, got shape {beta.shape}"
        )
    if H.shape[1] != n_hidden:
        raise ValueError(
            f"H must have N~={n_hidden} columns to match A {A.shape}, got shape {H.shape}"
        )
    if T.shape != (H.shape[0], beta.shape[1]):
        raise ValueError(
            f"T must have shape (k, m) = {(H.shape[0], beta.shape[1])} to match "
            f"H {H.shape} and beta {beta.shape}, got shape {T.shape}"
        )
    if H.shape[0] < 1:
        raise ValueError(f"H must contain at least one sample row, got shape {H.shape}")


def _prepare_update(
    A: ArrayLike, beta: ArrayLike, H: ArrayLike, T: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    raw = [np.asarray(x) for x in (A, beta, H, T)]
    dtype = _working_dtype(*raw)
    A_, beta_, H_, T_ = (
        _as_matrix(name, x, dtype) for name, x in zip(("A", "beta", "H", "T"), raw, strict=True)
    )
    _check_update_shapes(A_, beta_, H_, T_)
    for name, arr in (("A", A_), ("beta", beta_), ("H", H_), ("T", T_)):
        _check_input(name, arr)
    return A_, beta_, H_, T_


# --------------------------------------------------------------------------------------------
# targets (equations 1, 5, 11)
# --------------------------------------------------------------------------------------------


def q_targets(
    q_current: ArrayLike,
    actions: ArrayLike,
    rewards: ArrayLike,
    q_next_max: ArrayLike,
    terminals: ArrayLike,
    gamma: float,
) -> FloatArray:
    """Build the EQLM target matrix ``T`` (equations 5 / 11) from one-step targets (equation 1).

    The EQLM least-squares fit regresses *all* ``m`` outputs of the network, but equation 1 only
    defines a target for the action actually taken. As in the authors' EQLM code, every other
    entry of a row is set to the network's current Q-value, so those entries contribute zero
    residual and the fit only moves the taken action's value::

        T[j, :]          = q_current[j, :]
        T[j, actions[j]] = rewards[j] + gamma * q_next_max[j] * (1 - terminals[j])

    Args:
        q_current: ``(k, m)`` current Q-values :math:`Q_\\theta(s_j, \\cdot)` of the sampled
            states, in reward units.
        actions: ``(k,)`` integer indices in ``[0, m)`` of the actions taken.
        rewards: ``(k,)`` rewards :math:`r_j`.
        q_next_max: ``(k,)`` :math:`\\max_a Q_{\\theta^T}(s_{j+1}, a)` from the target network.
        terminals: ``(k,)`` flags (bool, or numbers equal to 0/1) marking transitions whose
            next state :math:`s_{j+1}` is terminal; their target is the reward alone.
        gamma: discount factor :math:`\\gamma` in ``[0, 1]``.

    Returns:
        ``(k, m)`` target matrix, a new array with the dtype of ``q_current`` (float64 if
        ``q_current`` is not floating). The dtype follows ``q_current`` rather than the result
        type of all inputs so that float64 rewards from the environment do not silently widen a
        float32 EQLM state.

    Raises:
        ValueError: on shape mismatch, non-integer or out-of-range actions, terminal flags other
            than 0/1, or ``gamma`` outside ``[0, 1]``.
        EQLMNumericalError: if ``q_current``, ``rewards`` or ``q_next_max`` contain non-finite
            values.
    """
    q_raw = np.asarray(q_current)
    dtype = _working_dtype(q_raw) if q_raw.dtype.kind == "f" else np.dtype(np.float64)
    q = _as_matrix("q_current", q_raw, dtype)
    k, m = q.shape

    acts = np.asarray(actions)
    if acts.dtype.kind not in "iu":
        raise ValueError(f"actions must have an integer dtype, got {acts.dtype}")
    r = np.asarray(rewards, dtype=dtype)
    qn = np.asarray(q_next_max, dtype=dtype)
    done = np.asarray(terminals)
    for name, arr in (("actions", acts), ("rewards", r), ("q_next_max", qn), ("terminals", done)):
        if arr.shape != (k,):
            raise ValueError(
                f"{name} must have shape (k,) = ({k},) to match q_current {q.shape}, "
                f"got shape {arr.shape}"
            )
    if k and (acts.min() < 0 or acts.max() >= m):
        raise ValueError(
            f"actions must lie in [0, {m}) for m={m} actions, got range "
            f"[{acts.min()}, {acts.max()}]"
        )
    if done.dtype != np.bool_:
        if done.dtype.kind not in "biuf" or not np.isin(done, (0, 1)).all():
            raise ValueError("terminals must be booleans or numbers equal to 0 or 1")
        done = done.astype(np.bool_)
    gamma = float(gamma)
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma}")
    for name, arr in (("q_current", q), ("rewards", r), ("q_next_max", qn)):
        _check_input(name, arr)

    # np.where rather than r + gamma*qn*(1-done): keeps a terminal target exactly equal to r
    # even when the bootstrap value is huge.
    target = np.where(done, r, r + dtype.type(gamma) * qn)
    out = q.copy()
    out[np.arange(k), acts] = target
    _check_output("q_targets", "T", out)
    return out


# --------------------------------------------------------------------------------------------
# initialisation (equations 7-9)
# --------------------------------------------------------------------------------------------


def ridge_init(
    H: ArrayLike,
    T: ArrayLike,
    gamma_reg: float,
    *,
    cond_warn: float | None = DEFAULT_COND_WARN,
) -> tuple[FloatArray, FloatArray]:
    """Initialise ``A`` and ``beta`` by regularised least squares (equations 7-8).

    .. math::
        A_{t=0}^\\dagger = [I/\\tilde\\gamma + H^T H]^\\dagger, \\qquad
        \\beta_{t=0} = A_{t=0}^\\dagger H^T T

    For ``gamma_reg > 0`` the bracketed matrix ``M = I/gamma_reg + H^T H`` is symmetric
    positive definite, so its Moore-Penrose pseudo-inverse is its ordinary inverse. It is
    computed from a Cholesky factorisation (``?potrf`` / ``?potri``) instead of the SVD-based
    ``pinv``: much cheaper, exactly symmetric by construction, and a
    failed factorisation flags numerical loss of definiteness. ``beta`` is obtained by a
    Cholesky solve with ``H^T T`` (mathematically equal to ``A @ H.T @ T``, but without
    multiplying the rounding error of the explicit inverse).

    Args:
        H: ``(k0, N~)`` hidden-layer outputs of the initial batch (equation 4).
        T: ``(k0, m)`` targets of the initial batch (equation 5).
        gamma_reg: regularisation parameter :math:`\\tilde\\gamma > 0`; larger values mean
            weaker regularisation.
        cond_warn: warn with :class:`IllConditionedWarning` when the estimated 1-norm condition
            number of ``M`` exceeds this; ``None`` skips the estimate.

    Returns:
        ``(A, beta)``: ``A`` is ``(N~, N~)`` symmetric positive definite, ``beta`` is
        ``(N~, m)``; both in the working dtype.

    Raises:
        ValueError: on shape mismatch or a non-positive / non-finite ``gamma_reg``.
        EQLMNumericalError: on non-finite ``H`` / ``T`` / outputs, or if ``M`` is numerically
            not positive definite (e.g. huge ``gamma_reg`` with ``k0 < N~``).
    """
    raw_h, raw_t = np.asarray(H), np.asarray(T)
    dtype = _working_dtype(raw_h, raw_t)
    H_ = _as_matrix("H", raw_h, dtype)
    T_ = _as_matrix("T", raw_t, dtype)
    if H_.shape[0] != T_.shape[0]:
        raise ValueError(
            f"H {H_.shape} and T {T_.shape} must have the same number of rows (samples)"
        )
    gamma_reg = float(gamma_reg)
    if not (np.isfinite(gamma_reg) and gamma_reg > 0):
        raise ValueError(f"gamma_reg must be positive and finite, got {gamma_reg}")
    _check_cond_warn(cond_warn)
    _check_input("H", H_)
    _check_input("T", T_)
    kern = _KERNELS[dtype]
    n_hidden = H_.shape[1]

    # H.T @ H hits BLAS syrk, so M is exactly symmetric and its C buffer is also a valid
    # Fortran buffer of M, letting LAPACK work in place on M.T without a copy.
    M = H_.T @ H_
    M.reshape(-1)[:: n_hidden + 1] += dtype.type(1.0 / gamma_reg)
    _check_output("ridge_init", "I/gamma_reg + H^T H", M)
    anorm = float(np.abs(M).sum(axis=0).max()) if cond_warn is not None else 0.0

    chol, info = kern.potrf(M.T, lower=0, overwrite_a=1)
    if info != 0:
        raise EQLMNumericalError(
            f"I/gamma_reg + H^T H is not numerically positive definite (potrf info={info}); "
            f"reduce gamma_reg={gamma_reg} or use float64"
        )
    if cond_warn is not None:
        rcond, _ = kern.pocon(chol, anorm, uplo="U")
        _warn_if_ill_conditioned("I/gamma_reg + H^T H", float(rcond), cond_warn)

    beta, info = kern.potrs(chol, H_.T @ T_, lower=0, overwrite_b=1)
    if info != 0:
        raise EQLMNumericalError(f"Cholesky solve for beta failed (potrs info={info})")
    inv_upper, info = kern.potri(chol, lower=0, overwrite_c=1)
    if info != 0:
        raise EQLMNumericalError(f"Cholesky inverse for A failed (potri info={info})")
    # potri fills one triangle only; mirror it so A is exactly symmetric.
    A = np.triu(inv_upper)
    A += np.triu(inv_upper, 1).T
    beta = np.ascontiguousarray(beta)
    _check_output("ridge_init", "A", A)
    _check_output("ridge_init", "beta", beta)
    return A, beta


def pretrained_init(
    beta0: ArrayLike,
    H: ArrayLike,
    T: ArrayLike,
    *,
    rtol: float | None = None,
    cond_warn: float | None = DEFAULT_COND_WARN,
) -> FloatArray:
    """Initialise ``A`` from pretrained output weights (equation 9).

    .. math:: A_{t=0}^\\dagger = \\beta_{t=0} [H^T T]^\\dagger

    ``H^T T`` is ``(N~, m)``, its Moore-Penrose pseudo-inverse ``(m, N~)`` and the product
    ``(N~, N~)``. When ``H^T T`` has full column rank (``m <= N~`` and no degenerate targets)
    ``(H^T T)^+ (H^T T) = I_m``, so this ``A`` reproduces the pretrained weights through
    equation 8: ``A H^T T = beta0``. Unlike the ridge start of equations 7-8 this ``A`` is
    **not symmetric** in general and has rank at most ``m``, so :func:`update` must be used
    with its default ``assume_symmetric=False``.

    The pseudo-inverse is formed from a thin SVD, discarding singular values below
    ``rtol * s_max`` (default ``max(N~, m) * eps`` of the working dtype, the usual numerical
    rank cut-off).

    Args:
        beta0: ``(N~, m)`` pretrained output weights.
        H: ``(n, N~)`` hidden-layer outputs of a large batch of experiences (equation 4).
        T: ``(n, m)`` targets for the same batch (equation 5).
        rtol: relative singular-value cut-off of the pseudo-inverse; ``None`` for the default.
        cond_warn: warn with :class:`IllConditionedWarning` when ``H^T T`` is rank deficient at
            the cut-off or its 2-norm condition number exceeds this; ``None`` disables.

    Returns:
        ``(N~, N~)`` matrix ``A`` in the working dtype.

    Raises:
        ValueError: on shape mismatch.
        EQLMNumericalError: on non-finite inputs or output.
    """
    raw = [np.asarray(x) for x in (beta0, H, T)]
    dtype = _working_dtype(*raw)
    b0, H_, T_ = (
        _as_matrix(name, x, dtype) for name, x in zip(("beta0", "H", "T"), raw, strict=True)
    )
    if H_.shape[0] != T_.shape[0]:
        raise ValueError(
            f"H {H_.shape} and T {T_.shape} must have the same number of rows (samples)"
        )
    if b0.shape != (H_.shape[1], T_.shape[1]):
        raise ValueError(
            f"beta0 must have shape (N~, m) = {(H_.shape[1], T_.shape[1])} to match "
            f"H {H_.shape} and T {T_.shape}, got shape {b0.shape}"
        )
    _check_cond_warn(cond_warn)
    for name, arr in (("beta0", b0), ("H", H_), ("T", T_)):
        _check_input(name, arr)

    HtT = H_.T @ T_
    _check_output("pretrained_init", "H^T T", HtT)
    u, s, vt = np.linalg.svd(HtT, full_matrices=False)
    if rtol is None:
        rtol = max(HtT.shape) * float(np.finfo(dtype).eps)
    s_max = float(s[0]) if s.size else 0.0
    keep = s > rtol * s_max
    rank = int(np.count_nonzero(keep))
    if cond_warn is not None and s.size:
        rcond = float(s[-1]) / s_max if s_max > 0 else 0.0
        if rank < s.size:
            warnings.warn(
                f"H^T T {HtT.shape} has numerical rank {rank} < {s.size}; equation 9 will not "
                "reproduce beta0 exactly",
                IllConditionedWarning,
                stacklevel=2,
            )
        else:
            _warn_if_ill_conditioned("H^T T", rcond, cond_warn, stacklevel=3)

    # beta0 @ pinv(HtT) = (beta0 @ V_r / s_r) @ U_r^T: contracting with beta0 first keeps every
    # intermediate at (N~, r) instead of building the (m, N~) pseudo-inverse.
    left = b0 @ vt[keep].T
    left /= s[keep]
    A = left @ u[:, keep].T
    _check_output("pretrained_init", "A", A)
    return A


def eq9_factors(
    beta0: ArrayLike, H: ArrayLike, T: ArrayLike, rtol: float
) -> tuple[FloatArray, FloatArray]:
    """Factors ``(L, R)`` of equation 9's matrix, ``A = L R^T``.

    With the thin SVD ``H^T T = U S V^T`` truncated at ``rtol`` (the singular values kept
    by :func:`pretrained_init`), ``L = beta0 V_r S_r^{-1}`` and ``R = U_r``, both
    ``(N~, r)``. The updates of equations 12-14 keep ``A_t = L (I_r + R^T C_t L)^{-1} R^T``
    (:func:`lowrank_closed_form`), so ``A`` never gains rank and every change of ``beta``
    lies in the column space of ``L``, inside that of ``beta0``.
    """
    b0 = np.asarray(beta0, dtype=np.float64)
    HtT = np.asarray(H, dtype=np.float64).T @ np.asarray(T, dtype=np.float64)
    u, s, vt = np.linalg.svd(HtT, full_matrices=False)
    keep = s > rtol * s[0]
    return (b0 @ vt[keep].T) / s[keep], u[:, keep]


def lowrank_closed_form(L: ArrayLike, R: ArrayLike, C: ArrayLike) -> FloatArray:
    """``A_t = L (I_r + R^T C L)^{-1} R^T``: equation 9's matrix after updates whose
    minibatches sum to ``C = sum_i H_i^T H_i`` (``N~ x N~``).

    Derivation: let ``A = L M^{-1} R^T`` with ``M = I + R^T C L``, and a new minibatch
    ``H``. With ``P = H L`` and ``Q = H R``, ``A H^T = L M^{-1} Q^T``, ``H A = P M^{-1} R^T``
    and ``H A H^T = P M^{-1} Q^T``, so equation 14's ``A - A H^T (H A H^T + I)^{-1} H A`` is
    ``L [M^{-1} - M^{-1} Q^T (I + P M^{-1} Q^T)^{-1} P M^{-1}] R^T``, which by the
    Woodbury identity is ``L (M + Q^T P)^{-1} R^T`` with ``M + Q^T P = I + R^T (C + H^T H)
    L``. For a symmetric positive semi-definite ``A`` the bracket only grows; here
    ``R^T C L`` is not symmetric, so the bracket can approach a singular matrix and ``A``
    can grow.
    """
    L_, R_, C_ = (np.asarray(x, dtype=np.float64) for x in (L, R, C))
    M = np.eye(L_.shape[1]) + R_.T @ C_ @ L_
    return L_ @ np.linalg.solve(M, R_.T)


# --------------------------------------------------------------------------------------------
# online update (equations 12-14)
# --------------------------------------------------------------------------------------------


def update(
    A: ArrayLike,
    beta: ArrayLike,
    H: ArrayLike,
    T: ArrayLike,
    *,
    assume_symmetric: bool = False,
    cond_warn: float | None = DEFAULT_COND_WARN,
) -> tuple[FloatArray, FloatArray]:
    """One online EQLM update (equations 12-14) in a fast, algebraically equal form.

    The paper writes, with ``H = H_IC`` ``(k, N~)`` and ``T = T_IC`` ``(k, m)``:

    .. math::
        K = I - A H^T (H A H^T + I_k)^\\dagger H                       \\quad (12)

        \\beta' = K \\beta + K A H^T T                                  \\quad (13)

        A' = K A                                                       \\quad (14)

    Let ``S = H A H^T + I_k`` (``k x k``). Whenever ``S`` is invertible its pseudo-inverse is
    its inverse, and with the gain ``G = A H^T S^{-1}`` (``N~ x k``) equation 12 is
    ``K = I - G H``. Then

    * ``K A H^T = A H^T - G H A H^T = A H^T - G (S - I_k) = A H^T - A H^T + G = G``, so
      equation 13 becomes ``beta' = beta - G H beta + G T = beta + G (T - H beta)``;
    * equation 14 becomes ``A' = A - G (H A)``.

    ``K`` (``N~ x N~``) is never formed and nothing of size ``N~ x N~`` is inverted: ``H A``
    is computed once and reused for both ``S`` and ``A'``, and ``G = (A H^T) S^{-1}`` comes
    from one LU factorisation with partial pivoting of the small ``k x k`` matrix ``S``. For an
    SPD ``A`` this is the classic recursive-least-squares / Woodbury step
    ``A' = (A^{-1} + H^T H)^{-1}``.

    Solve strategy: ``S^{-1}`` is built from the LU factors (``?getri``) and applied with one
    gemm, instead of ``?getrs`` with ``N~`` right-hand sides. Both are LU-based (no SVD / pinv);
    the explicit ``k x k`` inverse was chosen because OpenBLAS's triangular solves run several
    times below gemm speed at this size: for k=80, N~=300 on one thread the gain step took
    about 120 us this way versus 330 us with ``?getrs`` (float64), about 12% of the whole
    update. The price is a forward error of order ``cond(S) * eps`` rather than a backward
    stable solve, which is why ``cond(S)`` is estimated and reported (see ``cond_warn``).

    ``S`` is not symmetric when ``A`` is not (e.g. ``A`` from :func:`pretrained_init`), so the
    default path makes no symmetry assumption. With ``assume_symmetric=True`` the caller
    promises ``A`` is symmetric positive semi-definite (e.g. from :func:`ridge_init`); then
    ``A H^T = (H A)^T`` saves one ``N~ x N~ x k`` product, ``S = U^T U`` is factored by
    Cholesky, and with ``W = U^{-T} H A`` the updates become ``A' = A - W^T W`` and
    ``beta' = beta + W^T U^{-T} (T - H beta)``. ``W^T W`` is evaluated as a symmetric rank-k
    product (BLAS syrk), so an exactly symmetric ``A`` stays exactly symmetric.

    Temporary-buffer note: a caller-supplied workspace was benchmarked for the target size
    (k=80, N~=300, m=147) and gave no measurable gain once each big result is computed into
    the buffer of its own matrix product (``C = G @ HA; C = A - C`` in place), which is what is
    done here; so no workspace argument is offered.

    Args:
        A: ``(N~, N~)`` current matrix :math:`A_t^\\dagger`.
        beta: ``(N~, m)`` current output weights :math:`\\beta_t`.
        H: ``(k, N~)`` hidden-layer outputs of the update batch (equation 10).
        T: ``(k, m)`` targets of the update batch (equation 11), e.g. from :func:`q_targets`.
        assume_symmetric: use the Cholesky path; only valid for symmetric PSD ``A``.
        cond_warn: warn with :class:`IllConditionedWarning` when the LAPACK 1-norm condition
            estimate of ``S`` (``?gecon`` / ``?pocon``, O(k^2) after the factorisation)
            exceeds this; ``None`` skips the estimate. The 1e12 default suits float64; for
            float32 a threshold near 1e6 is more telling.

    Returns:
        ``(A_new, beta_new)`` with the shapes of ``A`` and ``beta``, new arrays in the working
        dtype; the inputs are not modified.

    Raises:
        ValueError: on shape mismatch.
        EQLMNumericalError: on non-finite inputs or outputs, an exactly singular ``S``, or (with
            ``assume_symmetric``) an ``S`` that is not positive definite.
    """
    with lapack_single_thread():
        return _update_impl(A, beta, H, T, assume_symmetric, cond_warn)


def _update_impl(
    A: ArrayLike,
    beta: ArrayLike,
    H: ArrayLike,
    T: ArrayLike,
    assume_symmetric: bool,
    cond_warn: float | None,
) -> tuple[FloatArray, FloatArray]:
    A_, beta_, H_, T_ = _prepare_update(A, beta, H, T)
    _check_cond_warn(cond_warn)
    kern = _KERNELS[A_.dtype]
    k = H_.shape[0]
    one = A_.dtype.type(1.0)

    if assume_symmetric:
        HA = H_ @ A_
        S = HA @ H_.T
        S.reshape(-1)[:: k + 1] += one
        _check_output("update", "S = H A H^T + I", S)
        anorm = float(np.abs(S).sum(axis=0).max()) if cond_warn is not None else 0.0
        # S is symmetric here, so its C buffer is a valid Fortran buffer of S for LAPACK.
        chol, info = kern.potrf(S.T, lower=0, overwrite_a=1)
        if info != 0:
            raise EQLMNumericalError(
                f"S = H A H^T + I is not positive definite (potrf info={info}); "
                "assume_symmetric=True requires a symmetric positive semi-definite A"
            )
        if cond_warn is not None:
            rcond, _ = kern.pocon(chol, anorm, uplo="U")
            _warn_if_ill_conditioned("S = H A H^T + I", float(rcond), cond_warn)
        u_inv, info = kern.trtri(chol, lower=0, overwrite_c=1)
        if info != 0:
            raise EQLMNumericalError(f"inverting the Cholesky factor of S failed (info={info})")
        # W = U^{-T} H A with S = U^T U; a k x k triangular inverse plus gemm beats trsm here.
        W = u_inv.T @ HA
        resid = H_ @ beta_
        np.subtract(T_, resid, out=resid)
        beta_new = W.T @ (u_inv.T @ resid)
        beta_new += beta_
        A_new = W.T @ W
        np.subtract(A_, A_new, out=A_new)
    else:
        HA = H_ @ A_
        AHt = A_ @ H_.T
        S = HA @ H_.T
        S.reshape(-1)[:: k + 1] += one
        _check_output("update", "S = H A H^T + I", S)
        # The C buffer of S is the Fortran buffer of S^T, which is the matrix LAPACK factors
        # (no copy); its 1-norm is the infinity norm of S, and cond(S^T) is as telling.
        anorm = float(np.abs(S).sum(axis=1).max()) if cond_warn is not None else 0.0
        lu, piv, info = kern.getrf(S.T, overwrite_a=1)
        if info != 0:
            raise EQLMNumericalError(
                f"S = H A H^T + I is exactly singular (LU pivot U[{info - 1},{info - 1}] == 0)"
            )
        if cond_warn is not None:
            rcond, _ = kern.gecon(lu, anorm, norm="1")
            _warn_if_ill_conditioned("S = H A H^T + I", float(rcond), cond_warn)
        s_inv_t, info = kern.getri(lu, piv, lwork=64 * k, overwrite_lu=1)
        if info != 0:
            raise EQLMNumericalError(f"inverting S from its LU factors failed (info={info})")
        # s_inv_t = (S^T)^{-1}, so its transpose is S^{-1}.
        G = AHt @ s_inv_t.T
        resid = H_ @ beta_
        np.subtract(T_, resid, out=resid)
        beta_new = G @ resid
        beta_new += beta_
        # Subtracting into the product's own buffer avoids a second fresh N~ x N~ allocation,
        # which measured slower than the product itself in float64.
        A_new = G @ HA
        np.subtract(A_, A_new, out=A_new)

    _check_output("update", "beta", beta_new)
    _check_output("update", "A", A_new)
    return A_new, beta_new


def update_reference(
    A: ArrayLike, beta: ArrayLike, H: ArrayLike, T: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Literal transcription of equations 12-14, for testing :func:`update` only.

    Forms the ``(N~, N~)`` matrix ``K = I - A H^T pinv(H A H^T + I_k) H`` (equation 12) and
    returns ``beta' = K beta + K A H^T T`` (equation 13) and ``A' = K A`` (equation 14), with
    the shapes of ``beta`` and ``A``. It multiplies ``N~ x N~`` matrices and uses an SVD-based
    pseudo-inverse, so it is many times slower than :func:`update`; never use it in the agent.

    Raises:
        ValueError: on shape mismatch.
        EQLMNumericalError: on non-finite inputs or outputs.
    """
    A_, beta_, H_, T_ = _prepare_update(A, beta, H, T)
    k, n_hidden = H_.shape
    S = H_ @ A_ @ H_.T + np.eye(k, dtype=A_.dtype)
    K = np.eye(n_hidden, dtype=A_.dtype) - A_ @ H_.T @ np.linalg.pinv(S) @ H_
    beta_new = K @ beta_ + K @ A_ @ H_.T @ T_
    A_new = K @ A_
    _check_output("update_reference", "beta", beta_new)
    _check_output("update_reference", "A", A_new)
    return A_new, beta_new

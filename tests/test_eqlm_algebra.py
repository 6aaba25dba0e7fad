"""Tests for lander.learn.eqlm.algebra (equations 1, 5, 7-9, 11-14 of Wilson & Riccardi)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lander.learn.eqlm import algebra as alg
from lander.learn.eqlm.algebra import (
    EQLMNumericalError,
    IllConditionedWarning,
    pretrained_init,
    q_targets,
    ridge_init,
    update,
    update_reference,
)


def _problem(
    seed: int, k: int = 7, n_hidden: int = 12, m: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    # tanh keeps H in the range of real hidden-layer activations.
    return np.tanh(rng.standard_normal((k, n_hidden))), rng.standard_normal((k, m))


def _batch_solution(
    H: np.ndarray, T: np.ndarray, gamma_reg: float
) -> tuple[np.ndarray, np.ndarray]:
    M = np.eye(H.shape[1]) / gamma_reg + H.T @ H
    return np.linalg.inv(M), np.linalg.solve(M, H.T @ T)


# ---------------------------------------------------------------------------------------------
# recursive least squares == batch least squares (equations 7-8 then 12-14)
# ---------------------------------------------------------------------------------------------


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    chunk_sizes=st.lists(st.integers(1, 9), min_size=2, max_size=5),
    gamma_reg=st.sampled_from([0.1, 1.0, 10.0]),
    assume_symmetric=st.booleans(),
)
def test_recursive_updates_equal_batch_ridge(
    seed: int, chunk_sizes: list[int], gamma_reg: float, assume_symmetric: bool
) -> None:
    H_all, T_all = _problem(seed, k=sum(chunk_sizes), n_hidden=10, m=3)
    bounds = np.cumsum([0, *chunk_sizes])
    A, beta = ridge_init(H_all[: bounds[1]], T_all[: bounds[1]], gamma_reg)
    for lo, hi in zip(bounds[1:-1], bounds[2:], strict=True):
        A, beta = update(A, beta, H_all[lo:hi], T_all[lo:hi], assume_symmetric=assume_symmetric)
    A_batch, beta_batch = _batch_solution(H_all, T_all, gamma_reg)
    np.testing.assert_allclose(beta, beta_batch, rtol=0, atol=1e-8)
    np.testing.assert_allclose(A, A_batch, rtol=0, atol=1e-8)


def test_ridge_init_matches_equations_7_8() -> None:
    H, T = _problem(0, k=20, n_hidden=15, m=5)
    A, beta = ridge_init(H, T, 2.5)
    A_ref = np.linalg.pinv(np.eye(15) / 2.5 + H.T @ H)
    np.testing.assert_allclose(A, A_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(beta, A_ref @ H.T @ T, rtol=0, atol=1e-12)
    assert np.array_equal(A, A.T)


def test_ridge_init_rejects_bad_gamma_reg() -> None:
    H, T = _problem(1)
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="gamma_reg"):
            ridge_init(H, T, bad)


# ---------------------------------------------------------------------------------------------
# equation 9
# ---------------------------------------------------------------------------------------------


def test_pretrained_init_reproduces_beta0() -> None:
    rng = np.random.default_rng(2)
    H, T = _problem(3, k=40, n_hidden=12, m=4)  # H^T T is 12 x 4, full column rank
    beta0 = rng.standard_normal((12, 4))
    A = pretrained_init(beta0, H, T)
    assert A.shape == (12, 12)
    np.testing.assert_allclose(A @ H.T @ T, beta0, rtol=0, atol=1e-10)
    assert not np.allclose(A, A.T)  # documented: eq 9 gives a non-symmetric A


def test_pretrained_init_warns_on_rank_deficiency() -> None:
    rng = np.random.default_rng(4)
    H, T = _problem(5, k=3, n_hidden=12, m=6)  # rank(H^T T) <= 3 < m
    with pytest.warns(IllConditionedWarning, match="rank"):
        pretrained_init(rng.standard_normal((12, 6)), H, T)


# ---------------------------------------------------------------------------------------------
# fast update == literal equations 12-14
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("k", [1, 5, 16])
def test_update_matches_reference_symmetric_A(k: int) -> None:
    H0, T0 = _problem(6, k=30, n_hidden=20, m=6)
    A, beta = ridge_init(H0, T0, 1.0)
    H, T = _problem(7, k=k, n_hidden=20, m=6)
    A_ref, beta_ref = update_reference(A, beta, H, T)
    for assume_symmetric in (False, True):
        A_new, beta_new = update(A, beta, H, T, assume_symmetric=assume_symmetric)
        np.testing.assert_allclose(A_new, A_ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(beta_new, beta_ref, rtol=0, atol=1e-10)
    # The Cholesky path keeps an exactly symmetric A exactly symmetric.
    A_sym, _ = update(A, beta, H, T, assume_symmetric=True)
    assert np.array_equal(A_sym, A_sym.T)


@pytest.mark.parametrize("k", [1, 5, 16])
def test_update_matches_reference_nonsymmetric_A(k: int) -> None:
    rng = np.random.default_rng(8)
    H0, T0 = _problem(9, k=60, n_hidden=20, m=6)
    A = pretrained_init(rng.standard_normal((20, 6)), H0, T0)
    assert not np.allclose(A, A.T)
    beta = rng.standard_normal((20, 6))
    H, T = _problem(10, k=k, n_hidden=20, m=6)
    A_ref, beta_ref = update_reference(A, beta, H, T)
    A_new, beta_new = update(A, beta, H, T)
    np.testing.assert_allclose(A_new, A_ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(beta_new, beta_ref, rtol=0, atol=1e-10)


def test_update_does_not_modify_inputs() -> None:
    H0, T0 = _problem(11, k=30, n_hidden=20, m=6)
    A, beta = ridge_init(H0, T0, 1.0)
    H, T = _problem(12, k=8, n_hidden=20, m=6)
    copies = [x.copy() for x in (A, beta, H, T)]
    for assume_symmetric in (False, True):
        update(A, beta, H, T, assume_symmetric=assume_symmetric)
        for before, after in zip(copies, (A, beta, H, T), strict=True):
            assert np.array_equal(before, after)


# ---------------------------------------------------------------------------------------------
# targets (equations 1, 5, 11)
# ---------------------------------------------------------------------------------------------


def test_q_targets_hand_computed() -> None:
    q_current = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    T = q_targets(
        q_current,
        actions=np.array([2, 0]),
        rewards=np.array([0.5, -1.0]),
        q_next_max=np.array([10.0, 20.0]),
        terminals=np.array([False, True]),
        gamma=0.9,
    )
    # row 0: non-terminal, action 2 -> 0.5 + 0.9 * 10 = 9.5; row 1: terminal, action 0 -> -1
    np.testing.assert_array_equal(T, [[1.0, 2.0, 9.5], [-1.0, 5.0, 6.0]])
    assert q_current[0, 2] == 3.0  # input left untouched


def test_q_targets_accepts_numeric_terminals_and_keeps_float32() -> None:
    q = np.zeros((2, 2), dtype=np.float32)
    T = q_targets(q, [1, 1], np.array([1.0, 2.0]), np.array([3.0, 4.0]), [0.0, 1.0], 0.5)
    assert T.dtype == np.float32
    np.testing.assert_array_equal(T, [[0.0, 2.5], [0.0, 2.0]])


@pytest.mark.parametrize(
    ("actions", "terminals", "gamma", "match"),
    [
        ([0, 3], [0, 0], 0.9, r"actions must lie in \[0, 3\)"),
        ([-1, 0], [0, 0], 0.9, "actions must lie"),
        ([0.0, 1.0], [0, 0], 0.9, "integer dtype"),
        ([0, 1, 2], [0, 0], 0.9, "actions must have shape"),
        ([0, 1], [0, 2], 0.9, "terminals"),
        ([0, 1], [0, 0], 1.5, "gamma"),
    ],
)
def test_q_targets_validation(actions, terminals, gamma, match) -> None:
    with pytest.raises(ValueError, match=match):
        q_targets(np.zeros((2, 3)), np.asarray(actions), [0.0, 0.0], [0.0, 0.0], terminals, gamma)


def test_q_targets_nonfinite() -> None:
    with pytest.raises(EQLMNumericalError, match="q_next_max"):
        q_targets(np.zeros((2, 3)), [0, 1], [0.0, 0.0], [np.nan, 0.0], [0, 0], 0.9)


# ---------------------------------------------------------------------------------------------
# errors and warnings
# ---------------------------------------------------------------------------------------------


def _state(seed: int = 13) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    H0, T0 = _problem(seed, k=30, n_hidden=12, m=4)
    A, beta = ridge_init(H0, T0, 1.0)
    H, T = _problem(seed + 1, k=5, n_hidden=12, m=4)
    return A, beta, H, T


@pytest.mark.parametrize(
    ("target", "index", "value", "name"),
    [
        ("H", (1, 2), np.nan, "H"),
        ("T", (0, 0), np.inf, "T"),
        ("A", (3, 4), np.nan, "A"),
        ("beta", (2, 1), -np.inf, "beta"),
    ],
)
@pytest.mark.parametrize("func", [update, update_reference])
def test_update_nonfinite_inputs_raise(func, target, index, value, name) -> None:
    args = dict(zip(("A", "beta", "H", "T"), _state(), strict=True))
    args[target] = args[target].copy()
    args[target][index] = value
    with pytest.raises(EQLMNumericalError, match=rf"non-finite values in {name} \(1 entries\)"):
        func(**args)


def test_init_nonfinite_inputs_raise() -> None:
    H, T = _problem(15)
    H_bad = H.copy()
    H_bad[0, :3] = np.nan
    with pytest.raises(EQLMNumericalError, match=r"non-finite values in H \(3 entries\)"):
        ridge_init(H_bad, T, 1.0)
    T_bad = T.copy()
    T_bad[1, 1] = np.inf
    with pytest.raises(EQLMNumericalError, match="non-finite values in T"):
        pretrained_init(np.zeros((H.shape[1], T.shape[1])), H, T_bad)


@pytest.mark.parametrize("assume_symmetric", [False, True])
def test_update_nonfinite_output_raises(assume_symmetric: bool) -> None:
    A, beta, H, T = _state()
    f32 = np.float32
    # Finite float32 inputs whose residual T - H beta overflows: only beta goes non-finite.
    with np.errstate(over="ignore", invalid="ignore"):
        with pytest.raises(EQLMNumericalError, match=r"update produced non-finite beta \("):
            update(
                A.astype(f32),
                np.full(beta.shape, 3e38, f32),
                np.abs(H).astype(f32),
                np.full(T.shape, -3e38, f32),
                assume_symmetric=assume_symmetric,
            )
        # Finite inputs whose product H A H^T overflows: caught at S before factorising.
        with pytest.raises(EQLMNumericalError, match="update produced non-finite S"):
            update(A.astype(f32), beta.astype(f32), (H * 1e30).astype(f32), T.astype(f32))


def test_shape_mismatch_raises_value_error() -> None:
    A, beta, H, T = _state()
    with pytest.raises(ValueError, match=r"H must have N~=12 columns.*\(5, 11\)"):
        update(A, beta, H[:, :11], T)
    with pytest.raises(ValueError, match=r"T must have shape"):
        update(A, beta, H, T[:4])
    with pytest.raises(ValueError, match="A must be square"):
        update(A[:, :11], beta, H, T)
    with pytest.raises(ValueError, match="same number of rows"):
        ridge_init(H, T[:4], 1.0)
    with pytest.raises(ValueError, match="beta0 must have shape"):
        pretrained_init(beta[:5], H, T)
    assert not issubclass(EQLMNumericalError, TypeError)
    assert issubclass(EQLMNumericalError, ValueError)


def _ill_conditioned_case() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    # A = H^+ D H^+T makes S = H A H^T + I = I + D exactly (H has full row rank), so choosing
    # D = diag(0, -1 + 1e-14, 0) gives a symmetric S with condition number 1e14.
    rng = np.random.default_rng(16)
    H = rng.standard_normal((3, 8))
    H_pinv = np.linalg.pinv(H)
    A = H_pinv @ np.diag([0.0, -1.0 + 1e-14, 0.0]) @ H_pinv.T
    return A, rng.standard_normal((8, 2)), H, rng.standard_normal((3, 2))


@pytest.mark.parametrize("assume_symmetric", [False, True])
def test_ill_conditioned_S_warns(assume_symmetric: bool) -> None:
    A, beta, H, T = _ill_conditioned_case()
    with pytest.warns(IllConditionedWarning, match="S = H A H"):
        update(A, beta, H, T, assume_symmetric=assume_symmetric)
    with warnings.catch_warnings():
        warnings.simplefilter("error", IllConditionedWarning)
        update(A, beta, H, T, assume_symmetric=assume_symmetric, cond_warn=None)


def test_well_conditioned_update_is_silent() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", IllConditionedWarning)
        update(*_state())


def test_singular_S_raises() -> None:
    # H = [I 0] and A = -I give S = -I + I = 0 exactly.
    H = np.hstack([np.eye(3), np.zeros((3, 2))])
    with pytest.raises(EQLMNumericalError, match="singular"):
        update(-np.eye(5), np.zeros((5, 2)), H, np.zeros((3, 2)))
    with pytest.raises(EQLMNumericalError, match="positive definite"):
        update(-np.eye(5), np.zeros((5, 2)), H, np.zeros((3, 2)), assume_symmetric=True)


# ---------------------------------------------------------------------------------------------
# dtype policy
# ---------------------------------------------------------------------------------------------


def test_float32_in_float32_out() -> None:
    H64, T64 = _problem(17, k=30, n_hidden=12, m=4)
    H, T = H64.astype(np.float32), T64.astype(np.float32)
    A, beta = ridge_init(H, T, 1.0)
    assert A.dtype == beta.dtype == np.float32
    A_p = pretrained_init(beta, H, T)
    assert A_p.dtype == np.float32
    for A_start in (A, A_p):
        for func in (update, update_reference):
            A_new, beta_new = func(A_start, beta, H[:5], T[:5])
            assert A_new.dtype == beta_new.dtype == np.float32
    A_sym, beta_sym = update(A, beta, H[:5], T[:5], assume_symmetric=True)
    assert A_sym.dtype == beta_sym.dtype == np.float32
    # and float32 results agree with float64 to single precision
    A64, beta64 = ridge_init(H64, T64, 1.0)
    np.testing.assert_allclose(beta, beta64, rtol=0, atol=1e-4)


def test_float64_default_and_mixed_promotes() -> None:
    H, T = _problem(18)
    A, beta = ridge_init(H.tolist(), T.tolist(), 1.0)
    assert A.dtype == np.float64
    A_new, beta_new = update(A.astype(np.float32), beta, H, T)
    assert A_new.dtype == beta_new.dtype == np.float64


@pytest.mark.parametrize("rtol", [300 * 2.0**-52, 1e-3])
def test_eq9_matrix_keeps_its_closed_form_under_the_updates(rtol):
    """A_t = L (I + R^T C_t L)^-1 R^T with C_t = sum of H^T H, against the recursion."""
    rng = np.random.default_rng(11)
    n, m, k0 = 40, 12, 200
    H0 = np.tanh(rng.normal(size=(k0, n)))
    # targets whose singular directions decay over six orders, as H^T T's do in the lander
    T0 = H0 @ (rng.normal(size=(n, m)) * np.logspace(0, -6, m)) + 1e-9 * rng.normal(size=(k0, m))
    beta0 = rng.normal(size=(n, m))
    A = alg.pretrained_init(beta0, H0, T0, rtol=rtol, cond_warn=None)
    L, R = alg.eq9_factors(beta0, H0, T0, rtol)
    np.testing.assert_allclose(L @ R.T, A, rtol=1e-10, atol=1e-12)
    beta, C = beta0.copy(), np.zeros((n, n))
    for _ in range(6):
        H = np.tanh(rng.normal(size=(8, n)))
        T = rng.normal(size=(8, m))
        A, beta = alg.update(A, beta, H, T, cond_warn=None)
        C += H.T @ H
        # rounding grows with cond(H^T T) (1e6 here when every singular value is kept)
        scale = np.abs(A).max()
        np.testing.assert_allclose(alg.lowrank_closed_form(L, R, C), A, rtol=0, atol=1e-6 * scale)
    # A never gains rank; beta moves only inside the column space of L
    r = L.shape[1]
    assert np.linalg.matrix_rank(A, tol=1e-9 * np.abs(A).max()) == r
    Q, _ = np.linalg.qr(L)
    change = beta - beta0
    np.testing.assert_allclose(Q @ (Q.T @ change), change, atol=1e-6 * np.abs(change).max())
    if rtol > 1e-6:
        assert r < m  # the cut-off really dropped directions

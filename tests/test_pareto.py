"""Tests for lander.analysis.pareto: non-dominated filtering and Pareto pair frequencies."""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lander import paper
from lander.analysis.pareto import (
    grid_pairs,
    most_frequent,
    non_dominated,
    pair_frequencies,
    paper_objectives,
)
from lander.config import ParetoConfig, load_config


def brute_force_non_dominated(points: np.ndarray) -> np.ndarray:
    """O(n^2) reference straight from the definition of dominance."""
    n = points.shape[0]
    mask = np.ones(n, dtype=bool)
    for i in range(n):
        for j in range(n):
            if np.all(points[j] <= points[i]) and np.any(points[j] < points[i]):
                mask[i] = False
                break
    return mask


# Small integer grids make ties and exact duplicates common, which is where sweeps go wrong.
point_sets = st.tuples(st.integers(0, 40), st.integers(1, 4)).flatmap(
    lambda shape: arrays(np.float64, shape, elements=st.integers(0, 4).map(float))
)


@settings(max_examples=60, deadline=None)
@given(point_sets)
def test_matches_brute_force_with_ties(points: np.ndarray) -> None:
    np.testing.assert_array_equal(non_dominated(points), brute_force_non_dominated(points))


@settings(max_examples=25, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(1, 30), st.integers(1, 3)),
        elements=st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False),
    )
)
def test_matches_brute_force_continuous(points: np.ndarray) -> None:
    np.testing.assert_array_equal(non_dominated(points), brute_force_non_dominated(points))


def test_matches_brute_force_across_blocks() -> None:
    # More points than one sweep block (256), with many duplicates across block boundaries.
    rng = np.random.default_rng(1)
    points = rng.integers(0, 6, size=(700, 3)).astype(float)
    np.testing.assert_array_equal(non_dominated(points), brute_force_non_dominated(points))
    points = rng.random((600, 2))
    np.testing.assert_array_equal(non_dominated(points), brute_force_non_dominated(points))


def test_hand_case_2d() -> None:
    points = np.array([[1, 2], [2, 1], [2, 2], [3, 3], [1, 2], [1, 3], [0, 5]])
    expected = [True, True, False, False, True, False, True]
    np.testing.assert_array_equal(non_dominated(points), expected)


def test_hand_case_3d() -> None:
    points = np.array(
        [[0, 0, 1], [0, 1, 0], [1, 0, 0], [1, 1, 1], [0, 0, 1], [0, 0, 2], [-1, 5, 5]]
    )
    expected = [True, True, True, False, True, False, True]
    np.testing.assert_array_equal(non_dominated(points), expected)


def test_duplicates_do_not_dominate_each_other() -> None:
    np.testing.assert_array_equal(non_dominated(np.zeros((3, 3))), [True] * 3)
    # ...but a strictly better point removes every copy.
    points = np.array([[1.0, 1.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_array_equal(non_dominated(points), [False, False, True])


def test_single_objective_keeps_all_minima() -> None:
    np.testing.assert_array_equal(non_dominated(np.array([[3], [1], [2], [1]])), [0, 1, 0, 1])


def test_edge_shapes() -> None:
    assert non_dominated(np.empty((0, 3))).shape == (0,)
    assert non_dominated(np.empty((0, 3))).dtype == bool
    np.testing.assert_array_equal(non_dominated(np.array([[5.0, -2.0, 1.0]])), [True])


@pytest.mark.parametrize(
    "bad",
    [
        np.array([1.0, 2.0, 3.0]),
        np.zeros((2, 2, 2)),
        np.empty((3, 0)),
        np.array([[1.0, np.nan], [0.0, 0.0]]),
        np.array([[1.0, np.inf], [0.0, 0.0]]),
        np.array([[1.0, -np.inf]]),
    ],
)
def test_invalid_input_raises(bad: np.ndarray) -> None:
    with pytest.raises(ValueError):
        non_dominated(bad)


def test_every_dominated_point_has_a_front_dominator() -> None:
    rng = np.random.default_rng(2)
    points = rng.normal(size=(500, 3))
    mask = non_dominated(points)
    front = points[mask]
    for p in points[~mask]:
        assert np.any(np.all(front <= p, axis=1) & np.any(front < p, axis=1))


def test_speed_paper_scale() -> None:
    # The paper's search: 31 pairs x 200 episodes = 6200 points, 3 objectives.
    rng = np.random.default_rng(3)
    points = rng.random((6200, 3))
    start = time.perf_counter()
    non_dominated(points)
    assert time.perf_counter() - start < 1.0


def test_paper_objectives_uses_absolute_k_velocity() -> None:
    records = pd.DataFrame(
        {"ij_position": [1.0, 2.0], "ij_velocity": [0.5, 0.1], "k_velocity": [-0.9, 0.3]}
    )
    np.testing.assert_allclose(paper_objectives(records), [[1.0, 0.5, 0.9], [2.0, 0.1, 0.3]])
    assert records["k_velocity"].iloc[0] == -0.9  # input not modified
    with pytest.raises(ValueError):
        paper_objectives(records.drop(columns="ij_velocity"))


def test_pair_frequencies_counts_and_order() -> None:
    labels = [(80, 4), (160, 16), (40, 2), (80, 4), (160, 16), (40, 2), (200, 8)]
    mask = np.array([True, True, True, True, True, False, False])
    freq = pair_frequencies(mask, labels)
    assert list(freq.index) == [(80, 4), (160, 16), (40, 2)]
    assert list(freq) == [2, 2, 1]
    assert freq.name == "count"
    assert freq[(80, 4)] == 2
    assert most_frequent(freq) == [(80, 4), (160, 16)]
    with_zero = pair_frequencies(mask, labels, include_zero=True)
    assert with_zero[(200, 8)] == 0
    assert with_zero.sum() == mask.sum()


def test_pair_frequencies_array_labels_and_validation() -> None:
    labels = np.array([[80, 4], [80, 4], [160, 16]])
    freq = pair_frequencies(np.array([True, True, True]), labels)
    assert dict(freq) == {(80, 4): 2, (160, 16): 1}
    with pytest.raises(ValueError):
        pair_frequencies(np.array([True, False]), labels)
    with pytest.raises(ValueError):
        pair_frequencies(np.array([1, 0, 1]), labels)
    assert most_frequent(pair_frequencies(np.zeros(3, dtype=bool), labels)) == []


def test_grid_pairs_keep_the_steps_up_to_the_minibatch() -> None:
    assert grid_pairs((4, 2), (1, 2, 4, 8)) == [(4, 1), (4, 2), (4, 4), (2, 1), (2, 2)]
    pairs = grid_pairs(paper.MINIBATCH_SIZES, paper.STEPS_PER_UPDATE)
    # k = 40: n up to 32 (5 pairs); 80 and 120: up to 64 (6 each); 160 and 200: all 7
    assert len(pairs) == 5 + 6 + 6 + 7 + 7 == paper.SCALARS["sec4_2.n_hyperparameter_pairs"].value
    # the pipeline's default grid is the paper's, through the same rule
    from lander.pipeline.stages import pareto_pairs

    default = ParetoConfig()
    assert grid_pairs(default.minibatch, default.steps_per_update) == pairs
    assert pareto_pairs(load_config("paper")) == pairs


def test_pipeline_on_paper_grid() -> None:
    # Shape of the Sec. 4.2 search: 31 pairs x 200 episodes.
    pairs = grid_pairs(paper.MINIBATCH_SIZES, paper.STEPS_PER_UPDATE)
    labels = [p for p in pairs for _ in range(200)]
    rng = np.random.default_rng(4)
    records = pd.DataFrame(
        {
            "ij_position": rng.gamma(2.0, 4.0, len(labels)),
            "ij_velocity": rng.gamma(2.0, 0.5, len(labels)),
            "k_velocity": -rng.gamma(4.0, 0.25, len(labels)),
        }
    )
    assert len(records) == paper.SCALARS["sec4_2.n_pareto_candidate_episodes"].value
    mask = non_dominated(paper_objectives(records))
    freq = pair_frequencies(mask, labels)
    assert freq.sum() == mask.sum() > 0
    assert set(freq.index) <= set(pairs)

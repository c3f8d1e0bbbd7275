"""Algorithm 1 (screen_views): equal to its literal transcription, and its errors."""

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from planners.selection import screen_views, screen_views_literal


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 40),
    m=st.integers(1, 60),
    density=st.floats(0.0, 0.6),
    threshold=st.integers(0, 8),
    seed=st.integers(0, 2**31 - 1),
)
def test_screen_views_equals_literal_transcription(n, m, density, threshold, seed):
    rng = np.random.default_rng(seed)
    S = rng.random((n, m)) < density
    assert screen_views(sp.csr_matrix(S), threshold).tolist() == (
        screen_views_literal(S, threshold).tolist()
    )


def test_ties_go_to_the_lowest_index():
    # rows 1 and 2 both cover three faces: row 1 wins; then rows 0 and 2 each cover one new
    # face: row 0 wins
    S = np.array([[1, 0, 0, 0, 0], [0, 1, 1, 1, 0], [0, 0, 1, 1, 1]], bool)
    assert screen_views(S, 0).tolist() == [1, 0, 2]
    assert screen_views(S, 1).tolist() == [1]


def test_threshold_is_strict():
    # a view covering exactly M faces is not selected (while max(t) > M)
    S = np.ones((1, 6), bool)
    assert screen_views(S, 6).tolist() == []
    assert screen_views(S, 5).tolist() == [0]


def test_selected_views_cover_disjoint_new_faces_and_all_coverable_when_m_is_zero():
    rng = np.random.default_rng(3)
    S = rng.random((50, 80)) < 0.1
    picked = screen_views(S, 0)
    assert S[picked].any(axis=0).sum() == S.any(axis=0).sum()


@pytest.mark.parametrize("bad", [-1, 1.5, True])
def test_screening_rejects_a_negative_fractional_or_boolean_m(bad):
    with pytest.raises(ValueError, match="min_cover"):
        screen_views(np.ones((2, 2), bool), bad)


def test_non_binary_matrix_is_rejected():
    with pytest.raises(ValueError, match="only 0/1"):
        screen_views(np.array([[0, 2], [1, 0]]), 0)

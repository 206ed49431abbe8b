"""Cross-checks of our α-Rank and Nash LP against OpenSpiel's α-Rank and nashpy on random
win-rate matrices (an optional test extra: skipped where the packages are not installed)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxrts.tournament import metrics as M


def random_win_rates(rng, n):
    """A random tournament matrix: W_ij + W_ji = 1, diagonal ½."""
    W = np.full((n, n), 0.5)
    iu = np.triu_indices(n, 1)
    W[iu] = rng.uniform(0, 1, len(iu[0]))
    W.T[iu] = 1 - W[iu]
    return W


@pytest.mark.parametrize("local", [False, True])
def test_alpharank_matches_openspiel(local):
    alpharank = pytest.importorskip("open_spiel.python.egt.alpharank")
    rng = np.random.default_rng(0)
    for trial in range(6):
        n = int(rng.integers(2, 7))
        W = random_win_rates(rng, n)
        for alpha, m in ((0.1, 50), (1.0, 50), (5.0, 10)):
            ref = alpharank.compute([W], m=m, alpha=alpha, use_local_selection_model=local)[2]
            np.testing.assert_allclose(M.alpharank(W, alpha, m, local), ref, atol=1e-8,
                                       err_msg=f"trial {trial}, n={n}, alpha={alpha}, m={m}")


def test_alpharank_matches_openspiel_on_general_matrices():
    """Not constant-sum (W_ij + W_ji ≠ 1, diagonal ≠ ½): OpenSpiel's general summation path."""
    alpharank = pytest.importorskip("open_spiel.python.egt.alpharank")
    rng = np.random.default_rng(1)
    for _ in range(4):
        W = rng.uniform(0, 1, (4, 4))
        ref = alpharank.compute([W], m=30, alpha=2.0, use_local_selection_model=False)[2]
        np.testing.assert_allclose(M.alpharank(W, 2.0, 30), ref, atol=1e-8)


def test_nash_matches_nashpy():
    nash = pytest.importorskip("nashpy")
    rng = np.random.default_rng(2)
    for trial in range(8):
        n = int(rng.integers(2, 7))
        W = random_win_rates(rng, n)
        A = W - 0.5
        ours = M.nash_averaging(W)
        eqs = list(nash.Game(A, -A).support_enumeration())
        # Random matrices have a unique equilibrium (almost surely): it must be ours.
        assert eqs, "nashpy found no equilibrium"
        p, q = eqs[0]
        np.testing.assert_allclose(ours.row_weights, p, atol=1e-6, err_msg=f"trial {trial}")
        np.testing.assert_allclose(ours.weights, q, atol=1e-6, err_msg=f"trial {trial}")
        np.testing.assert_allclose(ours.value, p @ A @ q, atol=1e-8)


def test_nash_value_matches_nashpy_on_non_symmetric_games():
    nash = pytest.importorskip("nashpy")
    rng = np.random.default_rng(3)
    for _ in range(6):
        W = rng.uniform(0, 1, (4, 4))
        A = W - 0.5
        ours = M.nash_averaging(W)
        p, q = next(iter(nash.Game(A, -A).support_enumeration()))
        np.testing.assert_allclose(ours.value, p @ A @ q, atol=1e-7)
        # Our mixes are equilibria: neither side gains by deviating.
        assert np.min(ours.row_weights @ A) >= ours.value - 1e-6
        assert np.max(A @ ours.weights) <= ours.value + 1e-6

"""The five ranking metrics on hand-checkable matrices, above all the worked example of the
thesis's Appendix C.5 (Figure C.1), with the numbers the thesis prints (each to ±0.01)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxrts.tournament import metrics as M

A, B, C, D = range(4)


def example_matrix():
    """Appendix C.5: the cycle A > B > C > A plus D, who beats only C."""
    W = np.full((4, 4), 0.5)
    for i, j, v in ((A, B, .65), (B, C, .70), (C, A, .65), (D, C, .585), (A, D, .695),
                    (B, D, .595)):
        W[i, j], W[j, i] = v, 1 - v
    return W


def test_appendix_c5_copeland():
    assert M.copeland(example_matrix()).tolist() == [1, 1, -1, -1]


def test_appendix_c5_nash():
    nash = M.nash_averaging(example_matrix())
    np.testing.assert_allclose(nash.scores, [0, 0, 0, -0.08], atol=0.01)
    # Exactly: the frontier A, B, C is at the game's value 0, D strictly below it.
    np.testing.assert_allclose(nash.scores[:3], 0, atol=1e-6)
    assert nash.scores[D] < -0.07
    assert abs(nash.value) < 1e-9
    # The equilibrium mix (solved by hand: 0.4, 0.3, 0.3, 0) and D never played.
    np.testing.assert_allclose(nash.weights, [0.4, 0.3, 0.3, 0], atol=1e-6)
    np.testing.assert_allclose(nash.row_weights, nash.weights, atol=1e-6)


def test_appendix_c5_alpharank():
    pi = M.alpharank(example_matrix(), alpha=1.0, m=50)
    np.testing.assert_allclose(pi[:3], [0.41, 0.32, 0.21], atol=0.01)
    assert pi[A] > pi[B] > pi[C] > pi[D]
    assert abs(pi.sum() - 1) < 1e-12


def test_appendix_c5_regret():
    reg = M.regret(example_matrix())
    np.testing.assert_allclose(reg.average[:2], [0.12, 0.13], atol=0.01)
    # The gaps the thesis names: A's single one (vs C) 0.35; B's two (vs A, vs D) 0.30 and 0.10.
    np.testing.assert_allclose(reg.matrix[A, [B, C, D]], [0, 0.35, 0], atol=1e-12)
    np.testing.assert_allclose(reg.matrix[B, [A, C, D]], [0.30, 0, 0.10], atol=1e-12)
    np.testing.assert_allclose(reg.worst[:2], [0.35, 0.30], atol=1e-12)


def test_overall_win_rate_excludes_the_diagonal():
    W = example_matrix()
    np.testing.assert_allclose(M.overall_win_rate(W)[A], (.65 + .35 + .695) / 3)


def test_win_rate_matrix_from_records_draws_half_both_seats_per_map():
    recs = [
        {"map": "m1", "agent_p0": "x", "agent_p1": "y", "winner": 0},   # x wins
        {"map": "m1", "agent_p0": "y", "agent_p1": "x", "winner": -1},  # draw
        {"map": "m2", "agent_p0": "y", "agent_p1": "x", "winner": 0},   # y wins
        {"map": "m2", "agent_p0": "x", "agent_p1": "z", "winner": 1},   # z wins
    ]
    W, n = M.win_rate_matrix(recs, ["x", "y", "z"], "m1")
    assert W[0, 1] == 0.75 and W[1, 0] == 0.25 and n[0, 1] == 2
    assert np.isnan(W[0, 2]) and n[0, 2] == 0
    W, n = M.win_rate_matrix(recs, ["x", "y", "z"])
    assert W[0, 1] == 0.5 and n[0, 1] == 3 and W[0, 2] == 0.0 and W[2, 0] == 1.0
    assert np.all(np.diag(W) == 0.5)
    with pytest.raises(ValueError, match="W\\[0, 2\\]"):
        M.copeland(M.win_rate_matrix(recs, ["x", "y", "z"], "m1")[0])
    with pytest.raises(ValueError, match="'q'"):
        M.win_rate_matrix([{"map": "m", "agent_p0": "q", "agent_p1": "x", "winner": 0}], ["x"])


def test_nash_max_entropy_splits_a_clone():
    """Rock-paper-scissors with paper cloned: the equilibria are (1/3, t, 1/3 - t, 1/3); the
    maximum-entropy one splits paper's third evenly between the clones."""
    W = np.array([[.5, 0, 0, 1], [1, .5, .5, 0], [1, .5, .5, 0], [0, 1, 1, .5]])
    nash = M.nash_averaging(W)
    np.testing.assert_allclose(nash.weights, [1 / 3, 1 / 6, 1 / 6, 1 / 3], atol=1e-6)
    np.testing.assert_allclose(nash.scores, 0, atol=1e-6)


def test_nash_transitive_pool_puts_all_weight_on_the_best():
    W = np.array([[.5, .8, .9], [.2, .5, .7], [.1, .3, .5]])
    nash = M.nash_averaging(W)
    np.testing.assert_allclose(nash.weights, [1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(nash.scores, [0, -.3, -.4], atol=1e-6)


def test_alpharank_limits():
    W = np.array([[.5, .8, .9], [.2, .5, .7], [.1, .3, .5]])
    np.testing.assert_allclose(M.alpharank(W, alpha=0.0), 1 / 3, atol=1e-12)  # neutral drift
    rho = M.fixation_probabilities(W, alpha=0.0, m=50)
    np.testing.assert_allclose(rho[~np.eye(3, dtype=bool)], 1 / 50)
    assert M.alpharank(W, alpha=50.0)[0] > 0.999  # the Condorcet winner absorbs the chain
    sweep = M.alpharank_sweep(W, alphas=(0.0, 1.0, 50.0))
    assert sweep.shape == (3, 3) and np.allclose(sweep.sum(axis=1), 1)
    assert np.all(np.diff(sweep[:, 0]) > 0)  # more selection pressure, more mass on the best
    with pytest.raises(ValueError, match="alpha"):
        M.alpharank(W, alpha=-1)
    with pytest.raises(ValueError, match="m "):
        M.alpharank(W, m=1)


def test_alpharank_local_model_is_the_constant_gap_closed_form():
    W = example_matrix()
    alpha, m = 0.7, 20
    rho = M.fixation_probabilities(W, alpha, m, local=True)
    u = alpha * (W.T - W)  # mutant's payoff against the resident minus the resident's
    with np.errstate(divide="ignore", invalid="ignore"):
        closed = (1 - np.exp(-u)) / (1 - np.exp(-m * u))
    off = ~np.eye(4, dtype=bool)
    np.testing.assert_allclose(rho[off], closed[off], rtol=1e-10)


def test_copeland_draws_count_zero():
    W = np.array([[.5, .5, .6], [.5, .5, .4], [.4, .6, .5]])
    assert M.copeland(W).tolist() == [1, -1, 0]


def test_bad_matrices_are_refused_naming_the_problem():
    with pytest.raises(ValueError, match="square"):
        M.nash_averaging(np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"W\[0, 1\] = 1.5"):
        M.regret(np.array([[.5, 1.5], [-.5, .5]]))


def test_all_metrics_is_json_ready():
    import json

    out = M.all_metrics(example_matrix(), ["A", "B", "C", "D"], alphas=(0.1, 1.0))
    json.dumps(out)
    assert out["copeland"] == [1, 1, -1, -1]
    assert out["regret"]["best_response"] == ["C", "A", "B", "A"]

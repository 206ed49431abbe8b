"""The tournament's ranking metrics (thesis §6.4.2 and Appendix C), in plain numpy/scipy.

Everything here is a function of the pairwise win-rate matrix `W` (`W[i, j]` = the win rate of agent
`i` against agent `j`, a draw counting ½ for each side, the diagonal ½), except `win_rate_matrix`
itself, which builds `W` from game records:

- `overall_win_rate`: the mean of each row over the opponents (`j ≠ i`);
- `nash_averaging`: the zero-sum meta-game `A = W − ½` solved by linear programming, then the
  **maximum-entropy** equilibrium picked out of the (convex) equilibrium set, so that the scores are
  unique even when the equilibrium is not (clones split their mass evenly, Balduzzi et al. 2018);
- `alpharank` / `alpharank_sweep`: the single-population α-Rank of Omidshafiei et al. (2019) with
  Fermi selection and Moran fixation probabilities, eq. (C.4)–(C.6), the thesis's defaults
  α = 0.1, m = 50 (Table 10.8);
- `copeland`: signed wins minus losses, eq. (C.7)–(C.8);
- `regret`: `r_ij = max_k W_kj − W_ij`, averaged and maximised over the opponents, eq. (C.9)–(C.11).

All functions validate their input and raise `ValueError` naming what is wrong, because a matrix
with a missing matchup (NaN) or the wrong shape would otherwise give silently meaningless ranks.
"""

from __future__ import annotations

import dataclasses
from typing import Iterable, Sequence

import numpy as np
from scipy import linalg, optimize, special

__all__ = [
    "DEFAULT_ALPHA", "DEFAULT_M", "DEFAULT_ALPHA_SWEEP", "NashResult", "RegretResult",
    "alpharank", "alpharank_sweep", "check_win_rates", "copeland", "fixation_probabilities",
    "nash_averaging", "overall_win_rate", "regret", "win_rate_matrix", "all_metrics",
]

DEFAULT_ALPHA = 0.1  # Table 10.8
DEFAULT_M = 50  # Table 10.8
# Figure 10.8 sweeps α over several decades; 10^-2 … 10^2 covers "random drift" to "only strictly
# better strategies invade" for win-rate payoffs in [0, 1].
DEFAULT_ALPHA_SWEEP = tuple(float(a) for a in np.logspace(-2, 2, 21))

# Win rates are ratios of small integers (k / 2n); anything closer to ½ than this is a draw.
_TIE_TOL = 1e-12


def check_win_rates(W, name: str = "W") -> np.ndarray:
    """`W` as a float64 `(n, n)` array in [0, 1] without NaN, else `ValueError` naming the entry."""
    W = np.asarray(W, dtype=np.float64)
    if W.ndim != 2 or W.shape[0] != W.shape[1] or W.shape[0] < 1:
        raise ValueError(f"{name} must be a square (n, n) win-rate matrix, got shape {W.shape}")
    bad = np.argwhere(~np.isfinite(W))
    if bad.size:
        i, j = bad[0]
        raise ValueError(f"{name}[{i}, {j}] is {W[i, j]}: every pair of agents needs at least one "
                         "game (a missing matchup leaves its win rate undefined)")
    bad = np.argwhere((W < 0) | (W > 1))
    if bad.size:
        i, j = bad[0]
        raise ValueError(f"{name}[{i}, {j}] = {W[i, j]} is not a win rate in [0, 1]")
    return W


# ------------------------------------------------------------------------------------------------
# The win-rate matrix

def win_rate_matrix(records: Iterable, agents: Sequence[str], map_name: str | None = None):
    """The pairwise win-rate matrix from game records, draws counting ½.

    `records`: objects (or dicts) with `agent_p0`, `agent_p1`, `winner` (0 or 1: the seat that
    won; -1: a draw, a truncated game included) and `map`. `map_name`: only that map's games
    (None: all maps pooled, i.e. every game weighs the same). Games of an agent against itself
    are ignored (the diagonal is ½ by definition).

    Returns `(W, games)`: `W[i, j]` the win rate of `agents[i]` against `agents[j]` over all their
    games in either seat (NaN where they played none), `games[i, j]` the number of such games.
    """
    index = {a: k for k, a in enumerate(agents)}
    n = len(agents)
    score = np.zeros((n, n))
    games = np.zeros((n, n), dtype=np.int64)
    for r in records:
        get = r.get if isinstance(r, dict) else lambda k, r=r: getattr(r, k)
        if map_name is not None and get("map") != map_name:
            continue
        a0, a1, w = get("agent_p0"), get("agent_p1"), int(get("winner"))
        if a0 not in index or a1 not in index:
            raise ValueError(f"win_rate_matrix: record names agent {a0 if a0 not in index else a1!r}"
                             f", which is not among {list(agents)}")
        if w not in (-1, 0, 1):
            raise ValueError(f"win_rate_matrix: winner must be 0, 1 or -1 (draw), got {w}")
        i, j = index[a0], index[a1]
        if i == j:
            continue
        s0 = 0.5 if w == -1 else float(w == 0)
        score[i, j] += s0
        score[j, i] += 1.0 - s0
        games[i, j] += 1
        games[j, i] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        W = np.where(games > 0, score / np.maximum(games, 1), np.nan)
    np.fill_diagonal(W, 0.5)
    return W, games


def overall_win_rate(W) -> np.ndarray:
    """Each agent's mean win rate over its opponents (`j ≠ i`): every opponent weighs the same."""
    W = check_win_rates(W)
    n = W.shape[0]
    if n < 2:
        return np.full(n, 0.5)
    return (W.sum(axis=1) - np.diag(W)) / (n - 1)


# ------------------------------------------------------------------------------------------------
# Nash averaging

@dataclasses.dataclass(frozen=True)
class NashResult:
    """`weights`: the maximum-entropy equilibrium mix of the column (opponent) player, against
    which the scores are measured; `row_weights`: the row player's (the same for an
    antisymmetric `A`, i.e. `W_ij + W_ji = 1`); `scores`: `s_i = Σ_j A_ij weights_j`, eq. (C.3);
    `value`: the value of the meta-game (0 for an antisymmetric `A`)."""

    weights: np.ndarray
    row_weights: np.ndarray
    scores: np.ndarray
    value: float


def _maximin_value(A: np.ndarray) -> float:
    """`max_p min_j (pᵀA)_j` over the simplex, eq. (C.2), by linear programming (HiGHS)."""
    n, k = A.shape
    # variables (p_1..p_n, v); minimise -v; A^T p >= v  <=>  -A^T p + v <= 0
    c = np.zeros(n + 1)
    c[-1] = -1.0
    A_ub = np.hstack([-A.T, np.ones((k, 1))])
    b_ub = np.zeros(k)
    A_eq = np.hstack([np.ones((1, n)), np.zeros((1, 1))])
    bounds = [(0, None)] * n + [(None, None)]
    res = optimize.linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=[1.0], bounds=bounds,
                           method="highs")
    if res.status != 0:  # pragma: no cover - a matrix game always has a finite value
        raise RuntimeError(f"nash_averaging: the linear program failed: {res.message}")
    return float(res.x[-1]), res.x[:n]


def _max_entropy_equilibrium(A: np.ndarray, value: float, p0: np.ndarray,
                             tol: float) -> np.ndarray:
    """The maximum-entropy point of `{p ∈ Δ : Aᵀp ≥ value − tol}` (the row player's equilibrium
    set, a polytope; entropy is strictly concave, so the maximiser is unique). Solved with SLSQP
    from the LP's (feasible) equilibrium, then checked."""
    n = A.shape[0]
    if n == 1:
        return np.ones(1)
    floor = 1e-300

    def neg_entropy(p):
        return float(np.sum(special.xlogy(p, p)))

    def grad(p):
        return np.log(np.maximum(p, floor)) + 1.0

    cons = [
        {"type": "eq", "fun": lambda p: np.sum(p) - 1.0, "jac": lambda p: np.ones_like(p)},
        {"type": "ineq", "fun": lambda p: A.T @ p - (value - tol), "jac": lambda p: A.T},
    ]
    # Start from the LP's equilibrium, which is feasible; the clipped log keeps the entropy
    # gradient finite at its zero entries.
    start = np.clip(p0, 0.0, None)
    start = start / start.sum()
    res = optimize.minimize(neg_entropy, start, jac=grad, method="SLSQP", bounds=[(0.0, 1.0)] * n,
                            constraints=cons, options={"ftol": 1e-15, "maxiter": 1000})
    p = np.clip(res.x, 0.0, None)
    p = p / p.sum()
    slack = A.T @ p - value
    if not np.all(slack >= -10 * tol - 1e-9):
        # SLSQP left the equilibrium set: fall back to the LP's equilibrium (still a Nash
        # equilibrium; only its entropy is not maximal). Never seen on the test matrices.
        return start
    return p


def nash_averaging(W, tol: float = 1e-9) -> NashResult:
    """Nash averaging of the win-rate matrix (Appendix C.1, Balduzzi et al. 2018).

    `A = W − ½` is the payoff of a two-player zero-sum meta-game whose players choose agents. The
    LP of eq. (C.2) gives its value; the column (opponent) player's equilibrium mix with maximum
    entropy is found over the equilibrium set, and each agent's Nash score is its expected payoff
    against that mix, `s = A q`. Maximum entropy makes the mix, hence the scores, unique: with an
    exact clone of an agent the equilibrium set is a segment, and the clones share its weight.
    """
    W = check_win_rates(W)
    A = W - 0.5
    value, p_lp = _maximin_value(A)
    p = _max_entropy_equilibrium(A, value, p_lp, tol)
    # The column player minimises pᵀ A q: as a row player of the game -Aᵀ its value is -value.
    neg_value, q_lp = _maximin_value(-A.T)
    q = _max_entropy_equilibrium(-A.T, neg_value, q_lp, tol)
    return NashResult(weights=q, row_weights=p, scores=A @ q, value=value)


# ------------------------------------------------------------------------------------------------
# alpha-Rank

def fixation_probabilities(W, alpha: float = DEFAULT_ALPHA, m: int = DEFAULT_M,
                           local: bool = False) -> np.ndarray:
    """`rho[i, j]`: the probability that one `j` mutant takes over a population of `m − 1` `i`
    players under Fermi selection with intensity `alpha`, eq. (C.4)–(C.5). Diagonal 0.

    `local=False` (the thesis's eq. C.4): each individual's fitness is its mean win rate against
    the rest of the population. `local=True`: OpenSpiel's default "local selection model", where
    fitness is the payoff against the other strategy only (`f_j − f_i = W_ji − W_ij` for every k).

    Computed in log space (`logsumexp` of the cumulative fitness gaps), so that large `alpha` or
    `m` underflow to 0 instead of overflowing."""
    W = check_win_rates(W)
    if not (np.isfinite(alpha) and alpha >= 0):
        raise ValueError(f"alpha must be a finite number >= 0, got {alpha}")
    if int(m) != m or m < 2:
        raise ValueError(f"m (the population size) must be an integer >= 2, got {m}")
    m = int(m)
    k = np.arange(1, m)  # number of mutants
    Wd = np.diag(W)
    # f_j(k): a mutant j among k-1 other mutants and m-k residents; f_i(k): a resident i.
    if local:
        f_mut = np.broadcast_to(W.T[:, :, None], W.shape + (m - 1,))
        f_res = np.broadcast_to(W[:, :, None], W.shape + (m - 1,))
    else:
        f_mut = ((k[None, None, :] - 1) * Wd[None, :, None]
                 + (m - k[None, None, :]) * W.T[:, :, None]) / (m - 1)  # [i, j, k]: W_ji
        f_res = (k[None, None, :] * W[:, :, None]
                 + (m - k[None, None, :] - 1) * Wd[:, None, None]) / (m - 1)  # [i, j, k]: W_ij
    gap = np.cumsum(-alpha * (f_mut - f_res), axis=-1)
    log_sum = special.logsumexp(gap, axis=-1)
    rho = np.exp(-np.logaddexp(0.0, log_sum))
    np.fill_diagonal(rho, 0.0)
    return rho


def alpharank(W, alpha: float = DEFAULT_ALPHA, m: int = DEFAULT_M,
              local: bool = False) -> np.ndarray:
    """The α-Rank scores (Appendix C.2): the stationary distribution `π` of the Markov chain over
    monomorphic populations, `T_ij = ρ_{i→j} / (n − 1)`, eq. (C.6), `πᵀT = πᵀ`.

    Raises `ValueError` if the chain has more than one stationary distribution (possible only when
    fixation probabilities underflow to 0 at an extreme `alpha`)."""
    W = check_win_rates(W)
    n = W.shape[0]
    if n == 1:
        return np.ones(1)
    T = fixation_probabilities(W, alpha, m, local) / (n - 1)
    T[np.diag_indices(n)] = 1.0 - T.sum(axis=1)
    ns = linalg.null_space(T.T - np.eye(n), rcond=1e-13)
    if ns.shape[1] != 1:
        raise ValueError(f"alpharank: the chain at alpha={alpha}, m={m} has {ns.shape[1]} "
                         "stationary distributions (fixation probabilities underflowed); use a "
                         "smaller alpha")
    pi = ns[:, 0]
    pi = pi / pi.sum()
    return np.clip(pi, 0.0, None) / np.clip(pi, 0.0, None).sum()


def alpharank_sweep(W, alphas: Sequence[float] = DEFAULT_ALPHA_SWEEP,
                    m: int = DEFAULT_M, local: bool = False) -> np.ndarray:
    """`π` for each `alpha` (Figure 10.8): shape `(len(alphas), n)`. Rows whose chain is not
    ergodic (extreme alpha) are NaN rather than an error, so a sweep always plots."""
    W = check_win_rates(W)
    out = np.full((len(alphas), W.shape[0]), np.nan)
    for r, a in enumerate(alphas):
        try:
            out[r] = alpharank(W, a, m, local)
        except ValueError:
            pass
    return out


# ------------------------------------------------------------------------------------------------
# Copeland and regret

def copeland(W) -> np.ndarray:
    """Copeland scores (Appendix C.3): `Σ_{j≠i} sign(W_ij − ½)`, a matchup within `1e-12` of ½
    counting as a draw (0)."""
    W = check_win_rates(W)
    d = W - 0.5
    c = np.where(d > _TIE_TOL, 1, np.where(d < -_TIE_TOL, -1, 0))
    np.fill_diagonal(c, 0)
    return c.sum(axis=1).astype(np.int64)


@dataclasses.dataclass(frozen=True)
class RegretResult:
    """`matrix[i, j] = max_k W_kj − W_ij` (eq. C.9; the diagonal is not used), `average` (C.10)
    and `worst` (C.11) over the opponents `j ≠ i`, and `best_response[j]`, the agent `k` with the
    highest win rate against `j` (the first on ties)."""

    matrix: np.ndarray
    average: np.ndarray
    worst: np.ndarray
    best_response: np.ndarray


def regret(W) -> RegretResult:
    """Average and worst-case regret (Appendix C.4). The pool's best response to `j` is taken
    over every agent `k` as in eq. (C.9), `j` itself included with its diagonal ½ (a mirror match),
    so against an agent that beats everyone the benchmark is a draw."""
    W = check_win_rates(W)
    n = W.shape[0]
    best = W.max(axis=0)
    R = best[None, :] - W
    off = ~np.eye(n, dtype=bool)
    if n < 2:
        z = np.zeros(n)
        return RegretResult(matrix=R, average=z, worst=z, best_response=np.argmax(W, axis=0))
    avg = np.where(off, R, 0.0).sum(axis=1) / (n - 1)
    worst = np.where(off, R, -np.inf).max(axis=1)
    return RegretResult(matrix=R, average=avg, worst=worst, best_response=np.argmax(W, axis=0))


def all_metrics(W, agents: Sequence[str], alpha: float = DEFAULT_ALPHA, m: int = DEFAULT_M,
                alphas: Sequence[float] = DEFAULT_ALPHA_SWEEP) -> dict:
    """Every metric of one win-rate matrix as a JSON-ready dict (lists, floats, agent names)."""
    W = check_win_rates(W)
    if len(agents) != W.shape[0]:
        raise ValueError(f"all_metrics: {len(agents)} agent names for a {W.shape} matrix")
    nash = nash_averaging(W)
    reg = regret(W)
    sweep = alpharank_sweep(W, alphas, m)
    return {
        "agents": list(agents),
        "win_rate_matrix": W.tolist(),
        "overall_win_rate": overall_win_rate(W).tolist(),
        "nash": {"scores": nash.scores.tolist(), "weights": nash.weights.tolist(),
                 "row_weights": nash.row_weights.tolist(), "value": nash.value},
        "alpharank": {"alpha": alpha, "m": m, "pi": alpharank(W, alpha, m).tolist()},
        "alpharank_sweep": {"m": m, "alphas": list(map(float, alphas)),
                            "pi": [[None if np.isnan(v) else float(v) for v in row]
                                   for row in sweep]},
        "copeland": copeland(W).tolist(),
        "regret": {"average": reg.average.tolist(), "worst": reg.worst.tolist(),
                   "best_response": [agents[k] for k in reg.best_response]},
    }

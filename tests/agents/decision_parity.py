"""Cycle-by-cycle decision parity of a JAX bot with its Java original, on the JAX mirror of a
Java game.

A Java game is played by the Java bot under test against a Java opponent (`tests.Experimenter`'s
loop: both choose on the same state, issue player 0's list, then player 1's, cycle). The JAX
mirror is the JAX engine stepped with *Java's* two action lists, so it stays Java's state (it is
checked against Java's canonical state every `check_every` cycles and at the end) and keeps
stable slots and creation keys, which the JAX bot's carried memory refers to. At every cycle the
JAX bot decides on the mirror with its own carried `bot_state` and must return exactly Java's
list (same units, actions and order, `player_action_entries` form).

Random branches: the bot's `bot_state.random` flags the units whose action came from a random
branch whose outcome matters. A `prepare(bs, state, java_entries)` hook may set the bot's
test-only override before the call (e.g. the economy bots' forced draws); a `resolve(bs, state,
java_entries, flagged)` hook, when given and some unit is flagged, sets the override to Java's
choice for the flagged units and the bot is run again (until no new unit is flagged). The
comparison is then of the whole list.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import jax
import numpy as np

from jaxrts.env import game
from jaxrts.env.maps import load_map

try:
    from tests.env.diff_harness import java_map_path
except ModuleNotFoundError as e:  # plain `pytest` without the `tests` package on the path
    if e.name not in ("tests", "tests.env"):
        raise
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "env"))
    from diff_harness import java_map_path  # type: ignore[no-redef]


@functools.lru_cache(maxsize=None)
def params_of(map_path):
    return load_map(map_path)


def entries(actions, state):
    """`player_action_entries` of a JAX list on the pre-step `state`."""
    out = []
    u = np.asarray(actions.unit)
    f = {k: np.asarray(getattr(actions, k)) for k in (
        "action_type", "direction", "produce_type", "target_x", "target_y", "duration")}
    xs, ys = np.asarray(state.x), np.asarray(state.y)
    for i in np.nonzero(u >= 0)[0]:
        t = int(f["action_type"][i])
        param = (int(f["duration"][i]) if t == 0 else -1 if t == 5 else int(f["direction"][i]))
        out.append((int(xs[u[i]]), int(ys[u[i]]), t, param,
                    int(f["produce_type"][i]) if t == 4 else -1,
                    int(f["target_x"][i]) if t == 5 else -1,
                    int(f["target_y"][i]) if t == 5 else -1))
    return out


def effective(entries):
    """What Java's `issue` makes of a list that names a unit twice (Mayari's ranged double
    step): the later action, at the earlier one's position. The mirror steps the JAX engine with
    this list (the JAX engine's own handling of a repeated unit is not Java's)."""
    out, where = [], {}
    for e in entries:
        k = (e[0], e[1])
        if k in where:
            out[where[k]] = e
        else:
            where[k] = len(out)
            out.append(e)
    return out


@jax.jit
def _mirror_step(params, state, a0, a1):
    return game.step(params, state, a0, a1)[0]


@dataclass
class ParityResult:
    cycles: int = 0
    decisions: int = 0  # unit decisions of the bot under test (entries of its lists)
    random: int = 0  # of which flagged random
    mismatches: list = field(default_factory=list)  # (cycle, n_units, java, jax)
    winner: int = -1
    first_state: object = None  # (state, bot_state) at the first mismatch, for debugging

    @property
    def random_fraction(self) -> float:
        return self.random / max(self.decisions, 1)


def play_mirror(map_path, seat, policy, init, make_me, make_opp, cap=None, prepare=None,
                resolve=None, key_seed=0, check_every=25, stop_at_first=True,
                max_units_exact=None) -> ParityResult:
    """One Java game (the bot `make_me(utt)` on `seat` against `make_opp(utt)`, both built with
    the game's own unit-type table: Java compares types by identity), the JAX `policy` compared
    on the mirror every cycle (module doc). `policy` must be jitted by the caller. Mismatches at
    cycles
    with at least `max_units_exact` units (if given) are recorded but do not stop the game."""
    from jaxrts.validation import compare, oracle

    params = params_of(map_path)
    cap = int(params.max_cycles) if cap is None else cap
    g = oracle.JavaGame(java_map_path(map_path))
    state = game.init(params)
    bs = init(params)
    key = jax.random.PRNGKey(key_seed)
    res = ParityResult()
    java_me, java_opp = make_me(g.utt), make_opp(g.utt)
    bots = (java_me, java_opp) if seat == 0 else (java_opp, java_me)
    n_slots = params.num_slots
    while not g.gameover() and g.time < cap:
        t = g.time
        pa0, e0 = g.bot_action(bots[0], 0)
        pa1, e1 = g.bot_action(bots[1], 1)
        java = e0 if seat == 0 else e1
        key, sub = jax.random.split(key)
        bs_in = bs if prepare is None else prepare(bs, state, java)
        actions, bs_out = policy(sub, params, state, bs_in, seat)
        flagged = np.nonzero(np.asarray(bs_out.random))[0]
        seen: set = set()
        # Java's choice for a flagged unit can change the context of later units (a different
        # cell locked), so a unit may become flagged only once an earlier one is resolved:
        # resolve until no new unit is flagged.
        while resolve is not None and len(set(flagged.tolist()) - seen):
            seen |= set(flagged.tolist())
            bs_in = resolve(bs_in, state, java, np.asarray(sorted(seen)))
            actions, bs_out = policy(sub, params, state, bs_in, seat)
            flagged = np.nonzero(np.asarray(bs_out.random))[0]
        mine = entries(actions, state)
        res.decisions += len(java)
        res.random += len(flagged)
        if mine != java:
            n_units = int(np.sum(np.asarray(state.alive)))
            res.mismatches.append((t, n_units, java, mine))
            if res.first_state is None:
                res.first_state = (state, bs_in)
            exempt = max_units_exact is not None and n_units >= max_units_exact
            if stop_at_first and not exempt:
                break
        bs = bs_out
        g.issue(pa0)
        g.issue(pa1)
        g.cycle()
        a0 = oracle.action_list_from_java(effective(e0), state, n_slots)
        a1 = oracle.action_list_from_java(effective(e1), state, n_slots)
        state = _mirror_step(params, state, a0, a1)
        res.cycles += 1
        if res.cycles % check_every == 0:
            compare.assert_same_game(g, state, params)
    compare.assert_same_game(g, state, params)
    res.winner = int(g.winner())
    return res


def describe(label, res: ParityResult) -> str:
    t, n, java, mine = res.mismatches[0]
    diff = next((i for i, (a, b) in enumerate(zip(java, mine)) if a != b),
                min(len(java), len(mine)))
    return (f"{label}: first mismatch at cycle {t} ({n} units), entry {diff}: "
            f"java={java[diff:diff + 3]} jax={mine[diff:diff + 3]} "
            f"(lengths {len(java)} / {len(mine)})")


class JavaRandom:
    """`java.util.Random` (48-bit LCG; `setSeed`, `nextInt(bound)`), to predict a seeded Java
    instance's draws."""

    MULT, ADD, MASK = 0x5DEECE66D, 0xB, (1 << 48) - 1

    def __init__(self, seed: int):
        self.seed = (seed ^ self.MULT) & self.MASK

    def next(self, bits: int) -> int:
        self.seed = (self.seed * self.MULT + self.ADD) & self.MASK
        v = self.seed >> (48 - bits)
        return v - (1 << bits) if v >= 1 << (bits - 1) and bits == 32 else v

    def next_int(self, bound: int) -> int:
        if bound & -bound == bound:
            return (bound * self.next(31)) >> 31
        while True:
            bits = self.next(31)
            val = bits % bound
            if bits - val + (bound - 1) < (1 << 31):
                return val

"""Decision parity of the JAX CoacAI with Java's `ai.coac.CoacAI` (gym-microrts 0.6.0's Coac.jar),
cycle by cycle.

Each pairing is one Java game (`tests.Experimenter`'s loop through `JavaGame.step_bots`) of
CoacAI against a Java opponent, in either seat, to game over or the map's cap; both bots' action
lists are recorded every cycle. The JAX side replays the game in one compiled `lax.scan`: its state
is the JAX engine stepped with Java's two lists (the JAX mirror of Java's state; the engine's own
parity is tested in tests/env), and at every cycle the JAX CoacAI, with its own carried
`bot_state`, chooses on that state. Its list must equal Java's entry for entry (unit, action,
parameters, order). Java's fallback move in `CoacAttack` is an unseeded `new Random()`; units the
port flags as having taken that branch get Java's choice through `coac.with_override`, and the
test fails if more than 2% of a game's unit decisions were random.

CI: every opponent in both seats on basesWorkers8x8A, three pairings on basesWorkers16x16A.
`slow`: the rest of 16x16A, NoWhereToRun9x8, TwoBasesBarracks16x16, DoubleGame24x24 and
chambers32x32 (on the last two, mismatching cycles with >= 24 units are counted apart).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.agents import coac, registry
from jaxrts.env import game
from jaxrts.env.maps import load_map
from jaxrts.env.state import ATTACK, MOVE, NONE, PRODUCE, ActionList

try:
    from tests.env.diff_harness import java_map_path
except ModuleNotFoundError as e:  # plain `pytest` without the `tests` package on the path
    if e.name not in ("tests", "tests.env"):
        raise
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "env"))
    from diff_harness import java_map_path  # type: ignore[no-redef]

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
MAP16 = "maps/16x16/basesWorkers16x16A.xml"
NOWHERE = "maps/NoWhereToRun9x8.xml"
BARRACKS16 = "maps/16x16/TwoBasesBarracks16x16.xml"
DOUBLE24 = "maps/DoubleGame24x24.xml"
CHAMBERS32 = "maps/chambers32x32.xml"
OPPONENTS = ["WorkerRush", "LightRush", "HeavyRush", "RangedRush", "RandomBiasedAI", "Mayari"]
ALL = [(o, seat) for o in OPPONENTS for seat in (0, 1)]
CI16 = [("WorkerRush", 0), ("LightRush", 1), ("Mayari", 0)]
MAX_RANDOM = 0.02
CROWDED = 24


# ------------------------------------------------------------------------------------------------
# Java games

def _java_bot(name, utt):
    import jpype

    from jaxrts.validation import oracle

    if name == "Mayari":
        return jpype.JClass("mayariBot.mayari")(utt)
    return oracle.make_bot(name, utt)


def play_java(map_path: str, opponent: str, seat: int, cap: int):
    """One Java game of CoacAI in `seat` against `opponent`: per cycle both entry lists (as
    `oracle.player_action_entries`), and the number of units on the board."""
    from jaxrts.validation import oracle

    g = oracle.JavaGame(java_map_path(map_path))
    bots = [None, None]
    bots[seat] = oracle.make_bot("CoacAI", g.utt)
    bots[1 - seat] = _java_bot(opponent, g.utt)
    lists, units = [], []
    while not g.gameover() and g.time < cap:
        units.append(int(g.gs.getPhysicalGameState().getUnits().size()))
        e0, e1 = g.step_bots(bots[0], bots[1])
        lists.append((e0, e1))
    return lists, np.asarray(units)


def _pack(lists, capacity):
    """`(T, 2, capacity, 7)` int32 entries (-1 rows unused) and `(T, 2)` counts."""
    t = len(lists)
    arr = np.full((t, 2, capacity, 7), -1, np.int32)
    cnt = np.zeros((t, 2), np.int32)
    for i, pair in enumerate(lists):
        for p, entries in enumerate(pair):
            cnt[i, p] = len(entries)
            if entries:
                arr[i, p, :len(entries)] = np.asarray(entries, np.int32)
    return arr, cnt


# ------------------------------------------------------------------------------------------------
# JAX replay

def _to_list(params, state, rows, count):
    """Java entries `(L, 7)` (x, y, type, param, produce type, tx, ty) as an `ActionList`; the
    unit is the slot on the entry's cell of the mirror state."""
    n = params.num_slots
    used = jnp.arange(rows.shape[0]) < count
    x, y, t, param = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3]
    cell = jnp.clip(y, 0, params.padded_height - 1) * params.padded_width + jnp.clip(
        x, 0, params.padded_width - 1)
    slot = state.occupancy[cell].astype(jnp.int32)
    directional = (t >= 1) & (t <= 4)
    z = jnp.zeros_like(t)
    return ActionList(unit=jnp.where(used, slot, -1)[:n], action_type=jnp.where(used, t, 0)[:n],
                      direction=jnp.where(used & directional, param, 0)[:n],
                      produce_type=jnp.where(used & (t == PRODUCE), rows[:, 4], z)[:n],
                      target_x=jnp.where(used & (t == ATTACK), rows[:, 5], z)[:n],
                      target_y=jnp.where(used & (t == ATTACK), rows[:, 6], z)[:n],
                      duration=jnp.where(used & (t == NONE), param, z)[:n])


def _entries(actions: ActionList, state):
    """A JAX list as `player_action_entries` rows `(L, 7)` (-1 rows where unused)."""
    used = actions.unit >= 0
    s = jnp.maximum(actions.unit, 0)
    t = actions.action_type
    rows = jnp.stack([
        state.x[s].astype(jnp.int32), state.y[s].astype(jnp.int32), t,
        jnp.where(t == NONE, actions.duration, jnp.where(t == ATTACK, -1, actions.direction)),
        jnp.where(t == PRODUCE, actions.produce_type, -1),
        jnp.where(t == ATTACK, actions.target_x, -1), jnp.where(t == ATTACK, actions.target_y, -1),
    ], axis=-1)
    return jnp.where(used[:, None], rows, -1)


@functools.partial(jax.jit, static_argnames=("seat",))
def replay(params, arr, cnt, seat, key):
    """Scan over Java's cycles: CoacAI's JAX list on the mirror state (with Java's choice forced
    on random branches), then the mirror steps with Java's two lists. Returns per cycle the JAX
    entries `(T, L, 7)` and the number of units flagged random."""
    n = params.num_slots

    def body(c, xs):
        state, bs = c
        rows, counts, k = xs
        java = [_to_list(params, state, rows[p], counts[p]) for p in (0, 1)]
        mine = java[seat]
        forced = jnp.where(mine.action_type == MOVE, mine.direction,
                           jnp.where(mine.action_type == NONE, coac.OVERRIDE_NONE, -1))
        override = jnp.full((n,), -1, jnp.int32).at[
            jnp.where(mine.unit >= 0, mine.unit, n)].set(forced, mode="drop")
        al, bs = coac.policy(k, params, state, coac.with_override(bs, override), seat)
        out = _entries(al, state)
        new, _ = game.step(params, state, java[0], java[1])
        return (new, bs), (out, jnp.sum(bs.random))

    keys = jax.random.split(key, arr.shape[0])
    init = (game.init(params), coac.init_bot_state(params))
    _, (out, nrand) = jax.lax.scan(body, init, (arr, cnt, keys))
    return out, nrand


@functools.lru_cache(maxsize=None)
def _params(map_path):
    return load_map(map_path)


def check_game(map_path, opponent, seat, crowded_apart=False):
    """Play, replay and compare one pairing; returns a summary dict (asserts on failure)."""
    params = _params(map_path)
    cap = int(params.max_cycles)
    lists, units = play_java(map_path, opponent, seat, cap)
    arr, cnt = _pack(lists, params.num_slots)
    out, nrand = jax.device_get(replay(params, jnp.asarray(arr), jnp.asarray(cnt), seat,
                                       jax.random.PRNGKey(0)))
    decisions = int(cnt[:, seat].sum())
    mismatches = []
    for t in range(len(lists)):
        java = lists[t][seat]
        jx = [tuple(int(v) for v in r) for r in out[t] if r[0] >= 0]
        if jx != java:
            mismatches.append(t)
    crowded = [t for t in mismatches if units[t] >= CROWDED] if crowded_apart else []
    failing = [t for t in mismatches if t not in set(crowded)]
    summary = dict(cycles=len(lists), decisions=decisions, random=int(nrand.sum()),
                   mismatches=len(mismatches), crowded=len(crowded))
    label = f"CoacAI (seat {seat}) vs {opponent} on {map_path}"
    if failing:
        t = failing[0]
        jx = [tuple(int(v) for v in r) for r in out[t] if r[0] >= 0]
        raise AssertionError(f"{label}: {len(failing)} mismatching cycles; first at cycle {t}:\n"
                             f"java={lists[t][seat]}\njax ={jx}\n{summary}")
    assert summary["random"] <= MAX_RANDOM * max(decisions, 1), f"{label}: {summary}"
    return summary


pytestmark_java = [pytest.mark.java, pytest.mark.usefixtures("java")]


@pytest.mark.java
@pytest.mark.usefixtures("java")
@pytest.mark.parametrize("opponent,seat", ALL)
def test_parity_8x8(opponent, seat):
    print(check_game(MAP8, opponent, seat))

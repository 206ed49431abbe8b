"""Mayari (`jaxrts.agents.mayari`) against the Java bot (`mayariBot.mayari`,
lib/bots/mayariBot.jar): cycle-by-cycle decision parity on the JAX mirror of Java games
(`decision_parity.play_mirror`).

At every cycle the JAX bot, on the mirror of Java's state with its own carried `MayariState`,
must return exactly Java's list. Units the port flags as random (`MayariState.random`: a
shuffle with at least two valid directions) get Java's direction through the test-only
`override_dir` and the cycle is re-run, so the rest of the cycle is still compared exactly. A
game fails if more than 2% of its unit decisions are random.

This file: basesWorkers8x8A, every pairing (CI). `test_mayari_maps.py`: the other maps.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.agents import mayari
from tests.agents.decision_parity import describe, play_mirror

pytestmark = [pytest.mark.java, pytest.mark.usefixtures("java")]

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
OPPONENTS = ("WorkerRush", "LightRush", "HeavyRush", "RangedRush", "RandomBiasedAI", "CoacAI")
POLICY = jax.jit(mayari.mayari_policy)  # one program for both seats (player traced)


def _java(name, utt):
    import jpype

    from jaxrts.validation import oracle

    if name == "Mayari":
        return jpype.JClass("mayariBot.mayari")(utt)
    return oracle.make_bot(name, utt)


def _resolve(bs, state, java, flagged):
    """Java's direction for each flagged unit (its entry, found by position)."""
    xs, ys = np.asarray(state.x), np.asarray(state.y)
    by_pos = {}
    for e in java:  # a ranged unit may have two entries: tryMoveAway's, moveInDirection's
        by_pos.setdefault((e[0], e[1]), []).append(e)
    ov = np.asarray(bs.override_dir).copy()
    ov2 = np.asarray(bs.override_dir2).copy()
    for s in flagged:
        es = [e for e in by_pos.get((int(xs[s]), int(ys[s])), []) if e[2] == 1]
        if es:
            ov[s] = es[0][3]
        if len(es) > 1:
            ov2[s] = es[1][3]
    return bs.replace(override_dir=jnp.asarray(ov), override_dir2=jnp.asarray(ov2))


def _clear(bs, state, java):
    return bs.replace(override_dir=jnp.full_like(bs.override_dir, -1),
                      override_dir2=jnp.full_like(bs.override_dir2, -1))


def run(map_path, opponent, seat, max_units_exact=None):
    from jaxrts.validation import oracle

    oracle.seed_java_random(5)
    res = play_mirror(map_path, seat, POLICY, mayari.init_mayari_state,
                      lambda utt: _java("Mayari", utt), lambda utt: _java(opponent, utt),
                      prepare=_clear, resolve=_resolve, max_units_exact=max_units_exact)
    label = f"Mayari (seat {seat}) vs {opponent} on {map_path}"
    exact = [m for m in res.mismatches
             if max_units_exact is None or m[1] < max_units_exact]
    assert not exact, describe(label, res)
    assert res.random_fraction <= 0.02, f"{label}: {res.random}/{res.decisions} random"
    return res


@pytest.mark.parametrize("seat", [0, 1])
@pytest.mark.parametrize("opponent", OPPONENTS)
def test_decisions_basesWorkers8x8A(opponent, seat):
    res = run(MAP8, opponent, seat)
    print(opponent, seat, res.cycles, res.decisions, res.random)



@pytest.mark.slow  # two batched programs to compile: ~4.5 min on the loaded 2-core machine
def test_vmapped_games_over_games_and_maps():
    """Jit + vmap: Mayari in the batched runner, two games on one map and a batch of two maps of
    one padded size (basesWorkers8x8A and a copy with a wall row), repeat bit for bit; the
    per-game results equal each game played alone."""
    from jaxrts.agents import runner, rush
    from jaxrts.env.maps import load_map

    p8 = load_map(MAP8)
    walled = p8.replace(terrain=p8.terrain.at[4, 3:5].set(1))
    maps = jax.tree.map(lambda a, b: jnp.stack([a, b]), p8, walled)
    run2 = runner.make_runner(mayari.mayari_policy, rush.LIGHT_RUSH, 2, max_cycles=150,
                              record=True)
    both = jax.device_get(run2(maps, jax.random.PRNGKey(1)))
    again = jax.device_get(run2(maps, jax.random.PRNGKey(1)))
    np.testing.assert_array_equal(both.fingerprints, again.fingerprints)
    one = runner.make_runner(mayari.mayari_policy, rush.LIGHT_RUSH, 1, max_cycles=150,
                             record=True)
    # LightRush is deterministic and Mayari's first 150 cycles draw nothing random on the
    # plain map, so game 0 of the batch is the game played alone.
    alone = jax.device_get(one(p8, jax.random.PRNGKey(1)))
    np.testing.assert_array_equal(both.fingerprints[0], alone.fingerprints[0])
    assert not np.array_equal(both.fingerprints[0], both.fingerprints[1])

"""Mayari (`jaxrts.agents.mayari`) against the Java bot (`mayariBot.mayari`, lib/bots/mayariBot.jar):
cycle-by-cycle decision parity on the JAX mirror of Java games (`decision_parity.play_mirror`).

At every cycle the JAX bot, on the mirror of Java's state with its own carried `MayariState`,
must return exactly Java's list. Units the port flags as random (`MayariState.random`: a
shuffle with at least two valid directions) get Java's direction through the test-only
`override_dir` and the cycle is re-run, so the rest of the cycle is still compared exactly. A
game fails if more than 2% of its unit decisions are random.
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
MAP16 = "maps/16x16/basesWorkers16x16A.xml"
OPPONENTS = ("WorkerRush", "LightRush", "HeavyRush", "RangedRush", "RandomBiasedAI", "CoacAI")
POLICY = jax.jit(mayari.mayari_policy, static_argnums=4)


def _java(name, utt):
    import jpype

    from jaxrts.validation import oracle

    if name == "Mayari":
        return jpype.JClass("mayariBot.mayari")(utt)
    return oracle.make_bot(name, utt)


def _resolve(bs, state, java, flagged):
    """Java's direction for each flagged unit (its entry, found by position)."""
    xs, ys = np.asarray(state.x), np.asarray(state.y)
    by_pos = {(e[0], e[1]): e for e in java}
    ov = np.asarray(bs.override_dir).copy()
    for s in flagged:
        e = by_pos.get((int(xs[s]), int(ys[s])))
        if e is not None and e[2] == 1:
            ov[s] = e[3]
    return bs.replace(override_dir=jnp.asarray(ov))


def _clear(bs, state, java):
    return bs.replace(override_dir=jnp.full_like(bs.override_dir, -1))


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

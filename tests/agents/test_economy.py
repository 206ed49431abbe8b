"""SimpleEconomyRush and EconomyRush (`jaxrts.agents.economy`) against the Java bots of
gym-microrts 0.6.0.

- Decision parity (`decision_parity.play_mirror`): Java games of each economy bot against rush
  bots, RandomBiasedAI and each other, both seats; at every cycle the JAX bot on the JAX mirror of
  Java's state, with its own carried memory, returns exactly Java's list. Java's instance
  `Random r` is seeded and its `nextInt(3)` draws are predicted in Python (`JavaRandom`), then
  fed to the JAX bot through its test-only `forced` draw; the draw count per cycle (one per free
  barracks that reaches the draw) is computed from the state independently of the bot.
- The draw itself: uniform over Light / Ranged / Heavy from the key, flagged random only when
  its outcome changes the order.
- Whole games in the JAX runner (jit + vmap) repeat bit for bit for the same key.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.agents import economy, rush
from jaxrts.env.units import BARRACKS, HEAVY, LIGHT, RANGED
from tests.agents.decision_parity import (JavaRandom, describe, params_of, play_mirror)

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
MAP16 = "maps/16x16/basesWorkers16x16A.xml"
NAMES = ("SimpleEconomyRush", "EconomyRush")
POLICY = {"SimpleEconomyRush": economy.simple_economy_rush, "EconomyRush": economy.economy_rush}
JIT = {k: jax.jit(v) for k, v in POLICY.items()}  # player traced: one program per bot
OPPONENTS = ("WorkerRush", "LightRush", "HeavyRush", "RangedRush", "RandomBiasedAI")


def _java_bot(name, utt, seed):
    """The Java bot, with an instance `Random r` (the economy bots) reseeded."""
    from jaxrts.validation import oracle

    bot = oracle.make_bot(name, utt) if name != "SimpleEconomyRush" else \
        __import__("jpype").JClass("ai.abstraction.SimpleEconomyRush")(utt)
    if name in NAMES:
        f = bot.getClass().getDeclaredField("r")
        f.setAccessible(True)
        f.get(bot).setSeed(seed)
    return bot


def _forced_draws(name, seat, rng: JavaRandom):
    """`prepare` hook: Java's draws of this cycle, one per free own barracks (unit order) that
    reaches `r.nextInt(3)`, predicted from the seeded generator."""
    economy_rush = name == "EconomyRush"

    def prepare(bs, state, _java):
        alive = np.asarray(state.alive)
        ut = np.asarray(state.unit_type)
        owner = np.asarray(state.owner)
        busy = np.asarray(state.busy)
        ckey = np.asarray(state.creation_key)
        all_three = all(np.any(alive & (ut == t)) for t in (LIGHT, RANGED, HEAVY))
        stock = int(np.asarray(state.player_resources)[seat])
        draws = all_three and (not economy_rush or stock >= 10)
        forced = np.full(alive.shape, -1, np.int32)
        if draws:
            free = np.nonzero(alive & (ut == BARRACKS) & (owner == seat) & ~busy)[0]
            for s in free[np.argsort(ckey[free])]:
                forced[s] = rng.next_int(3)
        return bs.replace(forced=jnp.asarray(forced))

    return prepare


def _run(map_path, name, opponent, seat, seed=7):
    from jaxrts.validation import oracle

    params = params_of(map_path)
    oracle.seed_java_random(seed)
    res = play_mirror(map_path, seat, JIT[name], economy.init_econ_state,
                      lambda utt: _java_bot(name, utt, seed),
                      lambda utt: _java_bot(opponent, utt, seed + 1),
                      prepare=_forced_draws(name, seat, JavaRandom(seed)))
    label = f"{name} (seat {seat}) vs {opponent} on {map_path}"
    assert not res.mismatches, describe(label, res)
    assert res.cycles > 0
    return res


ALL_8 = [(n, o, s) for n in NAMES for o in OPPONENTS + ("EconomyRush",) for s in (0, 1)
         if not (n == "EconomyRush" and o == "EconomyRush" and s == 1)]
# CI: both bots, both seats, a game with draws (SimpleEconomyRush vs HeavyRush), RandomBiasedAI
# and the two economy bots against each other; the rest of the 8x8 matrix is `slow`.
CI_8 = [("SimpleEconomyRush", "HeavyRush", 0), ("EconomyRush", "RandomBiasedAI", 1),
        ("SimpleEconomyRush", "EconomyRush", 1), ("EconomyRush", "RangedRush", 0)]


@pytest.mark.java
@pytest.mark.usefixtures("java")
@pytest.mark.parametrize("name,opponent,seat", CI_8)
def test_decisions_basesWorkers8x8A(name, opponent, seat):
    res = _run(MAP8, name, opponent, seat)
    print(name, opponent, seat, res.cycles, res.decisions, res.random)


@pytest.mark.slow
@pytest.mark.java
@pytest.mark.usefixtures("java")
@pytest.mark.parametrize("name,opponent,seat", [p for p in ALL_8 if p not in CI_8])
def test_decisions_basesWorkers8x8A_rest(name, opponent, seat):
    _run(MAP8, name, opponent, seat)


@pytest.mark.slow
@pytest.mark.java
@pytest.mark.usefixtures("java")
@pytest.mark.parametrize("name,opponent,seat", [
    ("EconomyRush", "LightRush", 0), ("SimpleEconomyRush", "WorkerRush", 1),
    ("EconomyRush", "SimpleEconomyRush", 1)])
def test_decisions_basesWorkers16x16A(name, opponent, seat):
    _run(MAP16, name, opponent, seat)


@pytest.mark.java
@pytest.mark.usefixtures("java")
def test_java_random_emulation_matches_jvm():
    import jpype

    for seed in (0, 7, 123456789, -5):
        jr = jpype.JClass("java.util.Random")(seed)
        pr = JavaRandom(seed)
        for bound in (3, 10, 16, 1 << 30, 1000000007):
            assert [int(jr.nextInt(bound)) for _ in range(50)] == [
                pr.next_int(bound) for _ in range(50)]


def _all_three_state(stock, economy_rush):
    """A state with a free own barracks, one Light, Ranged and Heavy on the board."""
    from jaxrts.validation import oracle
    from tests.agents.test_random_bots import _unit

    units = [_unit("Base", 0, 1, 1), _unit("Barracks", 0, 4, 4), _unit("Light", 0, 2, 5),
             _unit("Ranged", 1, 6, 2), _unit("Heavy", 1, 6, 6), _unit("Base", 1, 7, 7)]
    canon = {"time": 0, "resources": [stock, 0], "units": units, "assignment_order": []}
    params = params_of(MAP8)
    return params, oracle.canonical_to_jax_state(canon, params)


@pytest.mark.parametrize("name", NAMES)
def test_draw_is_uniform_and_flagged(name):
    """With all three types present (both players' units count), the barracks' product is drawn
    uniformly (chi-square, 3,000 keys) and flagged random; with too little stock for any outcome
    nothing is trained and nothing is flagged; a forced draw is obeyed."""
    from scipy.stats import chisquare

    econ = name == "EconomyRush"
    params, state = _all_three_state(20 if econ else 5, econ)
    policy = POLICY[name]
    bs = economy.init_econ_state(params)

    @jax.jit
    def run(keys, bs, state):
        return jax.vmap(lambda k: policy(k, params, state, bs, 0))(keys)

    keys = jax.random.split(jax.random.PRNGKey(3), 3000)
    actions, out = run(keys, bs, state)
    barracks = 1
    row = np.asarray(actions.unit) == barracks
    ptype = np.asarray(actions.produce_type)[row]
    atype = np.asarray(actions.action_type)[row]
    assert np.all(atype == 4), "the barracks must produce"
    counts = [int(np.sum(ptype == t)) for t in (LIGHT, RANGED, HEAVY)]
    assert chisquare(counts).pvalue > 1e-3, counts
    assert np.all(np.asarray(out.random)[:, barracks])
    assert not np.any(np.delete(np.asarray(out.random), barracks, axis=1))
    # Too poor for any outcome (Economy: stock < 10 + 2 but >= 10 still draws).
    _, poor = _all_three_state(11 if econ else 1, econ)
    actions, out = run(keys[:50], bs, poor)
    row = np.asarray(actions.unit) == barracks
    assert np.all(np.asarray(actions.action_type)[row] == 0)
    assert not np.any(np.asarray(out.random))
    # Forced draws.
    for d, t in enumerate((LIGHT, RANGED, HEAVY)):
        forced = bs.replace(forced=bs.forced.at[barracks].set(d))
        actions, _ = run(keys[:20], forced, state)
        row = np.asarray(actions.unit) == barracks
        assert np.all(np.asarray(actions.produce_type)[row] == t)


@pytest.mark.parametrize("name", NAMES)
def test_batched_games_repeat(name):
    """Jit + vmap: four games against LightRush in one batch play to the end without error and
    repeat bit for bit for the same key."""
    from jaxrts.agents import runner

    params = params_of(MAP8)
    key = jax.random.PRNGKey(11)
    run4 = runner.make_runner(POLICY[name], rush.LIGHT_RUSH, 4, max_cycles=600, record=True)
    r4 = jax.device_get(run4(params, key))
    again = jax.device_get(run4(params, key))
    np.testing.assert_array_equal(r4.fingerprints, again.fingerprints)
    assert int(np.min(r4.cycles)) > 0

"""Reward components and the military score (`jaxrts.env.rewards`).

Java 0.6.0's six reward functions (WinLoss with draw = -1, ResourceGather, ProduceWorker,
ProduceBuilding = base + barracks, Attack, ProduceCombatUnit = light + heavy + ranged) are
checked every cycle for both players on the twelve maps, in self-play and in bot envs (where
CANCEL_BOTH victims keep their reward), by `tests/env/test_masks.py::test_rl_interface_matches_java*`
(one lockstep game checks masks, planes and rewards). Here, without Java:

- `RewardConfig` validation and weights;
- the nine components against a numpy count over the engine's `StepInfo` trace, each produce
  type on its own (Java only has the sums), on random games with barracks;
- win/draw/loss for every outcome and both draw conventions, 0 on truncation;
- `gather="delivered"` against the workers' loads;
- the military score against a numpy reference.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

try:
    from tests.env import diff_harness as H
except ModuleNotFoundError as e:  # plain `pytest`: no `tests` package, but tests/env is on the path
    if e.name not in ("tests", "tests.env"):
        raise
    import diff_harness as H  # type: ignore[no-redef]

from jaxrts.env import game, masks as M, rewards as R
from jaxrts.env.state import ATTACK, HARVEST, PRODUCE, RETURN, AgentRows
from jaxrts.env.units import BARRACKS, BASE, HEAVY, LIGHT, RANGED, WORKER

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
BARRACKS16 = "maps/16x16/TwoBasesBarracks16x16.xml"


def test_config():
    c = R.RewardConfig()
    assert c.weights == R.DEFAULT_WEIGHTS and len(R.COMPONENT_NAMES) == 9
    assert dict(zip(R.COMPONENT_NAMES, c.weights)) == {
        "win_draw_loss": 10.0, "resource_gather": 1.0, "produce_worker": 1.0,
        "produce_base": 0.1, "produce_barracks": 0.1, "attack": 1.0, "produce_light": 4.0,
        "produce_heavy": 4.0, "produce_ranged": 4.0}  # thesis Table 7.4
    assert c.weight_vector().shape == (9,) and c.weight_vector().dtype == jnp.float32
    assert R.RewardConfig(weights=[1] * 9).weights == (1.0,) * 9
    with pytest.raises(ValueError, match="9 weights"):
        R.RewardConfig(weights=(1.0,) * 6)
    with pytest.raises(ValueError, match="gather"):
        R.RewardConfig(gather="harvested")
    with pytest.raises(ValueError, match="draw"):
        R.RewardConfig(draw=0.5)
    hash(R.RewardConfig(draw=-1.0))  # static (jit) argument


@functools.lru_cache(maxsize=None)
def _game(map_path, seed, cycles, config):
    """A random self-play game (rows uniform under the filtered masks): per step the pre-step
    state, the post-cycle state, the `StepInfo` and both players' components under `config`."""
    params = H.params_for(map_path)

    @jax.jit
    def step(key, state):
        k0, k1 = jax.random.split(key)
        rows = [M.random_valid_rows(k, *M.action_masks(params, state, p, filtered=True))
                for k, p in ((k0, 0), (k1, 1))]
        new, info = game.step(params, state, AgentRows(rows[0]), AgentRows(rows[1]))
        comps = jnp.stack([R.reward_components(params, state, new, info, p, config)
                           for p in (0, 1)])
        return new, info, comps

    state = H.INIT(params)
    key = jax.random.PRNGKey(seed)
    out = []
    for _ in range(cycles):
        key, k = jax.random.split(key)
        new, info, comps = step(k, state)
        out.append(jax.tree.map(np.asarray, (state, new, info, comps)))
        state = new if not bool(info.game_over) else H.INIT(params)
    return params, out


def test_components_count_the_issued_trace():
    """Every shaping component is a count over the acting units of the player in the engine's
    issued-action trace; each produce type separately; attacks only on occupied targets."""
    totals = np.zeros((2, 9))

    def exercised():  # gathering, attacks and the produce components, by both players
        return bool((totals[:, R.RESOURCE_GATHER] > 0).all()
                    and (totals[:, R.PRODUCE_WORKER] > 0).all()
                    and (totals[:, R.ATTACK_REWARD] > 0).all()
                    and totals[:, [R.PRODUCE_LIGHT, R.PRODUCE_HEAVY, R.PRODUCE_RANGED]].sum() > 0)

    # Random games reach these events by chance (a game whose workers both start a barracks
    # at once idles for 200 cycles), so further seeds are played until they have all occurred;
    # every game played is checked.
    for seed in range(4):
        for map_path, cycles in ((MAP8, 300), (BARRACKS16, 500)):
            params, steps = _game(map_path, seed, cycles, R.RewardConfig())
            _check_counts(params, steps, totals)
        if exercised():
            break
    print(dict(zip(R.COMPONENT_NAMES, totals.T.tolist())))
    assert exercised(), totals


def _check_counts(params, steps, totals):
    produced = {R.PRODUCE_WORKER: WORKER, R.PRODUCE_BASE: BASE, R.PRODUCE_BARRACKS: BARRACKS,
                R.PRODUCE_LIGHT: LIGHT, R.PRODUCE_HEAVY: HEAVY, R.PRODUCE_RANGED: RANGED}
    for prev, new, info, comps in steps:
        for p in (0, 1):
            mine = prev.owner == p
            t, pt = info.issued_type, info.issued_produce_type
            exp = np.zeros(9)
            exp[R.RESOURCE_GATHER] = np.sum(mine & ((t == HARVEST) | (t == RETURN)))
            for k, ut in produced.items():
                exp[k] = np.sum(mine & (t == PRODUCE) & (pt == ut))
            occupied = [prev.occupancy[y * params.padded_width + x] >= 0
                        if 0 <= x < int(params.width) and 0 <= y < int(params.height) else False
                        for x, y in zip(info.issued_target_x, info.issued_target_y)]
            exp[R.ATTACK_REWARD] = np.sum(mine & (t == ATTACK) & np.array(occupied))
            if info.game_over:
                exp[R.WIN_DRAW_LOSS] = 1 if info.winner == p else (-1 if info.winner == 1 - p else 0)
            assert np.array_equal(comps[p], exp), (int(prev.time), p, comps[p], exp)
            totals[p] += comps[p]


@pytest.mark.parametrize("draw", [0.0, -1.0])
def test_win_draw_loss(draw):
    params = H.params_for(MAP8)
    state = H.INIT(params)
    zeros = AgentRows(jnp.zeros((params.padded_height * params.padded_width, 7), jnp.int32))
    new, info = game.step(params, state, zeros, zeros)
    config = R.RewardConfig(draw=draw)

    def wdl(over, winner, p, truncated=False):
        i = info.replace(game_over=jnp.asarray(over), terminated=jnp.asarray(over),
                         truncated=jnp.asarray(truncated), winner=jnp.asarray(winner, jnp.int8))
        return float(R.reward_components(params, state, new, i, p, config)[R.WIN_DRAW_LOSS])

    assert wdl(True, 0, 0) == 1.0 and wdl(True, 0, 1) == -1.0
    assert wdl(True, 1, 1) == 1.0 and wdl(True, 1, 0) == -1.0
    assert wdl(True, -1, 0) == draw and wdl(True, -1, 1) == draw
    assert wdl(False, -1, 0, truncated=True) == 0.0 and wdl(False, -1, 1) == 0.0
    # The scalar reward of a win is the weight.
    i = info.replace(game_over=jnp.asarray(True), winner=jnp.asarray(0, jnp.int8))
    r = R.reward_components(params, state, new, i, 0, config) @ config.weight_vector()
    assert float(r) == pytest.approx(10.0)


def test_delivered_counts_resources_reaching_a_base():
    """`gather="delivered"`: each step, the loads of the player's workers that were emptied by
    a RETURN this cycle (the workers that emptied their load and are alive after it), on steps
    where none of the player's units died (a dying worker's load is lost, not delivered)."""
    config = R.RewardConfig(gather="delivered")
    params, steps = _game(MAP8, 4, 400, config)
    checked = total = 0
    for prev, new, info, comps in steps:
        for p in (0, 1):
            mine = (prev.owner == p) & prev.alive
            if (mine & ~new.alive).any() or info.game_over:
                continue
            emptied = mine & (prev.resources > 0) & (new.resources == 0) & new.alive
            emptied &= prev.busy & (prev.action_type == RETURN)
            exp = float(np.sum(np.where(emptied, prev.resources, 0)))
            assert comps[p][R.RESOURCE_GATHER] == exp, (int(prev.time), p)
            checked += 1
            total += exp
    assert checked > 100 and total > 0
    # The issued count and the delivered count differ (harvests and returns are both counted).
    _, issued = _game(MAP8, 4, 400, R.RewardConfig())
    a = sum(c[:, R.RESOURCE_GATHER].sum() for *_, c in issued)
    b = sum(c[:, R.RESOURCE_GATHER].sum() for *_, c in steps)
    assert a > b > 0


def _military_reference(params, s, p):
    cost, hp = np.asarray(params.utt.cost), np.asarray(params.utt.hp)
    score = [0.0, 0.0]
    for i in np.flatnonzero(s.alive):
        if s.owner[i] in (0, 1):
            t = s.unit_type[i]
            score[s.owner[i]] += cost[t] * (1 + s.hp[i] / hp[t])
    own, opp = score[p], score[1 - p]
    return (own - opp) / (own + opp + 1)


def test_military_score():
    params, steps = _game(BARRACKS16, 2, 300, R.RewardConfig())
    fn = jax.jit(lambda s, p: R.military_score(params, s, p))
    # The symmetric start: equal armies.
    assert float(fn(H.INIT(params), 0)) == 0.0
    nonzero = 0
    for _, new, _, _ in steps[::10]:
        s = jax.tree.map(jnp.asarray, new)
        for p in (0, 1):
            v = float(fn(s, p))
            assert v == pytest.approx(_military_reference(params, new, p), abs=1e-6)
            assert -1 < v < 1
            nonzero += v != 0
        assert float(fn(s, 0)) == pytest.approx(-float(fn(s, 1)), abs=1e-6)
    assert nonzero > 0

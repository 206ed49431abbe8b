"""The compiled PPO iteration: seeds vmapped in one call differ, reruns are bit-identical, a run
cut into chunks equals an uncut one, opponent groups (bot envs + a self-play pair) step together,
MCW windows keep the last W outcomes, unsupported flags are refused by name."""

from __future__ import annotations


import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.compile_options import jit
from jaxrts.env.state import ActionList
from jaxrts.train import ppo
from jaxrts.train.config import ConfigError, TrainConfig


def passive(key, params, state, bot_state, player):
    """PassiveAI (issues nothing), so these tests do not depend on the bots' registry."""
    return ActionList.empty(params.num_slots), bot_state



BOTS = {"passiveAI": (passive, lambda p: ())}

SMALL = TrainConfig(map="maps/8x8/basesWorkers8x8A.xml", architecture="unet", arch_channels=8,
                    opponents="passiveAI:2", num_selfplay_envs=2, num_steps=8, num_minibatches=2,
                    update_epochs=2, total_timesteps=2 * 4 * 8, max_steps=6, xla_fast_compile=True)


@pytest.fixture(scope="module")
def trainer():
    return ppo.make_trainer(SMALL, bots=BOTS)


@pytest.fixture(scope="module")
def train_jit(trainer):
    return jit(trainer.train, fast=True)


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def _check_seed_results(res, n_seeds=3):
    runner, metrics = res
    assert metrics["loss"].shape == (n_seeds, SMALL.num_updates)
    assert np.all(np.isfinite(np.asarray(metrics["loss"])))
    assert np.asarray(runner.update).tolist() == [SMALL.num_updates] * n_seeds
    flat = [np.concatenate([np.ravel(x[s]) for x in _leaves(runner.params)]) for s in range(n_seeds)]
    for i in range(n_seeds):
        for j in range(i + 1, n_seeds):
            assert not np.array_equal(flat[i], flat[j]), (i, j)
    # The 6-cycle cap ends every game once in the 8-step rollout: per group 2 learner envs
    # (2 bot envs; one self-play game = 2 learner envs), each episode 6 steps long.
    np.testing.assert_array_equal(np.asarray(metrics["episodes"])[:, 0], np.full((n_seeds, 2), 2.0))
    np.testing.assert_array_equal(np.asarray(metrics["length_sum"])[:, 0], np.full((n_seeds, 2), 12.0))


@pytest.mark.parametrize("mode", ["vmap", pytest.param("map", marks=pytest.mark.slow)])
def test_three_seeds_in_one_call_differ_and_rerun_is_bit_identical(trainer, mode):
    """Three seeds in one compiled call (`ppo.train_seeds`: the updates vmapped over seeds, or
    with mode "map" the runs one after another): the seeds' results differ, the same call gives
    the same bits again."""
    keys = ppo.seed_keys(SMALL.replace(num_seeds=3))
    f = jit(lambda k: ppo.train_seeds(trainer, k, mode=mode), fast=True)
    res, res2 = jax.device_get(f(keys)), jax.device_get(f(keys))
    for a, b in zip(_leaves(res), _leaves(res2)):
        np.testing.assert_array_equal(a, b)
    _check_seed_results(res)


def test_chunked_run_equals_uncut_run(trainer, train_jit):
    key = jax.random.PRNGKey(3)
    full, m_full = train_jit(key)
    chunk1 = jit(lambda r: trainer.update_chunk(r, 1), fast=True)
    runner = jit(trainer.init, fast=True)(key)
    runner, m1 = chunk1(runner)
    runner, m2 = chunk1(runner)
    for a, b in zip(_leaves(full), _leaves(runner)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(np.asarray(m_full["loss"]),
                                  np.concatenate([np.asarray(m1["loss"]), np.asarray(m2["loss"])]))


def test_groups_layout(trainer):
    assert [(g.kind, g.name, g.num_envs) for g in trainer.batch.groups] == [
        ("bot", "passiveAI", 2), ("selfplay", "selfplay", 2)]
    np.testing.assert_array_equal(trainer.batch.group_index(), [0, 0, 1, 1])


def test_win_windows_keep_last_outcomes():
    w = ppo.WinWindows(outcomes=jnp.zeros((2, 3)), count=jnp.zeros(2, jnp.int32), ptr=jnp.zeros(2, jnp.int32))
    np.testing.assert_allclose(np.asarray(w.win_rate()), [0.5, 0.5])
    group = jnp.array([0, 1, 0, 0, 0, 1])
    done = jnp.array([True, True, True, False, True, False])
    outcome = jnp.array([1.0, 0.0, 1.0, 1.0, 0.0, 1.0])
    w = ppo.push_outcomes(w, group, done, outcome)
    # group 0: outcomes 1, 1, 0 -> 2/3 ; group 1: 0 -> 0
    np.testing.assert_allclose(np.asarray(w.win_rate()), [2 / 3, 0.0], rtol=1e-6)
    # 4 more for group 0 (0, 0, 1, 1): the window (3) keeps the last three -> 0, 1, 1
    w = ppo.push_outcomes(w, jnp.zeros(4, jnp.int32), jnp.ones(4, bool), jnp.array([0.0, 0.0, 1.0, 1.0]))
    np.testing.assert_allclose(np.asarray(w.win_rate()), [2 / 3, 0.0], rtol=1e-6)
    assert int(w.count[0]) == 3 and int(w.ptr[0]) == (3 + 4) % 3
    np.testing.assert_allclose(np.sort(np.asarray(w.outcomes[0])), [0.0, 1.0, 1.0])


LEAGUE = {"adaptive_opponents": {"adaptive_opponents": True},
          "pfsp": {"pfsp": True, "selfplay_pool_size": 2},
          "selfplay_pool_size": {"selfplay_pool_size": 2},
          "multi_map": {"multi_map": True, "map_pool": ("maps/8x8/basesWorkers8x8A.xml", "maps/8x8/basesWorkers8x8.xml")},
          "plr": {"plr": True, "multi_map": True,
                  "map_pool": ("maps/8x8/basesWorkers8x8A.xml", "maps/8x8/basesWorkers8x8.xml")}}


def test_only_the_league_fields_are_refused():
    """Every Table 9.2 mechanism but the league's (issue 21: pool, PFSP, adaptive opponents,
    multi-map, PLR) is implemented; those are refused by name, each on a config that validates."""
    assert set(ppo.UNSUPPORTED_FLAGS) | {"selfplay_pool_size"} == set(LEAGUE)
    for flag, changes in LEAGUE.items():
        with pytest.raises(ConfigError, match=f"does not implement .*{flag}"):
            ppo.make_trainer(SMALL.replace(**changes), bots=BOTS)


def test_unported_bot_is_refused():
    with pytest.raises(ConfigError, match="workerRushAI"):
        ppo.make_trainer(SMALL.replace(opponents="workerRushAI:2"), bots=BOTS)

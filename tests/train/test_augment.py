"""Symmetry augmentation in the trainer (`--augment-symmetry`, thesis §7.6, §9.6).

The trainer's own rollout (`Trainer.rollout`, one step per call so that each step's flip modes
can be read from the env states) on the small test batch (two PassiveAI envs on alternating
seats and one self-play game), through two episode resets:
- each env keeps one flip mode per episode (a self-play game one for both seats), and more
  than one mode occurs;
- the stored observation is the flipped observation of the true game, and the unflipped stored
  actions, replayed in the unaugmented env batch from the same game states, drive the same games
  (the same states and rewards at every step) as the augmented rollout did;
- the stored log-probabilities are those of the stored actions under the stored (flipped)
  observations and masks: the transitions PPO trains on are consistent.
Evaluation is unaugmented (`rollout.wrap_env(train=False)`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxrts.compile_options import jit
from jaxrts.env import symmetry as sym
from jaxrts.env import wrappers as W
from jaxrts.train import ppo
from jaxrts.train import rollout as rollout_lib
from tests.train.test_ppo import BOTS, SMALL

AUG = SMALL.replace(augment_symmetry=True, num_steps=1, num_minibatches=2, total_timesteps=4,
                    max_steps=4)
STEPS = 11  # two resets of every env (episodes of 4 steps)


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def test_unflipped_actions_drive_the_same_games_and_transitions_are_consistent():
    tr = ppo.make_trainer(AUG, bots=BOTS)
    assert all(isinstance(env, W.SymmetryAugmentation) for env in tr.batch.envs)
    assert not any(isinstance(e, W.SymmetryAugmentation) for e in (
        rollout_lib.wrap_env(env.unwrapped, AUG, train=False) for env in tr.batch.envs))
    bare = rollout_lib.make_env_batch(AUG.replace(augment_symmetry=False), BOTS)
    env_params = tr.env_params
    g = env_params.game
    runner = jit(tr.init, fast=True)(jax.random.PRNGKey(11))
    roll = jit(lambda r, k: tr.rollout(r, k, env_params), fast=True)
    evaluate = jit(tr.policy.evaluate, fast=True)
    bare_step = jit(lambda s, a: bare.step(jax.random.PRNGKey(0), s, a, env_params), fast=True)
    flip_obs = jit(jax.vmap(lambda o, m: tr.batch.envs[0]._flip(o, m, env_params)), fast=True)
    unflip = jit(jax.vmap(lambda a, m: sym.unflip_action(a, m, g)), fast=True)

    def modes(states):  # per learner env: the bot envs' modes, each self-play game's twice
        bot, selfplay = states
        return np.concatenate([np.asarray(bot.mode), np.repeat(np.asarray(selfplay.mode), 2)])

    inner = tuple(s.env_state for s in runner.env_states)
    seen, bare_obs = [], None
    key = jax.random.PRNGKey(12)
    for t in range(STEPS):
        key, k = jax.random.split(key)
        m = modes(runner.env_states)
        new_runner, traj = roll(runner, k)
        traj = jax.tree.map(lambda x: x[0], traj)  # the rollout's single step
        # The stored observation is the flipped view of the true game (from the bare env's
        # observation of the replayed state once one exists).
        if bare_obs is not None:
            want = flip_obs(bare_obs, jnp.asarray(m))
            for a, b in zip(_leaves(traj.obs), _leaves(want)):
                np.testing.assert_array_equal(a, b)
        # Unflipped, the stored actions drive the unaugmented envs through the same games.
        inner, bare_obs, out = bare_step(inner, unflip(traj.action, jnp.asarray(m)))
        for a, b in zip(_leaves(inner), _leaves(tuple(s.env_state for s in new_runner.env_states))):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(np.asarray(out.reward), np.asarray(traj.reward))
        np.testing.assert_array_equal(np.asarray(out.terminated | out.truncated),
                                      np.asarray(traj.terminated | traj.truncated))
        # PPO's stored transition is consistent: its log-probability is its action's under its
        # observation and masks.
        logp, _, _ = evaluate(runner.params, traj.obs, traj.action)
        np.testing.assert_allclose(np.asarray(logp), np.asarray(traj.logp), rtol=1e-5, atol=1e-5)
        seen.append((m, np.asarray(traj.terminated | traj.truncated)))
        runner = new_runner
    # One mode per env per episode, drawn again at each reset; several modes occur.
    ends = 0
    for (m, done), (m_next, _) in zip(seen, seen[1:]):
        np.testing.assert_array_equal(m_next[~done], m[~done])
        ends += int(done.sum())
    assert ends == 2 * 4
    all_modes = np.stack([m for m, _ in seen])
    assert len(np.unique(all_modes)) >= 2
    assert (all_modes[:, 2] == all_modes[:, 3]).all()  # a self-play game's seats share a mode

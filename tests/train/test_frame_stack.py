"""Frame stacking (`--frame-stack k`, thesis §7.6) in training, in the checkpoint loader and in the
tournament, where a frame-stacked agent keeps its last frames in its `bot_state`.

- The tournament agent's observation (`policy.Observer`: one game state at a time, the frames
  carried as memory) is the training env's (`rollout.wrap_env`: FrameStack, then the
  reserved-cell plane once after the stack) along a game, on seat 1.
- A run with frame stack 2 (and the opponent-modelling head, so the checkpoint holds an aux
  head) trains an update and evaluates through the frame-stacked evaluator; its checkpoint
  loads (58 input channels, the parameters bit for bit), the agent's memory at a game's start
  is the first frame twice, and it plays the JAX tournament against PassiveAI (a bot that
  compiles fast) on both seats.
"""

from __future__ import annotations

import jax
import numpy as np

from jaxrts.compile_options import jit
from jaxrts.env import env as env_lib
from jaxrts.env import game as game_lib
from jaxrts.env import masks as masks_lib
from jaxrts.env import wrappers as W
from jaxrts.train import policy as P
from jaxrts.train import rollout as rollout_lib
from jaxrts.train import trainer as T
from tests.train.test_ppo import BOTS, SMALL, passive

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
STEPS = 16


def test_agent_memory_is_the_training_frame_stack():
    cfg = SMALL.replace(frame_stack=3, reserved_obs=True, filtered_masks=True, max_steps=100)
    env = rollout_lib.wrap_env(env_lib.SingleAgentEnv(rollout_lib.env_config(cfg), opponent=passive,
                                                      seat="p1"), cfg, train=False)
    assert isinstance(env, W.ReservedPositionObs) and isinstance(env._env, W.FrameStack)
    params = rollout_lib.load_params(cfg)
    observer = P.Observer.of(cfg)
    assert observer == P.Observer(rollout_lib.env_config(cfg), 3, True)
    assert not observer.env_config.reserved_channel  # the plane comes once, after the stack

    def play(key):
        obs, state = env.reset(key, params)

        def step(c, k):
            obs, state = c
            rows = masks_lib.random_valid_rows(k, obs.action_mask, obs.source_mask)
            obs2, state2, *_ = env.step(k, state, rows, params)
            return (obs2, state2), (obs, state.game)

        return jax.lax.scan(step, (obs, state), jax.random.split(key, STEPS))[1]

    def agent_view(games):
        first = jax.tree.map(lambda x: x[0], games)
        frames = observer.first(params.game, first, 1)

        def step(frames, game):
            obs, frames = observer.observe(params.game, game, 1, frames)
            return frames, obs

        return jax.lax.scan(step, frames, games)[1]

    obs, games = jit(play, fast=True)(jax.random.PRNGKey(4))
    mine = jit(agent_view, fast=True)(games)
    assert obs.planes.shape == (STEPS, 8, 8, 3 * 29 + 1)
    assert int(np.asarray(games.time)[-1]) == STEPS - 1  # one game, no reset in between
    for a, b in zip(jax.tree.leaves(obs), jax.tree.leaves(mine)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # Not vacuous: the frames differ along the game and the reserved plane is used.
    planes = np.asarray(obs.planes)
    assert any(not np.array_equal(p[..., :29], p[..., 29:58]) for p in planes)
    assert planes[..., -1].any()


RUN = SMALL.replace(opponents="passiveAI:4", num_selfplay_envs=0, total_timesteps=4 * 8,
                    updates_per_chunk=1, eval_interval=0, final_eval_games=2,
                    eval_bots=("passiveAI",), frame_stack=2, aux_opponent_modeling=True)


def test_frame_stacked_run_trains_loads_and_plays_the_tournament(tmp_path):
    from jaxrts.tournament.config import config_from_dict
    from jaxrts.tournament.runner import run_tournament

    result = T.run(RUN.replace(run_dir=str(tmp_path), exp_name="fs"), bots=BOTS, stream=None,
                   tensorboard=False)
    assert int(result.runner.update) == 1
    hist = result.history[-1]
    assert np.isfinite(hist["losses/loss"]) and "losses/aux_opponent" in hist
    assert result.final_eval["passiveAI"]["games"] == 2
    lp = P.load_policy(result.run_dir)
    assert lp.obs_shape == (8, 8, 2 * 29)
    for a, b in zip(jax.tree.leaves(lp.params), jax.tree.leaves(result.runner.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # The agent's memory at a game's start is the first frame twice.
    agent = lp.agent(deterministic=False, name="fs")
    game_params = rollout_lib.load_params(RUN).game
    memory = agent.init_state(game_params, 0)
    first = lp.observe(game_params, game_lib.init(game_params), 0)
    np.testing.assert_array_equal(np.asarray(memory), np.asarray(first.planes))
    assert memory.shape == (8, 8, 58)

    raw = {"maps": [MAP8], "games_per_matchup": 2, "max_cycles": {"basesWorkers8x8A": 40},
           "agents": [{"name": "fs", "type": "checkpoint", "path": str(result.run_dir)},
                      "PassiveAI"],
           "chunk_steps": 40, "output_dir": str(tmp_path / "tour"), "sampling": "stochastic",
           "xla_fast_compile": True}
    recs = run_tournament(config_from_dict(raw, known_jax=["PassiveAI"], known_java=["PassiveAI"]),
                          progress=False, report=False)
    assert len(recs) == 2
    assert sorted((r.agent_p0, r.agent_p1) for r in recs) == [("PassiveAI", "fs"), ("fs", "PassiveAI")]
    for r in recs:
        assert r.backend == "jax" and 1 <= r.cycles <= 40 and r.winner in (-1, 0, 1)

"""The RL environments (jaxrts/env/env.py): the gymnax shape, auto-reset with the terminal
observation, terminated vs truncated, seats (fixed and alternating), opponents sending rows or
bot lists, reward = weights . raw components, per-env maps in one batch, determinism, bad input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.env import env as env_lib
from jaxrts.env import game
from jaxrts.env import masks as masks_lib
from jaxrts.env import observation as obs_lib
from jaxrts.env import rewards as rewards_lib
from jaxrts.env.batching import vmap_games
from jaxrts.env.maps import load_map, stack_params
from jaxrts.env.state import ActionList, AgentRows

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
FOUR8 = "maps/8x8/FourBasesWorkers8x8.xml"
CELLS = 64


@pytest.fixture(scope="module")
def p8():
    return load_map(MAP8)


def policy(key, obs):
    return masks_lib.random_valid_rows(key, obs.action_mask, obs.source_mask)


def rows_opponent(key, params, state, opp_state, player):
    """A row-sending opponent (a network stand-in): random valid rows on its own masks."""
    cell_mask, source = masks_lib.action_masks(params, state, player)
    return AgentRows(masks_lib.random_valid_rows(key, cell_mask, source)), opp_state + 1


def list_opponent(key, params, state, opp_state, player):
    """A bot-list opponent: every idle unit of `player` NONE(10), in slot order (PassiveAI)."""
    n = params.num_slots
    idle = state.alive & ~state.busy & (state.owner == player)
    z = jnp.zeros((n,), jnp.int32)
    return ActionList(unit=jnp.where(idle, jnp.arange(n), -1).astype(jnp.int32),
                      action_type=z, direction=z, produce_type=z, target_x=z, target_y=z,
                      duration=z + 10), opp_state


def rollout(env, params, key, steps):
    """`steps` env steps of `policy`, jitted; returns the per-step outputs."""
    two = env.num_players == 2

    def body(carry, k):
        obs, state = carry
        ka, ks = jax.random.split(k)
        if two:
            action = jnp.stack([policy(kk, jax.tree.map(lambda a: a[i], obs))
                                for i, kk in enumerate(jax.random.split(ka))])
        else:
            action = policy(ka, obs)
        obs2, state2, reward, term, trunc, info = env.step(ks, state, action, params)
        return (obs2, state2), (obs, state, action, reward, term, trunc, info, obs2, state2)

    def run(key):
        obs, state = env.reset(key, params)
        return jax.lax.scan(body, (obs, state), jax.random.split(key, steps))[1]

    return jax.jit(run)(key)


def at(tree, t):
    return jax.tree.map(lambda a: a[t], tree)


def test_selfplay_shapes_rewards_and_auto_reset(p8):
    params_game = p8.replace(max_cycles=jnp.asarray(40, jnp.int32))
    env = env_lib.SelfPlayEnv()
    params = env_lib.make_params(params_game)
    out = rollout(env, params, jax.random.PRNGKey(0), 90)
    obs, state, action, reward, term, trunc, info, obs2, state2 = out
    c = env.config.num_channels
    assert obs.planes.shape == (90, 2, 8, 8, c) and obs.planes.dtype == jnp.uint8
    assert obs.action_mask.shape == (90, 2, CELLS, 78) and obs.action_mask.dtype == jnp.bool_
    assert reward.shape == (90, 2) and info["raw_rewards"].shape == (90, 2, 9)
    np.testing.assert_allclose(np.asarray(reward),
                               np.asarray(info["raw_rewards"] @ params.reward_weights), rtol=1e-6)
    # Truncation at cycle 40 (and 80): never terminated here, both seats told.
    done = np.asarray(term | trunc)
    assert np.flatnonzero(done).tolist() == [39, 79] and not np.asarray(term).any()
    init_obs = env.observe(params, game.init(params_game))
    for t in (39, 79):
        # The returned observation is the new game's first; the terminal one is in info.
        for a, b in zip(jax.tree.leaves(at(obs2, t)), jax.tree.leaves(init_obs)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        terminal_state = game.step(params_game, at(state, t).game, AgentRows(action[t, 0]),
                                   AgentRows(action[t, 1]))[0]
        terminal = env.observe(params, terminal_state)
        for a, b in zip(jax.tree.leaves(at(info["final_state"], t)),
                        jax.tree.leaves(terminal_state)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        for a, b in zip(jax.tree.leaves(at(info["final_observation"], t)),
                        jax.tree.leaves(terminal)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert int(info["episode_length"][t]) == 40 and int(state2.episode_length[t]) == 0
    # Raw rewards are the reward functions of (pre-step, post-step) for each seat.
    t = 10
    prev, nxt = at(state, t).game, at(state2, t).game
    info_t = game.step(params_game, prev, AgentRows(action[t, 0]), AgentRows(action[t, 1]))[1]
    for p in (0, 1):
        want = rewards_lib.reward_components(params_game, prev, nxt, info_t, p, env.config.reward)
        np.testing.assert_allclose(np.asarray(info["raw_rewards"][t, p]), np.asarray(want))


@pytest.mark.parametrize("two_seats", [True, False], ids=["selfplay", "single-p1"])
def test_cost_reward_is_the_change_of_the_military_score_from_0_each_episode(two_seats):
    """`info["cost_reward"]` (Table 9.3's cost head): the military score after the step minus the
    score before it, the one before an episode's first step counted 0, across auto-resets. On
    this map the start is not balanced (score 0.089 for player 0), so a first step that
    subtracted the initial score would differ."""
    g = load_map("maps/4x4/baseTwoWorkers4x4.xml").replace(max_cycles=jnp.asarray(25, jnp.int32))
    assert float(rewards_lib.military_score(g, game.init(g), 0)) > 0.05
    env = (env_lib.SelfPlayEnv() if two_seats
           else env_lib.SingleAgentEnv(opponent=rows_opponent, seat="p1",
                                       opponent_init=lambda _: jnp.int32(0)))
    params = env_lib.make_params(g)
    out = rollout(env, params, jax.random.PRNGKey(5), 60)
    _, _, _, _, term, trunc, info, _, _ = out
    seats = (0, 1) if two_seats else (1,)
    score = jax.jit(jax.vmap(lambda s, p: rewards_lib.military_score(g, s, p), (0, None)))
    cost = np.asarray(info["cost_reward"]).reshape(60, len(seats))
    done = np.asarray(term | trunc)
    assert done.sum() >= 2
    for j, p in enumerate(seats):
        after = np.asarray(score(info["final_state"], p))
        before = np.concatenate([[0.0], np.where(done[:-1], 0.0, after[:-1])])
        np.testing.assert_allclose(cost[:, j], after - before, atol=1e-6)
    assert np.abs(cost).max() > 0


@pytest.mark.parametrize("config", [env_lib.EnvConfig(),
                                    env_lib.EnvConfig(encoding="extended", packed_masks=True)],
                         ids=["standard-bool", "extended-packed"])
def test_spaces_and_default_params_describe_what_reset_returns(config):
    """gymnax's `default_params`, `observation_space(params)` and `action_space(params)`: the
    shapes and dtypes of what `reset` returns, for both envs, and rows sampled from the masks lie
    in the action space."""
    for env in (env_lib.SelfPlayEnv(config),
                env_lib.SingleAgentEnv(config, opponent=list_opponent, seat="p1",
                                       opponent_init=lambda _: ())):
        params = env.default_params
        assert (int(params.game.width), int(params.game.height)) == (16, 16)
        obs, _ = jax.jit(env.reset)(jax.random.PRNGKey(0), params)
        space = env.observation_space(params)
        for name in ("planes", "action_mask", "source_mask"):
            value = np.asarray(getattr(obs, name))
            assert space[name].shape == value.shape and space[name].dtype == value.dtype, name
            assert space[name].contains(value), name
        lead = (2,) if env.num_players == 2 else ()
        masks = jax.tree.map(lambda a: a.reshape((-1,) + a.shape[len(lead):]), obs)
        rows = jax.vmap(policy)(jax.random.split(jax.random.PRNGKey(1), masks.planes.shape[0]),
                                masks)
        rows = np.asarray(rows).reshape(lead + rows.shape[1:]).astype(np.int64)
        assert env.action_space(params).contains(rows)
        assert not env.action_space(params).contains(rows + 49)


def test_observations_are_each_seats_own(p8):
    env = env_lib.SelfPlayEnv()
    obs, state = env.reset(jax.random.PRNGKey(0), env_lib.make_params(p8))
    for p in (0, 1):
        want = obs_lib.observe(p8, state.game, p, encoding="standard")
        np.testing.assert_array_equal(np.asarray(obs.planes[p]), np.asarray(want))
        m, s = masks_lib.action_masks(p8, state.game, p)
        np.testing.assert_array_equal(np.asarray(obs.action_mask[p]), np.asarray(m))
        np.testing.assert_array_equal(np.asarray(obs.source_mask[p]), np.asarray(s))


@pytest.mark.parametrize("opponent", [rows_opponent, list_opponent], ids=["rows", "bot-list"])
def test_single_agent_seats_alternate_and_match_the_engine(p8, opponent):
    """With seat="alternate" the learner changes side every episode; each step is the engine's
    `step_seated` with the opponent's action chosen on the pre-issue state."""
    params_game = p8.replace(max_cycles=jnp.asarray(25, jnp.int32))
    params = env_lib.make_params(params_game)
    env = env_lib.SingleAgentEnv(opponent=opponent, seat="alternate",
                                 opponent_init=lambda gp: jnp.zeros((), jnp.int32))
    out = rollout(env, params, jax.random.PRNGKey(1), 75)
    obs, state, action, reward, term, trunc, info, obs2, state2 = out
    seats = np.asarray(info["learner_seat"])
    assert set(seats[:25]) | set(seats[25:50]) == {0, 1}
    assert len(set(seats[:25])) == len(set(seats[25:50])) == 1 and seats[0] != seats[25]
    assert seats[25] != seats[50]
    for t in (3, 30, 60):
        seat = int(seats[t])
        np.testing.assert_array_equal(
            np.asarray(obs.planes[t]),
            np.asarray(obs_lib.observe(params_game, at(state, t).game, seat)))
        ks = jax.random.split(jax.random.split(jax.random.PRNGKey(1), 75)[t])[1]
        opp_action, _ = opponent(ks, params_game, at(state, t).game,
                                 at(state, t).opponent_state, 1 - seat)
        # The traced seat, as the alternating env passes it (a Python int takes `step`'s path,
        # whose sequence numbers differ by the skipped empty decode).
        want, _ = game.step_seated(params_game, at(state, t).game, AgentRows(action[t]),
                                   opp_action, jnp.asarray(seat, jnp.int32))
        for a, b in zip(jax.tree.leaves(want), jax.tree.leaves(at(state2, t).game)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # The opponent's memory restarts with each episode.
    if opponent is rows_opponent:
        assert int(state2.opponent_state[24]) == 0 and int(state2.opponent_state[23]) == 24


@pytest.mark.parametrize("seat", ["p0", "p1"])
def test_single_agent_fixed_seat(p8, seat):
    env = env_lib.SingleAgentEnv(opponent=list_opponent, seat=seat)
    out = rollout(env, env_lib.make_params(p8), jax.random.PRNGKey(2), 12)
    assert set(np.asarray(out[6]["learner_seat"]).tolist()) == {0 if seat == "p0" else 1}


def test_batch_mixes_maps_and_is_deterministic(p8):
    """One vmapped batch over two maps of one padded size equals each map alone; reruns with the
    same keys are bit-identical."""
    p4 = load_map(FOUR8)
    env = env_lib.SelfPlayEnv()
    both = env_lib.make_params(stack_params([p8, p4]))
    keys = jax.random.split(jax.random.PRNGKey(3), 2)

    def run(keys, params):
        return vmap_games(lambda k, p: rollout_nojit(env, p, k, 20))(keys, params)

    a = jax.jit(run)(keys, both)
    b = jax.jit(run)(keys, both)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    single = jax.jit(lambda k: rollout_nojit(env, env_lib.make_params(p4), k, 20))(keys[1])
    for x, y in zip(jax.tree.leaves(at(a, 1)), jax.tree.leaves(single)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def rollout_nojit(env, params, key, steps):
    def body(carry, k):
        obs, state = carry
        ka, ks = jax.random.split(k)
        action = jnp.stack([policy(kk, jax.tree.map(lambda a: a[i], obs))
                            for i, kk in enumerate(jax.random.split(ka))])
        obs2, state2, reward, term, trunc, info = env.step(ks, state, action, params)
        return (obs2, state2), (obs.planes, reward, state2.game.time)

    obs, state = env.reset(key, params)
    return jax.lax.scan(body, (obs, state), jax.random.split(key, steps))[1]


def test_bad_input_is_named(p8):
    with pytest.raises(ValueError, match="seat"):
        env_lib.SingleAgentEnv(opponent=list_opponent, seat="left")
    with pytest.raises(ValueError, match="opponent"):
        env_lib.SingleAgentEnv()
    with pytest.raises(ValueError, match="encoding"):
        env_lib.EnvConfig(encoding="compact")
    with pytest.raises(ValueError, match="reward_weights"):
        env_lib.make_params(p8, reward_weights=jnp.ones(6))
    env = env_lib.SelfPlayEnv()
    params = env_lib.make_params(p8)
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    with pytest.raises(ValueError, match=r"action: AgentRows.rows must have shape \(2, 64, 7\)"):
        env.step(jax.random.PRNGKey(0), state, jnp.zeros((64, 7), jnp.int32), params)


def test_packed_masks_are_the_bool_masks_packed(p8):
    """`packed_masks=True` changes only the mask's form: over a self-play rollout (the sampler
    draws the same rows from either form, so the games are the same), every packed mask is the
    bool mask packed, and the other outputs are equal; the symmetry wrapper flips packed masks
    as it flips bool ones."""
    from jaxrts.env import wrappers as W

    params = env_lib.make_params(p8)
    key = jax.random.PRNGKey(5)
    plain = rollout(env_lib.SelfPlayEnv(), params, key, 30)
    packed = rollout(env_lib.SelfPlayEnv(env_lib.EnvConfig(packed_masks=True)), params, key, 30)
    obs_b, obs_p = plain[7], packed[7]
    assert obs_p.action_mask.dtype == jnp.uint32 and obs_p.action_mask.shape[-1] == 3
    np.testing.assert_array_equal(np.asarray(obs_p.action_mask),
                                  np.asarray(masks_lib.pack_mask(obs_b.action_mask)))
    np.testing.assert_array_equal(np.asarray(masks_lib.unpack_mask(obs_p.action_mask)),
                                  np.asarray(obs_b.action_mask))
    assert np.asarray(obs_b.source_mask).any()
    for a, b in zip(jax.tree.leaves(plain[:7]), jax.tree.leaves(packed[:7])):
        if a.shape == b.shape:
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))

    def flipped(config):
        env = W.SymmetryAugmentation(env_lib.SelfPlayEnv(config), modes=(1,))
        return jax.jit(env.reset)(key, params)[0]

    fb, fp = flipped(env_lib.EnvConfig()), flipped(env_lib.EnvConfig(packed_masks=True))
    np.testing.assert_array_equal(np.asarray(fp.action_mask),
                                  np.asarray(masks_lib.pack_mask(fb.action_mask)))
    assert not np.array_equal(np.asarray(fb.action_mask), np.asarray(plain[0].action_mask[0]))

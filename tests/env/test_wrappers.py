"""Wrappers (jaxrts/env/wrappers.py): StatsRecorder's sums, lengths and seat-relative outcomes;
FrameStack's frames and resets; ReservedPositionObs' channel; SymmetryAugmentation's per-episode
modes, flipped observations and masks, and unflipped actions (random rows sampled from the
flipped masks never reach the engine as invalid actions); the thesis's full stack."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.env import env as env_lib
from jaxrts.env import game
from jaxrts.env import masks as masks_lib
from jaxrts.env import observation as obs_lib
from jaxrts.env import symmetry as sym
from jaxrts.env import wrappers as W
from jaxrts.env.maps import load_map
from jaxrts.env.state import ATTACK, ActionList, AgentRows

DUEL = "maps/test/s11_last_units.xml"  # p0 Worker (2,3) next to p1 Worker (3,3): short games
MAP8 = "maps/8x8/basesWorkers8x8A.xml"


class SelfPlayWithFinalState(env_lib.SelfPlayEnv):
    """`SelfPlayEnv` reporting `info["final_state"]` (the terminal state before the auto-reset)
    if the env itself does not, recomputed with the engine (which is deterministic), so that
    `ReservedPositionObs` can be tested on the terminal observation."""

    def step(self, key, state, action, params):
        out = super().step(key, state, action, params)
        info = out[5]
        if "final_state" not in info:
            final, _ = game.step(params.game, state.game, AgentRows(action[0]),
                                 AgentRows(action[1]))
            info = dict(info, final_state=final)
        return out[:5] + (info,)


def aggressive(key, obs):
    """Random valid rows, but ATTACK wherever an attack is allowed (ends duels fast)."""
    rows = masks_lib.random_valid_rows(key, obs.action_mask, obs.source_mask)
    return rows.at[..., 0].set(jnp.where(obs.action_mask[..., ATTACK], ATTACK, rows[..., 0]))


def passive_list(key, params, state, opp_state, player):
    """A bot-list opponent leaving every idle unit NONE(10)."""
    n = params.num_slots
    idle = state.alive & ~state.busy & (state.owner == player)
    z = jnp.zeros((n,), jnp.int32)
    return ActionList(unit=jnp.where(idle, jnp.arange(n), -1).astype(jnp.int32),
                      action_type=z, direction=z, produce_type=z, target_x=z, target_y=z,
                      duration=z + 10), opp_state


def rollout(env, params, key, steps, policy):
    """`steps` steps of `policy(key, obs)` (jitted); per step: the observation acted on, the
    state, the action, and the step's outputs."""

    def body(carry, k):
        obs, state = carry
        ka, ks = jax.random.split(k)
        action = policy(ka, obs)
        obs2, state2, reward, term, trunc, info = env.step(ks, state, action, params)
        return (obs2, state2), dict(obs=obs, state=state, action=action, reward=reward,
                                    term=term, trunc=trunc, info=info, state2=state2)

    def run(key):
        obs, state = env.reset(key, params)
        return jax.lax.scan(body, (obs, state), jax.random.split(key, steps))[1]

    return jax.device_get(jax.jit(run)(key))


def at(tree, t):
    return jax.tree.map(lambda a: a[t], tree)


def check_stats(out, gamma, seat_of):
    """StatsRecorder's reports against sums recomputed from the per-step infos; returns the
    finished episodes' outcomes."""
    raw, reward = out["info"]["raw_rewards"], out["reward"]
    done = out["term"] | out["trunc"]
    ep, ep_done = out["info"]["episode"], out["info"]["episode_done"]
    np.testing.assert_array_equal(ep_done, done)
    start, outcomes, last = 0, [], None
    for t in np.flatnonzero(done):
        n = t + 1 - start
        disc = gamma ** np.arange(n, dtype=np.float64)
        disc = disc.reshape((n,) + (1,) * (raw.ndim - 1))
        np.testing.assert_allclose(ep.raw_return[t], raw[start:t + 1].sum(0), rtol=1e-5)
        np.testing.assert_allclose(ep.discounted_raw_return[t],
                                   (disc * raw[start:t + 1]).sum(0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(ep.return_[t], reward[start:t + 1].sum(0), rtol=1e-5)
        np.testing.assert_allclose(ep.discounted_return[t],
                                   (disc[..., 0] * reward[start:t + 1]).sum(0), rtol=1e-5,
                                   atol=1e-6)
        assert ep.length[t] == n == out["info"]["episode_length"][t]
        winner, seat = int(out["info"]["winner"][t]), seat_of(t)
        want = np.where(winner == seat, 1, np.where(winner >= 0, -1, 0))
        np.testing.assert_array_equal(ep.outcome[t], want)
        # Between episode ends the last finished episode is reported unchanged.
        for s in range(start, t):
            want_prev = last if last is not None else jax.tree.map(np.zeros_like, at(ep, t))
            for a, b in zip(jax.tree.leaves(at(ep, s)), jax.tree.leaves(want_prev)):
                np.testing.assert_array_equal(a, b)
        last = at(ep, t)
        outcomes.append(ep.outcome[t])
        start = t + 1
    return outcomes


# ---------------------------------------------------------------------------------------------

def test_stats_and_symmetry_single_agent_alternating_seats():
    """Learner on alternating seats against a passive bot, acting on flipped masks: every
    finished episode is a win (+1) whichever seat it played, the sums match the per-step
    rewards, and no row the learner sampled from the flipped masks was invalid in the engine."""
    gamma = 0.9
    base = env_lib.SingleAgentEnv(opponent=passive_list, seat="alternate")
    env = W.SymmetryAugmentation(W.StatsRecorder(base, gamma=gamma))
    params = env_lib.make_params(load_map(DUEL))
    out = rollout(env, params, jax.random.PRNGKey(0), 40, aggressive)
    seats = out["info"]["learner_seat"]
    outcomes = check_stats(out, gamma, lambda t: int(seats[t]))
    done = np.flatnonzero(out["term"] | out["trunc"])
    assert len(done) >= 4 and all(o == 1 for o in outcomes), outcomes
    assert set(out["info"]["winner"][done].tolist()) == {0, 1}  # won from both seats
    # Masks and actions flip consistently: the engine saw no invalid row.
    assert not out["info"]["step_info"].invalid.any()
    # One mode per episode: constant between resets, the state's mode is the step's.
    modes = out["info"]["symmetry_mode"]
    np.testing.assert_array_equal(modes, out["state"].mode)
    for a, b in zip(np.r_[0, done[:-1] + 1], done):
        assert len(set(modes[a:b + 1].tolist())) == 1
    # The learner's view is the flipped view of its seat.
    for t in (0, done[0] + 1, done[1] + 2):
        g, seat, m = at(out["state"], t).game, int(seats[t]), int(modes[t])
        inner = base.observe(params, g, seat)
        np.testing.assert_array_equal(out["obs"].planes[t],
                                      sym.flip_obs(inner.planes, m, params.game))
        fm, fs = sym.flip_mask(inner.action_mask, inner.source_mask, m, params.game)
        np.testing.assert_array_equal(out["obs"].action_mask[t], fm)
        np.testing.assert_array_equal(out["obs"].source_mask[t], fs)
    # The state reads through the wrappers.
    assert out["state"].learner_seat.shape == (40,) and out["state"].game.time.shape == (40,)


def test_stats_selfplay_outcomes_per_seat():
    """Self-play on the duel map: player 0 attacks, player 1 idles, so each episode is won by
    player 0: outcome (+1, -1)."""
    env = W.StatsRecorder(env_lib.SelfPlayEnv(), gamma=0.99)
    params = env_lib.make_params(load_map(DUEL))

    def policy(key, obs):
        return jnp.stack([aggressive(key, at(obs, 0)), jnp.zeros_like(obs.action_mask[0, :, :7],
                                                                       jnp.int32)])

    out = rollout(env, params, jax.random.PRNGKey(1), 20, policy)
    outcomes = check_stats(out, 0.99, lambda t: np.arange(2))
    assert len(outcomes) >= 2 and all(o.tolist() == [1, -1] for o in outcomes)
    assert out["info"]["raw_rewards"].shape == (20, 2, 9)


def test_full_stack_selfplay_extended():
    """The thesis's stack, Symmetry(Reserved(FrameStack(Stats(env)))), on self-play with the
    extended encoding and filtered masks: the planes are the flipped stack of the last k frames
    plus the reserved channel, masks are flipped and not stacked, the terminal observation is
    the ended episode's (its frames, its reservations, its mode), and rows sampled from the
    flipped masks are never invalid in the engine."""
    k = 2
    config = env_lib.EnvConfig(encoding="extended", filtered_masks=True)
    base = SelfPlayWithFinalState(config)
    env = W.SymmetryAugmentation(W.ReservedPositionObs(W.FrameStack(W.StatsRecorder(base), k)))
    names = env.obs_channel_names
    c = obs_lib.num_channels("extended")
    assert len(names) == k * c + 1 and names[-1] == obs_lib.RESERVED_CHANNEL
    assert names[0] == "t-1/hp" and names[c] == "t-0/hp"
    assert len(sym.direction_groups(names)) == 5 * k
    game_params = load_map(MAP8).replace(max_cycles=jnp.asarray(12, jnp.int32))
    params = env_lib.make_params(game_params)

    def policy(key, obs):
        return jnp.stack([masks_lib.random_valid_rows(kk, obs.action_mask[i], obs.source_mask[i])
                          for i, kk in enumerate(jax.random.split(key))])

    steps = 30
    out = rollout(env, params, jax.random.PRNGKey(2), steps, policy)
    assert out["obs"].planes.shape == (steps, 2, 8, 8, k * c + 1)
    assert out["obs"].action_mask.shape == (steps, 2, 64, 78)
    assert not out["info"]["step_info"].invalid.any()
    assert out["info"]["step_info"].issued_type.max() > 0  # units did act
    done = np.flatnonzero(out["term"] | out["trunc"])
    assert done.tolist() == [11, 23]
    modes = out["state"].mode

    def expected(t, game_states, mode):
        """Flipped [frames..., reserved] of the states `game_states` (oldest first)."""
        p = [base.observe(params, g) for g in game_states]
        planes = jnp.concatenate([o.planes for o in p], axis=-1)
        res = obs_lib.reserved_cells(game_params, game_states[-1]).reshape(8, 8, 1)
        planes = jnp.concatenate([planes, jnp.broadcast_to(res, (2, 8, 8, 1)).astype(
            planes.dtype)], axis=-1)
        perm = sym.obs_channel_permutation(mode, names)
        mask, source = sym.flip_mask(p[-1].action_mask, p[-1].source_mask, mode, game_params)
        return sym.flip_obs(planes, mode, game_params, perm), mask, source

    games = out["state"].game
    for t in (0, 1, 5, done[0] + 1, done[0] + 2):
        first = t == 0 or t - 1 in done  # the stack was refilled at this reset
        frames = [at(games, t)] * k if first else [at(games, t - 1), at(games, t)]
        planes, mask, source = expected(t, frames, int(modes[t]))
        np.testing.assert_allclose(out["obs"].planes[t], planes, err_msg=f"step {t}")
        np.testing.assert_array_equal(out["obs"].action_mask[t], mask)
        np.testing.assert_array_equal(out["obs"].source_mask[t], source)
    # The terminal observation: the ended episode's last frames, the terminal state's
    # reservations, flipped with that episode's mode.
    for t in done:
        final_game = at(out["info"]["final_state"], t)
        planes, mask, _ = expected(t, [at(games, t), final_game], int(modes[t]))
        np.testing.assert_allclose(out["info"]["final_observation"].planes[t], planes)
        np.testing.assert_array_equal(out["info"]["final_observation"].action_mask[t], mask)
    # Stats flow through the stack, mode is redrawn per episode (drawn from the reset key).
    assert out["info"]["episode"].length[done].tolist() == [12, 12]


def test_modes_cover_all_four_and_can_be_restricted():
    params = env_lib.make_params(load_map(DUEL))
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    env = W.SymmetryAugmentation(env_lib.SelfPlayEnv())
    _, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    assert set(np.asarray(state.mode).tolist()) == {0, 1, 2, 3}
    env = W.SymmetryAugmentation(env_lib.SelfPlayEnv(), modes=(0, 3))
    _, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    assert set(np.asarray(state.mode).tolist()) == {0, 3}


def test_frame_stack_reset_fills_and_names():
    env = W.FrameStack(env_lib.SelfPlayEnv(), 3)
    params = env_lib.make_params(load_map(DUEL))
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    inner, _ = env_lib.SelfPlayEnv().reset(jax.random.PRNGKey(0), params)
    c = inner.planes.shape[-1]
    assert obs.planes.shape == inner.planes.shape[:-1] + (3 * c,)
    for i in range(3):
        np.testing.assert_array_equal(obs.planes[..., i * c:(i + 1) * c], inner.planes)
    np.testing.assert_array_equal(obs.action_mask, inner.action_mask)  # masks not stacked
    assert env.obs_channel_names[:2] == ("t-2/hp_0", "t-2/hp_1")


def test_bad_configurations_are_named():
    base = env_lib.SelfPlayEnv()
    with pytest.raises(ValueError, match="k must be an int >= 1"):
        W.FrameStack(base, 0)
    with pytest.raises(ValueError, match="gamma"):
        W.StatsRecorder(base, gamma=1.5)
    with pytest.raises(ValueError, match="modes"):
        W.SymmetryAugmentation(base, modes=(0, 4))
    with pytest.raises(ValueError, match="already has a 'reserved' channel"):
        W.ReservedPositionObs(env_lib.SelfPlayEnv(env_lib.EnvConfig(reserved_channel=True)))
    with pytest.raises(AttributeError, match="not the wrapped one"):
        W.FrameStack(base, 2).observe
    assert W.FrameStack(W.StatsRecorder(base), 2).unwrapped is base
    assert W.FrameStack(base, 2).num_players == 2


def test_reserved_obs_needs_the_terminal_state():
    """Without `info["final_state"]` the terminal observation's reservations are unknown: a
    clear error, not a silently wrong channel (unless the env reports it)."""
    params = env_lib.make_params(load_map(DUEL))
    env = W.ReservedPositionObs(env_lib.SelfPlayEnv())
    key = jax.random.PRNGKey(0)
    _, state = jax.eval_shape(env.reset, key, params)  # traced only: the error is a trace-time one
    action = jnp.zeros((2, 49, 7), jnp.int32)
    info = jax.eval_shape(env_lib.SelfPlayEnv().step, key, state.env_state, action, params)[5]
    if "final_state" in info:
        jax.eval_shape(env.step, key, state, action, params)
    else:
        with pytest.raises(ValueError, match="final_state"):
            jax.eval_shape(env.step, key, state, action, params)

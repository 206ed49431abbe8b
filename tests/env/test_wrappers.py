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
from jaxrts.env.batching import vmap_games
from jaxrts.env.maps import load_map, stack_params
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
    """`rollout_fn`, jitted, on the host."""
    return jax.device_get(jax.jit(lambda k: rollout_fn(env, params, k, steps, policy))(key))


def rollout_fn(env, params, key, steps, policy):
    """`steps` steps of `policy(key, obs)`; per step: the observation acted on, the state, the
    action, and the step's outputs."""

    def body(carry, k):
        obs, state = carry
        ka, ks = jax.random.split(k)
        action = policy(ka, obs)
        obs2, state2, reward, term, trunc, info = env.step(ks, state, action, params)
        return (obs2, state2), dict(obs=obs, state=state, action=action, reward=reward,
                                    term=term, trunc=trunc, info=info, state2=state2)

    obs, state = env.reset(key, params)
    return jax.lax.scan(body, (obs, state), jax.random.split(key, steps))[1]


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


def np_flip(values, mode, w, h, last=None):
    """numpy reference flip of `(..., Hp, Wp, X)` values on the true `w x h` board, then the
    last axis permuted by `last`."""
    out = np.array(values)
    region = out[..., :h, :w, :]
    if mode & 1:
        region = region[..., :, ::-1, :]
    if mode & 2:
        region = region[..., ::-1, :, :]
    out[..., :h, :w, :] = region
    return out if last is None else out[..., np.asarray(last)]


def test_full_stack_selfplay_extended_batched():
    """The thesis's stack, Symmetry(Reserved(FrameStack(Stats(env)))), on self-play with the
    extended encoding and filtered masks, batched with `vmap_games` over an 8x8 map and a 7x7 map
    padded to 8x8 (each env with its own mode and true size): the planes are the flipped stack of
    the last k frames plus the reserved channel, masks are flipped and not stacked, the terminal
    observation is the ended episode's (its frames, its reservations, its mode), padding stays
    zero, and rows sampled from the flipped masks are never invalid in the engine."""
    k = 2
    config = env_lib.EnvConfig(encoding="extended", filtered_masks=True)
    base = SelfPlayWithFinalState(config)
    env = W.SymmetryAugmentation(W.ReservedPositionObs(W.FrameStack(W.StatsRecorder(base), k)))
    names = env.obs_channel_names
    c = obs_lib.num_channels("extended")
    assert len(names) == k * c + 1 and names[-1] == obs_lib.RESERVED_CHANNEL
    assert names[0] == "t-0/hp" and names[c] == "t-1/hp"  # newest first
    assert len(sym.direction_groups(names)) == 5 * k
    maps = [load_map(MAP8), load_map(DUEL, pad_to=(8, 8))]
    sizes = [(8, 8), (7, 7)]
    params = env_lib.make_params(stack_params(
        [m.replace(max_cycles=jnp.asarray(12, jnp.int32)) for m in maps]))

    def policy(key, obs):
        return jnp.stack([masks_lib.random_valid_rows(kk, obs.action_mask[i], obs.source_mask[i])
                          for i, kk in enumerate(jax.random.split(key))])

    def run(key, p):
        """The wrapped rollout plus, per step, the bare env's view of the state acted on and of
        the terminal state, with their reserved cells."""

        def view(g):
            o = base.observe(p, g)
            return o, obs_lib.reserved_cells(p.game, g)

        def body(carry, kk):
            obs, state = carry
            ka, ks = jax.random.split(kk)
            action = policy(ka, obs)
            obs2, state2, reward, term, trunc, info = env.step(ks, state, action, p)
            return (obs2, state2), dict(
                obs=obs, mode=state.mode, term=term, trunc=trunc, view=view(state.game),
                final_view=view(info["final_state"]), final_obs=info["final_observation"],
                invalid=info["step_info"].invalid, issued=info["step_info"].issued_type,
                length=info["episode"].length)

        obs, state = env.reset(key, p)
        return jax.lax.scan(body, (obs, state), jax.random.split(key, steps))[1]

    steps = 30
    keys = jax.random.split(jax.random.PRNGKey(2), 2)
    batch = jax.device_get(jax.jit(vmap_games(run))(keys, params))
    assert not batch["invalid"].any()
    assert batch["issued"].max() > 0  # units did act
    assert batch["obs"].planes.shape == (2, steps, 2, 8, 8, k * c + 1)
    assert batch["obs"].action_mask.shape == (2, steps, 2, 64, 78)
    # The 7x7 map's padding row and column are zero in every view, whatever the mode.
    assert not batch["obs"].planes[1, :, :, 7].any() and not batch["obs"].planes[1, :, :, :, 7].any()
    for i, (h, w) in enumerate(sizes):
        out = at(batch, i)
        done = np.flatnonzero(out["term"] | out["trunc"])
        if i == 0:
            assert done.tolist() == [11, 23] and out["length"][done].tolist() == [12, 12]
        view, final_view = out["view"], out["final_view"]

        def expected(frames, reserved, mode):
            """Flipped [frames..., reserved] (frames: plane arrays, newest first)."""
            res = np.broadcast_to(reserved.reshape(1, 8, 8, 1), (2, 8, 8, 1))
            planes = np.concatenate(list(frames) + [res.astype(np.float32)], axis=-1)
            return np_flip(planes, mode, w, h, sym.obs_channel_permutation(mode, names))

        def mask_of(o, mode):
            m = o.action_mask.reshape(2, 8, 8, 78)
            return np_flip(m, mode, w, h, sym.MASK_PERM[mode]).reshape(2, 64, 78)

        for t in range(steps):
            m = int(out["mode"][t])
            first = t == 0 or t - 1 in done  # the stack was refilled at this reset
            now = view[0].planes[t]
            frames = [now] * k if first else [now, view[0].planes[t - 1]]
            np.testing.assert_array_equal(out["obs"].planes[t],
                                          expected(frames, view[1][t], m), err_msg=f"{i} {t}")
            np.testing.assert_array_equal(out["obs"].action_mask[t], mask_of(at(view[0], t), m))
            np.testing.assert_array_equal(
                out["obs"].source_mask[t],
                np_flip(view[0].source_mask[t].reshape(2, 8, 8, 1), m, w, h).reshape(2, 64))
            # The terminal observation: the ended episode's last frames, the terminal state's
            # reservations, flipped with that episode's mode (equal to the next view if not done).
            final = [final_view[0].planes[t], now]
            np.testing.assert_array_equal(out["final_obs"].planes[t],
                                          expected(final, final_view[1][t], m))
            np.testing.assert_array_equal(out["final_obs"].action_mask[t],
                                          mask_of(at(final_view[0], t), m))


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
    assert env.obs_channel_names[:2] == ("t-0/hp_0", "t-0/hp_1")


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


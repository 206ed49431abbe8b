"""Observations (`jaxrts.env.observation`).

The 27 gym planes of both players are checked against Java's `getMatrixObservation` every cycle
on the twelve maps by `tests/env/test_masks.py::test_rl_interface_matches_java` (one lockstep
game checks masks, planes and rewards together). Here:

- the layout: channel names and index constants, `num_channels`;
- both encodings of both players, every option, against a per-unit numpy reference written from
  the Java sources (gym's `getMatrixObservation` + one-hot; the thesis's
  `GameStateWrapper.getVectorObservation` + `_encode_extended_obs_batch`) on states of random
  games with every kind of pending action;
- padding: a padded map's observation is the unpadded one on the true board and zero (or a wall
  cell, `pad_as_wall`) elsewhere; ownership is relative to the observer.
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

from jaxrts.env import game, masks as M, observation as O
from jaxrts.env.state import ATTACK, MOVE, NONE, PRODUCE, AgentRows

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
BARRACKS16 = "maps/16x16/TwoBasesBarracks16x16.xml"
OPTIONS = [dict(encoding=e, terrain_planes=t, reserved_channel=r)
           for e in ("standard", "extended") for t in (True, False) for r in (False, True)
           if not (e == "extended" and not t)]


def test_layout():
    assert O.num_channels("standard") == 29
    assert O.num_channels("standard", terrain_planes=False) == 27
    assert O.num_channels("standard", reserved_channel=True) == 30
    assert O.num_channels("extended") == 73
    assert O.num_channels("extended", reserved_channel=True) == 74
    for enc in O.ENCODINGS:
        names = O.channel_names(enc, True, True)
        assert len(set(names)) == len(names)
        assert names[-1] == O.RESERVED_CHANNEL
    std = O.STANDARD_CHANNELS
    assert std[O.HP] == "hp_0" and std[O.RESOURCES] == "resources_0"
    assert std[O.OWNER:O.OWNER + 3] == ("owner_none", "owner_self", "owner_enemy")
    assert std[O.UNIT_TYPE] == "type_empty" and std[O.UNIT_TYPE + 1] == "type_resource"
    assert std[O.ACTION] == "action_none" and std[O.TERRAIN:] == O.TERRAIN_CHANNELS
    assert sum(O.GYM_NUM_PLANES) == O.NUM_GYM_CHANNELS
    ext = O.EXTENDED_CHANNELS
    expect = {O.EXT_HP: "hp", O.EXT_RESOURCES: "resources", O.EXT_OWNER: "owner_none",
              O.EXT_UNIT_TYPE: "type_empty", O.EXT_UNIT_TYPE + O.EXT_PENDING_TYPE: "type_pending",
              O.EXT_ACTION: "action_none", O.EXT_MOVE_DIR: "move_idle",
              O.EXT_HARVEST_DIR: "harvest_idle", O.EXT_RETURN_DIR: "return_idle",
              O.EXT_PRODUCE_DIR: "produce_dir_idle", O.EXT_PRODUCE_TYPE: "produce_type_idle",
              O.EXT_ATTACK_DIR: "attack_idle", O.EXT_ATTACK_DIR + 5: "attack_ranged",
              O.EXT_ETA: "eta", O.EXT_TERRAIN: "terrain_passable",
              O.EXT_MY_RESOURCES: "my_resources", O.EXT_OPP_RESOURCES: "opp_resources",
              O.NUM_EXTENDED_CHANNELS - 1: "opp_resources_ge32"}
    for i, name in expect.items():
        assert ext[i] == name, (i, ext[i], name)
    with pytest.raises(ValueError, match="encoding"):
        O.num_channels("onehot")


# ------------------------------------------------------------------------------------------------
# numpy reference, one unit at a time.

DX, DY = (0, 1, 0, -1), (-1, 0, 1, 0)


def reference(params, state, player, encoding="standard", terrain_planes=True,
              reserved_channel=False, pad_as_wall=False):
    s = jax.tree.map(np.asarray, state)
    hp_, wp = params.padded_height, params.padded_width
    w, h = int(params.width), int(params.height)
    terrain = np.asarray(params.terrain)
    reserved = np.zeros((hp_, wp), bool)
    for i in np.flatnonzero(s.alive & s.busy):
        if s.action_type[i] in (MOVE, PRODUCE):
            d = int(s.action_dir[i])
            reserved[s.y[i] + DY[d], s.x[i] + DX[d]] = True
    # Raw features per cell, as the Java sources write them (empty cells keep the defaults).
    f = {k: np.zeros((hp_, wp), np.int64) for k in
         ("hp", "res", "owner", "type", "action", "move", "harvest", "ret", "pdir", "ptype",
          "attack", "eta")}
    for i in np.flatnonzero(s.alive):
        x, y = int(s.x[i]), int(s.y[i])
        f["hp"][y, x] = s.hp[i]
        f["res"][y, x] = s.resources[i]
        f["owner"][y, x] = 0 if s.owner[i] < 0 else (1 if s.owner[i] == player else 2)
        f["type"][y, x] = s.unit_type[i] + 1
        if s.busy[i]:
            t = int(s.action_type[i])
            f["action"][y, x] = t
            key = {1: "move", 2: "harvest", 3: "ret", 4: "pdir"}.get(t)
            if key:
                f[key][y, x] = s.action_dir[i] + 1
            if t == PRODUCE:
                f["ptype"][y, x] = s.action_produce_type[i] + 1
            if t == ATTACK:
                rel = (int(s.action_target_x[i]) - x, int(s.action_target_y[i]) - y)
                f["attack"][y, x] = {(0, -1): 1, (1, 0): 2, (0, 1): 3, (-1, 0): 4}.get(rel, 5)
            f["eta"][y, x] = min(max(int(s.action_start[i] + s.action_duration[i] - s.time), 0),
                                 255)
    board = np.zeros((hp_, wp), bool)
    board[:h, :w] = True
    wall = (terrain != 0) & board
    if pad_as_wall:
        wall |= ~board
    one = lambda v, n: np.eye(n)[np.clip(v, 0, n - 1)]  # noqa: E731
    if encoding == "standard":
        parts = [one(f["hp"], 5), one(f["res"], 5), one(f["owner"], 3), one(f["type"], 8),
                 one(f["action"], 6)]
        if terrain_planes:
            parts.append(np.stack([~wall, wall], -1))
    else:
        typ = np.where(reserved, 8, f["type"])
        r = s.player_resources
        glob = []
        for p in (player, 1 - player):
            glob += [min(r[p] / 32.0, 1.0)] + [float(r[p] >= t) for t in (1, 2, 3, 5, 10, 32)]
        parts = [np.clip(f["hp"] / 10.0, 0, 1)[..., None], np.clip(f["res"] / 40.0, 0, 1)[..., None],
                 (f["res"] >= 1)[..., None], one(f["owner"], 3), one(typ, 9), one(f["action"], 6),
                 one(f["move"], 5), one(f["harvest"], 5), one(f["ret"], 5), one(f["pdir"], 5),
                 one(f["ptype"], 8), one(f["attack"], 6), (f["eta"] / 255.0)[..., None],
                 (f["eta"] >= 5)[..., None], (f["eta"] >= 10)[..., None], (~wall)[..., None],
                 np.broadcast_to(np.array(glob), (hp_, wp, 14))]
    if reserved_channel:
        parts.append(reserved[..., None])
    out = np.concatenate([np.asarray(p, np.float64) for p in parts], -1)
    if not pad_as_wall:
        out[~board] = 0
    return out


@functools.lru_cache(maxsize=None)
def _observe_fn(map_path, pad, opts):
    params = H.params_for(map_path, pad)
    opts = dict(opts)
    return jax.jit(lambda s, p: O.observe(params, s, p, **opts))


@functools.lru_cache(maxsize=None)
def _random_states(map_path, pad, seed, cycles, every):
    """Snapshots of a random self-play game (rows uniform under the filtered masks)."""
    params = H.params_for(map_path, pad)

    @jax.jit
    def step(key, state):
        k0, k1 = jax.random.split(key)
        rows = [M.random_valid_rows(k, *M.action_masks(params, state, p, filtered=True))
                for k, p in ((k0, 0), (k1, 1))]
        return game.step_and_reset(params, state, AgentRows(rows[0]), AgentRows(rows[1]))[0]

    state = H.INIT(params)
    key = jax.random.PRNGKey(seed)
    out = []
    for t in range(cycles):
        key, k = jax.random.split(key)
        state = step(k, state)
        if t % every == every - 1:
            out.append(state)
    return out


@pytest.mark.parametrize("map_path", [MAP8, BARRACKS16], ids=["8x8", "barracks16"])
def test_observe_matches_reference(map_path):
    """Both players and every option combination (one combination per snapshot, in rotation)
    on snapshots of a random game every 7 cycles, where units have every kind of pending
    action."""
    params = H.params_for(map_path)
    # The snapshots must show pending moves, harvests, returns and produces (and attacks on the
    # small map, where the random players meet); random games reach them by chance, so further
    # seeds are played (every snapshot checked) until they have.
    expect = {MOVE, 2, 3, PRODUCE} | ({ATTACK} if map_path == MAP8 else set())
    seen_actions = set()
    for seed in range(4):
        seen_actions |= _check_snapshots(map_path, params, _random_states(map_path, None, seed,
                                                                          420, 7))
        if expect <= seen_actions:
            break
    assert expect <= seen_actions, seen_actions


def _check_snapshots(map_path, params, states):
    """`test_observe_matches_reference` on `states`; returns the pending action types seen."""
    seen_actions = set()
    for i, state in enumerate(states):
        opts = OPTIONS[i % len(OPTIONS)]
        fn = _observe_fn(map_path, None, tuple(sorted(opts.items())))
        for p in (0, 1):
            ours = np.asarray(fn(state, p))
            assert ours.dtype == (np.uint8 if opts["encoding"] == "standard" else np.float32)
            assert ours.shape[-1] == O.num_channels(**opts)
            ref = reference(params, state, p, **opts)
            bad = np.argwhere(~np.isclose(ours, ref, atol=1e-6))
            if len(bad):
                y, x, k = bad[0]
                names = O.channel_names(**opts)
                raise AssertionError(f"{opts} player {p} t={int(state.time)} cell ({x},{y}) "
                                     f"{names[k]}: jax={ours[y, x, k]} ref={ref[y, x, k]}")
        s = jax.tree.map(np.asarray, state)
        seen_actions |= set(s.action_type[s.alive & s.busy].tolist())
    return seen_actions


@pytest.mark.parametrize("encoding", ["standard", "extended"])
def test_padding_zero_or_wall(encoding):
    """A padded map: the true board reads as the reference reads the same state, padding is all
    zero, or with `pad_as_wall` exactly what an on-board wall cell reads."""
    pad = (11, 10)
    states = _random_states(MAP8, pad, 3, 120, 40)
    params = H.params_for(MAP8, pad)
    for wall in (False, True):
        opts = (("encoding", encoding), ("pad_as_wall", wall), ("reserved_channel", True))
        fn = _observe_fn(MAP8, pad, opts)
        for state in states:
            ours = np.asarray(fn(state, 0))
            assert np.allclose(ours, reference(params, state, 0, encoding, True, True, wall))
            outside = np.concatenate([ours[8:].reshape(-1, ours.shape[-1]),
                                      ours[:8, 8:].reshape(-1, ours.shape[-1])])
            if wall:
                passable = (O.TERRAIN if encoding == "standard" else O.EXT_TERRAIN)
                assert (outside[:, passable] == 0).all()
                if encoding == "standard":
                    assert (outside[:, O.TERRAIN + 1] == 1).all()
                    assert (outside[:, O.UNIT_TYPE] == 1).all()  # an empty cell
            else:
                assert not outside.any()


def test_ownership_relative_to_observer():
    """Own units are owner_self for whoever observes, enemies owner_enemy, resources owner_none
    for both players (no 0.6.0 player-1 bug)."""
    state = _random_states(MAP8, None, 1, 60, 60)[0]
    fn = _observe_fn(MAP8, None, (("encoding", "standard"),))
    o0, o1 = np.asarray(fn(state, 0)), np.asarray(fn(state, 1))
    own0, enemy0 = o0[..., O.OWNER + 1], o0[..., O.OWNER + 2]
    assert np.array_equal(own0, o1[..., O.OWNER + 2]) and np.array_equal(enemy0, o1[..., O.OWNER + 1])
    resource = o0[..., O.UNIT_TYPE + 1] == 1
    assert resource.any()
    assert (o0[resource][:, O.OWNER] == 1).all() and (o1[resource][:, O.OWNER] == 1).all()


def test_observe_traced_player_and_vmap():
    """`player` may be traced (alternating seats) and a batch of maps of one padded size vmaps."""
    maps = (MAP8, "maps/8x8/FourBasesWorkers8x8.xml")
    padded = [H.params_for(m, (8, 8)) for m in maps]
    batch = jax.tree.map(lambda *a: jnp.stack(a), *padded)
    states = jax.vmap(game.init)(batch)
    players = jnp.array([0, 1])
    obs = jax.jit(jax.vmap(lambda p, s, pl: O.observe(p, s, pl, encoding="extended")))(
        batch, states, players)
    for i, (p, pl) in enumerate(zip(padded, (0, 1))):
        ref = reference(p, game.init(p), pl, "extended")
        assert np.allclose(np.asarray(obs[i]), ref)

"""Symmetry flips (`jaxrts.env.symmetry`): exact equivariance of observations, masks, actions and
the engine step, for every mode, on padded boards.

States are random boards (random walls, units of every type and owner, random hp, loads and
resources, random true size inside one padded size) played forward with random LEGAL actions
chosen so that the step is order-free by construction: every MOVE/PRODUCE destination of a step is
distinct and outside the pending reservations, and each player's produces are affordable on top of
its pending costs, so no row is dropped whatever the decode order. Steps whose cycle still has two
ready actions touching one cell (or two produces competing for the lowest free slot), which the
engine resolves by insertion order, are excluded from the next-state comparison and counted.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.env import game, issue as issue_lib, rules, symmetry as sym
from jaxrts.env import masks as masks_lib, observation as obs_lib
from jaxrts.env.maps import load_map
from jaxrts.env.state import (ATTACK, HARVEST, MOVE, NONE, PRODUCE, RETURN, AgentRows,
                              GameState)
from jaxrts.env.units import BASE, BARRACKS, HEAVY, LIGHT, RANGED, RESOURCE, WORKER

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
HP, WP = 8, 9  # one padded shape for every random board: one compile per jitted function
MODES = jnp.arange(sym.NUM_MODES)

# Every candidate action of a cell, as GridNet rows (unused components filled per step).
_CANDIDATES = ([[NONE, 0, 0, 0, 0, 0, 0]]
               + [[MOVE, d, 0, 0, 0, 0, 0] for d in range(4)]
               + [[HARVEST, 0, d, 0, 0, 0, 0] for d in range(4)]
               + [[RETURN, 0, 0, d, 0, 0, 0] for d in range(4)]
               + [[PRODUCE, 0, 0, 0, d, p, 0] for d in range(4) for p in range(7)]
               + [[ATTACK, 0, 0, 0, 0, 0, k] for k in range(49)])
CANDIDATES = np.array(_CANDIDATES, np.int32)
ROW_HIGH = np.array(rules.ROW_HIGH)


# ---------------------------------------------------------------------------------------------
# Reference masks and legality from the engine's own rules (`rules.is_legal_units`).

def legal_table(params, state):
    """`(cells, len(CANDIDATES))`: candidate `j` is legal for the idle unit on the cell (False on
    cells without an idle unit), and the cell's owner (-1 none)."""
    cells = params.padded_height * params.padded_width
    occ = state.occupancy.astype(jnp.int32)
    slot = jnp.maximum(occ, 0)
    c = jnp.arange(cells, dtype=jnp.int32)
    xs, ys = c % params.padded_width, c // params.padded_width
    k = CANDIDATES.shape[0]

    def b(a):
        return jnp.broadcast_to(a[:, None], (cells, k))

    units = rules.Units(unit_type=b(state.unit_type[slot].astype(jnp.int32)),
                        owner=b(state.owner[slot].astype(jnp.int32)), x=b(xs), y=b(ys),
                        resources=b(state.resources[slot]))
    act = rules.decode_row(jnp.asarray(CANDIDATES)[None], xs[:, None], ys[:, None])
    legal = rules.is_legal_units(params, state, units, act)
    idle = (occ >= 0) & state.alive[slot] & ~state.busy[slot]
    owner = jnp.where(occ >= 0, state.owner[slot].astype(jnp.int32), -1)
    return legal & idle[:, None], owner


def engine_mask(params, state, player):
    """A getMasks-shaped `(cells, 78)` mask and source mask built from engine legality: a type
    bit where some action of that type is legal, each direction/produce-type/attack bit where
    an action using it is legal. It stands in for `masks.action_masks` as an independent
    reference whose flip behaviour follows from the rules alone."""
    legal, owner = legal_table(params, state)
    legal = legal & (owner == player)[:, None]
    source = jnp.any(legal, axis=1)
    move, harvest, ret = legal[:, 1:5], legal[:, 5:9], legal[:, 9:13]
    produce = legal[:, 13:41].reshape(-1, 4, 7)
    attack = legal[:, 41:90]
    types = jnp.stack([legal[:, 0], move.any(1), harvest.any(1), ret.any(1),
                       produce.any((1, 2)), attack.any(1)], axis=1)
    mask = jnp.concatenate([types, move, harvest, ret, produce.any(2), produce.any(1), attack],
                           axis=1)
    return mask, source


# ---------------------------------------------------------------------------------------------
# Random boards and order-free random actions.

def random_params(seed: int):
    """A random board on the padded (HP, WP) grid: true size W x H in [5..WP] x [5..HP], about
    12% walls, two economy clusters in opposite corners, about 45% of the other free cells
    holding a unit of a random type and owner, and short random action durations."""
    rng = np.random.default_rng(seed)
    base = load_map(MAP8, pad_to=(HP, WP))
    w, h = int(rng.integers(5, WP + 1)), int(rng.integers(5, HP + 1))
    terrain = np.ones((HP, WP), np.int8)
    terrain[:h, :w] = (rng.random((h, w)) < 0.12).astype(np.int8)
    n = HP * WP
    alive = np.zeros(n, bool)
    utype, owner = np.zeros(n, np.int8), np.full(n, -1, np.int8)
    xs, ys, hp = np.zeros(n, np.int16), np.zeros(n, np.int16), np.zeros(n, np.int16)
    res = np.zeros(n, np.int32)
    max_hp = np.asarray(base.utt.hp)
    i = 0
    # Two economy clusters, so that harvests and returns happen: a Resource, an empty Worker, a
    # Base and a loaded Worker in a row (or column), owned by player 0 and by player 1.
    placed = np.zeros((HP, WP), bool)
    for p, (cx, cy) in enumerate(((0, 0), (w - 1, h - 1))):
        vertical = bool(rng.integers(0, 2))
        for k, (t, r) in enumerate(((RESOURCE, 5), (WORKER, 0), (BASE, 0), (WORKER, 1))):
            x, y = (cx, cy + (k if p == 0 else -k)) if vertical else (cx + (k if p == 0 else -k), cy)
            terrain[y, x] = 0
            alive[i], utype[i], xs[i], ys[i] = True, t, x, y
            owner[i] = -1 if t == RESOURCE else p
            hp[i], res[i] = max_hp[t], r
            placed[y, x] = True
            i += 1
    for y in range(h):
        for x in range(w):
            if terrain[y, x] or placed[y, x] or rng.random() > 0.45:
                continue
            t = int(rng.choice([RESOURCE, RESOURCE, BASE, BASE, BARRACKS, WORKER, WORKER,
                                WORKER, WORKER, LIGHT, HEAVY, RANGED, RANGED]))
            alive[i], utype[i], xs[i], ys[i] = True, t, x, y
            owner[i] = -1 if t == RESOURCE else int(rng.integers(0, 2))
            hp[i] = int(rng.integers(1, max_hp[t] + 1))
            res[i] = (int(rng.integers(1, 4)) if t == RESOURCE
                      else int(rng.random() < 0.5) if t == WORKER else 0)
            i += 1
    # Short random durations (the rules read them from the table), so that produces, harvests
    # and attacks complete within a short test game.
    utt = base.utt
    utt = utt.replace(**{f: jnp.asarray(rng.integers(lo, hi, 7).astype(np.int32)) for f, lo, hi in (
        ("move_time", 1, 4), ("attack_time", 1, 4), ("harvest_time", 1, 5),
        ("return_time", 1, 4), ("produce_time", 2, 9))})
    return base.replace(
        utt=utt, width=jnp.asarray(w, jnp.int32), height=jnp.asarray(h, jnp.int32),
        terrain=jnp.asarray(terrain), init_alive=jnp.asarray(alive),
        init_type=jnp.asarray(utype), init_owner=jnp.asarray(owner), init_x=jnp.asarray(xs),
        init_y=jnp.asarray(ys), init_hp=jnp.asarray(hp), init_resources=jnp.asarray(res),
        init_player_resources=jnp.asarray(rng.integers(0, 12, 2).astype(np.int32)))


def _dest(x, y, d):
    return x + (0, 1, 0, -1)[d], y + (-1, 0, 1, 0)[d]


def order_free_rows(rng, params, state, legal, owner):
    """Both players' rows `(2, cells, 7)`: random garbage everywhere (the decoder ignores rows of
    cells without an idle unit; an action ignores its unused components), and for each idle unit
    a random legal action (NONE a quarter of the time) whose destination is free of pending and
    already chosen reservations and whose produce cost fits the player's budget."""
    cells = HP * WP
    rows = (rng.integers(0, 1 << 30, (2, cells, 7)) % ROW_HIGH).astype(np.int32)
    st = jax.tree.map(np.asarray, state)
    cost = np.asarray(params.utt.cost)
    taken = set()
    budget = st.player_resources.astype(int).copy()
    for s in np.nonzero(st.alive & st.busy)[0]:
        t = int(st.action_type[s])
        if t in (MOVE, PRODUCE):
            taken.add(_dest(int(st.x[s]), int(st.y[s]), int(st.action_dir[s])))
        if t == PRODUCE:
            budget[st.owner[s]] -= cost[st.action_produce_type[s]]
    for c in rng.permutation(cells):
        p = int(owner[c])
        choices = np.nonzero(legal[c])[0]
        if p < 0 or choices.size == 0:
            continue
        x, y = int(c % WP), int(c // WP)
        # Uniform over the legal action types first, so the rare ones (RETURN, PRODUCE) are
        # issued as often as moves.
        types = CANDIDATES[choices, 0]
        order = rng.permutation(np.unique(types[types != NONE]))
        choices = np.concatenate([rng.permutation(choices[types == t]) for t in order]
                                 + [np.zeros(0, np.int64)])
        pick = 0  # NONE is always legal
        if rng.random() > 0.25:
            for j in choices:
                t = int(CANDIDATES[j, 0])
                if t in (MOVE, PRODUCE):
                    d = int(CANDIDATES[j, 1 if t == MOVE else 4])
                    if _dest(x, y, d) in taken:
                        continue
                    if t == PRODUCE and cost[CANDIDATES[j, 5]] > budget[p]:
                        continue
                    taken.add(_dest(x, y, d))
                    if t == PRODUCE:
                        budget[p] -= cost[CANDIDATES[j, 5]]
                pick = j
                break
        row = CANDIDATES[pick].copy()
        t = row[0]
        used = {NONE: (), MOVE: (1,), HARVEST: (2,), RETURN: (3,), PRODUCE: (4, 5),
                ATTACK: (6,)}[int(t)]
        for i in range(1, 7):
            if i in used:
                rows[p, c, i] = row[i]
        rows[p, c, 0] = t
    return rows


# ---------------------------------------------------------------------------------------------
# Comparing the two frames.

_DIR_TYPES = jnp.array([MOVE, HARVEST, RETURN, PRODUCE])


def meaningful(state: GameState, issued_at):
    """The state with the fields the engine never reads zeroed (the direction of a NONE/ATTACK,
    the target of a non-ATTACK) and the insertion numbers of this step's rows zeroed: the decoder
    numbers rows by cell, and cell order is what a flip changes (their relative order is tested
    not to matter by the order-free construction)."""
    t = state.action_type.astype(jnp.int32)
    attack = t == ATTACK
    return state.replace(
        action_dir=jnp.where(jnp.isin(t, _DIR_TYPES), state.action_dir, 0),
        action_target_x=jnp.where(attack, state.action_target_x, 0),
        action_target_y=jnp.where(attack, state.action_target_y, 0),
        action_seq=jnp.where(state.action_start == issued_at, 0, state.action_seq))


def contested(params, issued: GameState):
    """Does this cycle's ready set have two actions touching one cell (an actor's own cell, a
    move or produce destination, a harvest/return/attack target), or two produces (the new unit
    takes the lowest free slot in execution order)? Then the result may depend on insertion
    order, which a flip changes."""
    cells = params.padded_height * params.padded_width
    time = issued.time + 1
    t = issued.action_type.astype(jnp.int32)
    ready = issued.alive & issued.busy & (issued.action_start + issued.action_duration <= time) & (
        t != NONE)
    x, y = issued.x.astype(jnp.int32), issued.y.astype(jnp.int32)
    nx, ny = rules.neighbour(x, y, issued.action_dir.astype(jnp.int32))
    tx = jnp.where(t == ATTACK, issued.action_target_x.astype(jnp.int32), nx)
    ty = jnp.where(t == ATTACK, issued.action_target_y.astype(jnp.int32), ny)
    own = jnp.where(ready, rules.flat_cell(params, x, y), cells)
    other = jnp.where(ready, rules.flat_cell(params, tx, ty), cells)
    counts = jnp.zeros((cells + 1,), jnp.int32).at[own].add(1).at[other].add(1)
    executed = jnp.stack([jnp.sum(ready & (t == k)) for k in range(6)])
    return jnp.any(counts[:cells] > 1) | (jnp.sum(ready & (t == PRODUCE)) > 1), executed


def _step_both(params, state, rows):
    return game.step(params, state, AgentRows(rows[0]), AgentRows(rows[1]))


@jax.jit
def check_step(params, state, rows):
    """For every mode at once: flip(step(s, a)) vs step(flip(s), flip(a)) (the flipped state
    played on the flipped map), per state field, plus
    the StepInfo fields; and whether the cycle was contested."""
    nxt, info = _step_both(params, state, rows)
    trace = issue_lib.IssueTrace.empty(params.num_slots)
    issued, _ = issue_lib.issue_agent_players(
        params, state, ((0, AgentRows(rows[0])), (1, AgentRows(rows[1]))), trace)

    def per_mode(mode):
        f_next, f_info = _step_both(sym.flip_params(params, mode),
                                    sym.flip_state(params, state, mode),
                                    sym.flip_action(rows, mode, params))
        want = meaningful(sym.flip_state(params, nxt, mode), state.time)
        got = meaningful(f_next, state.time)
        same = {k: jnp.array_equal(getattr(want, k), getattr(got, k))
                for k in GameState.__dataclass_fields__}
        tx, ty = sym.flip_xy(mode, params, info.issued_target_x, info.issued_target_y)
        atk = info.issued_type == ATTACK
        same["info.issued_target"] = jnp.array_equal(
            jnp.where(atk, tx, info.issued_target_x), f_info.issued_target_x) & jnp.array_equal(
            jnp.where(atk, ty, info.issued_target_y), f_info.issued_target_y)
        for k in ("issued_type", "issued_produce_type", "dropped", "invalid", "cancelled",
                  "winner", "terminated", "truncated"):
            same["info." + k] = jnp.array_equal(getattr(info, k), getattr(f_info, k))
        return same

    cont, executed = contested(params, issued)
    return jax.vmap(per_mode)(MODES), cont, executed, nxt, info


MASK_KINDS = ("engine legality", "action_masks", "action_masks filtered")
OBS_KINDS = (dict(encoding="standard", terrain_planes=True, reserved_channel=True),
             dict(encoding="standard", terrain_planes=False, reserved_channel=False),
             dict(encoding="extended", reserved_channel=True, pad_as_wall=True))


def _masks(kind, params, state, player):
    if kind == "engine legality":
        return engine_mask(params, state, player)
    return masks_lib.action_masks(params, state, player, filtered=kind.endswith("filtered"))


@jax.jit
def check_masks_and_obs(params, state):
    """For every mode and both players: flip_mask(mask(s)) vs mask(flip(s)) for each of
    MASK_KINDS, and flip_obs(observe(s)) vs observe(flip(s)) for each of OBS_KINDS. Returns bools
    (modes, players, kinds)."""

    def per_mode(mode):
        fp = sym.flip_params(params, mode)
        fs = sym.flip_state(params, state, mode)
        out = []
        for p in (0, 1):
            row = []
            for kind in MASK_KINDS:
                m, src = _masks(kind, params, state, p)
                fm, fsrc = sym.flip_mask(m, src, mode, params)
                gm, gsrc = _masks(kind, fp, fs, p)
                row.append(jnp.array_equal(fm, gm) & jnp.array_equal(fsrc, gsrc))
            for kw in OBS_KINDS:
                perm = sym.obs_channel_permutation(mode, obs_lib.channel_names(
                    kw["encoding"], kw.get("terrain_planes", True), kw["reserved_channel"]))
                planes = obs_lib.observe(params, state, p, **kw)
                row.append(jnp.array_equal(sym.flip_obs(planes, mode, params, perm),
                                           obs_lib.observe(fp, fs, p, **kw)))
            out.append(jnp.stack(row))
        return jnp.stack(out)

    return jax.vmap(per_mode)(MODES)


legal_table_jit = jax.jit(legal_table)


def _play(seed: int, steps: int):
    """Yield (params, state, rows, check results) along a random order-free game."""
    rng = np.random.default_rng(1000 + seed)
    params = random_params(seed)
    state = jax.jit(game.init)(params)
    for _ in range(steps):
        legal, owner = jax.device_get(legal_table_jit(params, state))
        rows = order_free_rows(rng, params, state, legal, owner)
        same, cont, executed, nxt, info = check_step(params, state, jnp.asarray(rows))
        yield params, state, rows, jax.device_get(same), bool(cont), np.asarray(executed), info
        if bool(info.terminated):
            break
        state = nxt


# ---------------------------------------------------------------------------------------------
# Tables and pure geometry.

def test_tables_are_the_flips():
    # Directions UP, RIGHT, DOWN, LEFT.
    assert sym.DIR_PERM.tolist() == [[0, 1, 2, 3], [0, 3, 2, 1], [2, 1, 0, 3], [2, 3, 0, 1]]
    k = lambda dx, dy: (3 + dy) * 7 + (3 + dx)  # noqa: E731
    for dx in range(-3, 4):
        for dy in range(-3, 4):
            assert sym.ATTACK_PERM[1, k(dx, dy)] == k(-dx, dy)
            assert sym.ATTACK_PERM[2, k(dx, dy)] == k(dx, -dy)
            assert sym.ATTACK_PERM[3, k(dx, dy)] == k(-dx, -dy)
    assert (sym.ATTACK_PERM[:, 24] == 24).all()  # the unit's own cell
    # Mask layout: types and produce types stay, each direction block and the attack grid move.
    m = sym.MASK_PERM
    assert (m[:, :6] == np.arange(6)).all() and (m[:, 22:29] == np.arange(22, 29)).all()
    for start in (6, 10, 14, 18):
        assert (m[1, start:start + 4] == start + np.array([0, 3, 2, 1])).all()
        assert (m[2, start:start + 4] == start + np.array([2, 1, 0, 3])).all()
    assert (m[3, 29:] == 29 + sym.ATTACK_PERM[3]).all()
    with pytest.raises(ValueError, match="symmetry mode must be 0..3"):
        sym.flip_action(jnp.zeros((HP * WP, 7), jnp.int32), 4, random_params(0))


@pytest.mark.parametrize("mode", range(4))
def test_flip_obs_mirrors_only_the_true_board(mode):
    params = random_params(3)
    w, h = int(params.width), int(params.height)
    planes = np.random.default_rng(mode).integers(0, 255, (2, HP, WP, 5)).astype(np.uint8)
    got = np.asarray(sym.flip_obs(jnp.asarray(planes), mode, params))
    want = planes.copy()
    region = want[:, :h, :w]
    if mode & 1:
        region = region[:, :, ::-1]
    if mode & 2:
        region = region[:, ::-1]
    want[:, :h, :w] = region
    np.testing.assert_array_equal(got, want)
    # Padding untouched, and flipping twice is the identity.
    np.testing.assert_array_equal(got[:, h:], planes[:, h:])
    np.testing.assert_array_equal(got[:, :, w:], planes[:, :, w:])
    np.testing.assert_array_equal(np.asarray(sym.flip_obs(jnp.asarray(got), mode, params)),
                                  planes)


def test_channel_permutation_moves_direction_groups():
    groups = [[2, 3, 4, 5], [10, 11, 12, 13]]
    for mode in range(4):
        perm = np.asarray(sym.channel_permutation(mode, groups, 16))
        assert (perm[perm] == np.arange(16)).all()
        for g in groups:
            assert (perm[g] == np.asarray(g)[sym.DIR_PERM[mode]]).all()
        rest = [c for c in range(16) if c not in sum(groups, [])]
        assert (perm[rest] == rest).all()
    with pytest.raises(ValueError, match="4 channel"):
        sym.channel_permutation(0, [[1, 2, 3]], 16)


@pytest.mark.parametrize("mode", range(4))
def test_unflip_flip_action_is_exact(mode):
    """unflip(flip(a)) == a for any rows, in range or not; and a flipped row means the mirrored
    action: its unit's cell is mirrored, a move RIGHT becomes LEFT under a horizontal flip, an
    attack at (dx, dy) one at the mirrored offset."""
    params = random_params(5)
    rng = np.random.default_rng(mode)
    rows = (rng.integers(0, 1 << 30, (2, HP * WP, 7)) % ROW_HIGH).astype(np.int32)
    rows[0, :5] = rng.integers(-3, 100, (5, 7))  # out of range: passed through unchanged
    flipped = sym.flip_action(jnp.asarray(rows), mode, params)
    np.testing.assert_array_equal(np.asarray(sym.unflip_action(flipped, mode, params)), rows)
    w, h = int(params.width), int(params.height)
    x, y = 1, 2
    fx, fy = (w - 1 - x if mode & 1 else x), (h - 1 - y if mode & 2 else y)
    one = np.zeros((HP * WP, 7), np.int32)
    one[y * WP + x] = [MOVE, 1, 1, 3, 0, 5, (3 + 2) * 7 + (3 + 1)]  # move right, attack (1, 2)
    got = np.asarray(sym.flip_action(jnp.asarray(one), mode, params))[fy * WP + fx]
    right = 3 if mode & 1 else 1
    assert got.tolist() == [MOVE, right, right, 1 if mode & 1 else 3, 2 if mode & 2 else 0, 5,
                            (3 + (-2 if mode & 2 else 2)) * 7 + (3 + (-1 if mode & 1 else 1))]


def test_flip_params_initial_state_is_flipped_initial_state():
    params = random_params(7)
    for mode in range(4):
        a = game.init(sym.flip_params(params, mode))
        b = sym.flip_state(params, game.init(params), mode)
        for k in GameState.__dataclass_fields__:
            np.testing.assert_array_equal(np.asarray(getattr(a, k)), np.asarray(getattr(b, k)),
                                          err_msg=f"mode {mode}: {k}")
        twice = sym.flip_state(params, b, mode)
        for k in GameState.__dataclass_fields__:
            np.testing.assert_array_equal(np.asarray(getattr(twice, k)),
                                          np.asarray(getattr(game.init(params), k)))


# ---------------------------------------------------------------------------------------------
# Equivariance along random games.

SEEDS = (0, 1, 2, 3)
STEPS = 40


@pytest.fixture(scope="module")
def games():
    """Random order-free games: per step the check results (all modes) and the executed types."""
    out = []
    for seed in SEEDS:
        for params, state, rows, same, cont, executed, info in _play(seed, STEPS):
            out.append(dict(seed=seed, params=params, state=state, same=same, contested=cont,
                            executed=executed, time=int(state.time), info=jax.device_get(info)))
    return out


def test_next_state_is_equivariant_on_order_free_steps(games):
    checked = 0
    issued, executed = set(), set()
    for g in games:
        if g["contested"]:
            continue
        checked += 1
        for k, v in g["same"].items():
            bad = [m for m in range(4) if not v[m]]
            assert not bad, f"seed {g['seed']} cycle {g['time']}: {k} differs in modes {bad}"
        info = g["info"]
        assert not info.dropped.any(), "the order-free construction dropped a row"
        issued.update(int(t) for t in info.issued_type[info.issued_type > 0])
        executed.update(int(t) for t in np.nonzero(g["executed"])[0])
    assert checked >= 0.6 * len(games), f"only {checked} of {len(games)} steps were order-free"
    # Not vacuous: every action type was issued, and completed, on compared steps.
    assert issued == {MOVE, HARVEST, RETURN, PRODUCE, ATTACK}, issued
    assert executed == {MOVE, HARVEST, RETURN, PRODUCE, ATTACK}, executed


def test_masks_and_observations_are_equivariant(games):
    """flip_mask(mask(s)) == mask(flip(s)) (a mask built from the engine's legality, and
    `masks.action_masks` plain and filtered) and flip_obs(observe(s)) == observe(flip(s))
    (standard with terrain and reserved channel, gym's 27, extended with reserved channel and
    walls for padding), both players, every mode, on states of the random games."""
    kinds = MASK_KINDS + tuple(f"observe {kw}" for kw in OBS_KINDS)
    for g in games[::2]:
        ok = np.asarray(check_masks_and_obs(g["params"], g["state"]))
        for m, p, k in zip(*np.nonzero(~ok)):
            pytest.fail(f"seed {g['seed']} cycle {g['time']}: mode {m}, player {p}: {kinds[k]}")
    # Not vacuous: the states had legal moves, attacks (ranged included) and produces, and
    # pending moves/produces (reserved cells) and attacks (extended attack direction).
    legal = np.concatenate([np.asarray(legal_table_jit(g["params"], g["state"])[0])
                            for g in games[::2]])
    assert legal[:, 1:5].any() and legal[:, 13:41].any() and legal[:, 41:].any()
    ranged = [k for k in range(49) if max(abs(k % 7 - 3), abs(k // 7 - 3)) > 1]
    assert legal[:, [41 + k for k in ranged]].any()
    pending = {int(t) for g in games[::2] for t in
               np.asarray(g["state"].action_type)[np.asarray(g["state"].busy)]}
    assert {MOVE, PRODUCE, ATTACK} <= pending, pending


def test_extended_layout_direction_groups():
    """The extended encoding's direction one-hots are found by name and permuted; the standard
    encoding has none."""
    names = obs_lib.channel_names("extended")
    groups = sym.direction_groups(names)
    starts = sorted(g[0] for g in groups)
    assert starts == [obs_lib.EXT_MOVE_DIR + 1, obs_lib.EXT_HARVEST_DIR + 1,
                      obs_lib.EXT_RETURN_DIR + 1, obs_lib.EXT_PRODUCE_DIR + 1,
                      obs_lib.EXT_ATTACK_DIR + 1]
    assert all(g == list(range(g[0], g[0] + 4)) for g in groups)
    assert sym.direction_groups(obs_lib.channel_names("standard", True, True)) == []

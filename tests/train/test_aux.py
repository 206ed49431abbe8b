"""The auxiliary losses of thesis §9.5 in the compiled trainer (`jaxrts.train.aux`, Eq. 9.10).

- The targets on a known state: the ownership map and the 12 unit counts from either seat, and
  the opponent-modelling labels of each enemy unit (the type issued to it this step, else its
  in-progress action's type, else NONE; cells without an enemy unit masked), in the flipped frame
  under a symmetry mode, and for both seats of a self-play game.
- Trainer level, one PPO update of one epoch and one minibatch (so each parameter's Adam step
  depends on its own gradient only) with the four losses on: at coefficient 0 the shared
  parameters come out bit-identical to the run with the flags off and the heads do not move; at
  the thesis's coefficients the encoder and the aux heads move while the actor's and critic's own
  parameters stay bit-identical to the flags-off run; each term is logged.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.compile_options import jit
from jaxrts.env import game as game_lib
from jaxrts.env import symmetry as sym
from jaxrts.env.maps import load_map
from jaxrts.env.state import MOVE, NONE, PRODUCE, ActionList
from jaxrts.env.units import LIGHT, RANGED, WORKER
from jaxrts.train import aux as aux_lib
from jaxrts.train import ppo
from jaxrts.train.logging import summarize
from tests.train.test_ppo import BOTS, SMALL

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
ALL = ("ownership", "unit_count", "opponent")
UP, LEFT = 0, 3


_targets = jax.jit(aux_lib.game_targets, static_argnums=0)


def _orders(n, entries):
    """An ActionList of capacity `n` with `(slot, type, direction, produce_type)` entries."""
    a = ActionList.empty(n)
    for i, (slot, t, d, pt) in enumerate(entries):
        a = a.replace(unit=a.unit.at[i].set(slot), action_type=a.action_type.at[i].set(t),
                      direction=a.direction.at[i].set(d), produce_type=a.produce_type.at[i].set(pt))
    return a


def _add_unit(state, slot, utype, owner, x, y, wp):
    return state.replace(alive=state.alive.at[slot].set(True),
                         unit_type=state.unit_type.at[slot].set(utype),
                         owner=state.owner.at[slot].set(owner), x=state.x.at[slot].set(x),
                         y=state.y.at[slot].set(y), hp=state.hp.at[slot].set(1),
                         occupancy=state.occupancy.at[y * wp + x].set(slot))


@pytest.fixture(scope="module")
def known():
    """basesWorkers8x8A (P0: base slot 2 at (2,1), worker 4 at (1,1); P1: base 3 at (5,6),
    worker 5 at (6,6)) plus a P1 Light (slot 6, (3,3)) and a P0 Ranged (slot 7, (4,4)). Step 1:
    P1's worker is ordered to MOVE up (busy for 10 cycles). Step 2, from that state: P1's base
    is ordered to PRODUCE a worker; nothing else is issued."""
    params = load_map(MAP8)
    wp = params.padded_width
    s0 = game_lib.init(params)
    s0 = _add_unit(s0, 6, LIGHT, 1, 3, 3, wp)
    s0 = _add_unit(s0, 7, RANGED, 0, 4, 4, wp)
    n = params.num_slots
    step = jax.jit(game_lib.step)
    s1, info1 = step(params, s0, ActionList.empty(n), _orders(n, [(5, MOVE, UP, 0)]))
    _, info2 = step(params, s1, ActionList.empty(n), _orders(n, [(3, PRODUCE, LEFT, WORKER)]))
    return params, s0, info1, s1, info2


def test_targets_on_a_known_state(known):
    params, s0, info1, s1, info2 = known
    assert int(info1.issued_type[5]) == MOVE and bool(s1.busy[5])
    assert int(info2.issued_type[3]) == PRODUCE and int(info2.issued_type[5]) == -1
    cell = lambda x, y: y * 8 + x  # noqa: E731
    p0_cells = {cell(2, 1), cell(1, 1), cell(4, 4)}
    p1_cells = {cell(5, 6), cell(6, 6), cell(3, 3)}

    t0 = _targets(ALL, params, s1, info2.issued_type, 0)
    own = np.asarray(t0["ownership"]).reshape(64, 2)
    assert set(np.flatnonzero(own[:, 0])) == p0_cells and set(np.flatnonzero(own[:, 1])) == p1_cells
    # [own Base, Barracks, Worker, Light, Heavy, Ranged, enemy ...] from seat 0.
    np.testing.assert_array_equal(t0["unit_count"], [1, 0, 1, 0, 0, 1, 1, 0, 1, 1, 0, 0])
    # Enemy (P1) units: the base was issued PRODUCE this step; the worker is busy with the
    # MOVE issued one step earlier (nothing new issued to it); the Light is idle: NONE.
    assert set(np.flatnonzero(t0["opponent_mask"])) == p1_cells
    labels = np.asarray(t0["opponent"])
    assert labels[cell(5, 6)] == PRODUCE and labels[cell(6, 6)] == MOVE and labels[cell(3, 3)] == NONE
    assert (labels[~np.asarray(t0["opponent_mask"])] == NONE).all()
    # At the first state the worker's MOVE is the issued one.
    first = _targets(("opponent",), params, s0, info1.issued_type, 0)
    assert int(first["opponent"][cell(6, 6)]) == MOVE and int(first["opponent"][cell(5, 6)]) == NONE

    # From seat 1: own and enemy swap; P0's units are the enemies, idle and issued nothing.
    t1 = _targets(ALL, params, s1, info2.issued_type, 1)
    np.testing.assert_array_equal(np.asarray(t1["ownership"])[..., ::-1], t0["ownership"])
    np.testing.assert_array_equal(t1["unit_count"], [1, 0, 1, 1, 0, 0, 1, 0, 1, 0, 0, 1])
    assert set(np.flatnonzero(t1["opponent_mask"])) == p0_cells
    assert (np.asarray(t1["opponent"]) == NONE).all()

    # In a flipped frame the cell targets are the flipped ones (counts do not move).
    for mode in range(4):
        tm = _targets(ALL, params, s1, info2.issued_type, 0, jnp.int32(mode))
        perm = np.asarray(sym.cell_permutation(mode, params))
        np.testing.assert_array_equal(np.asarray(tm["ownership"]).reshape(64, 2), own[perm])
        np.testing.assert_array_equal(tm["opponent"], labels[perm])
        np.testing.assert_array_equal(tm["opponent_mask"], np.asarray(t0["opponent_mask"])[perm])
        np.testing.assert_array_equal(tm["unit_count"], t0["unit_count"])

    # A self-play group's two learner envs per game: seat 0 then seat 1.
    games = jax.tree.map(lambda x: jnp.stack([x, x]), s1)
    issued = jnp.stack([info2.issued_type] * 2)
    both = jax.jit(lambda p, g, i: aux_lib.batch_targets(ALL, p, g, i, None, two_seats=True))(
        params, games, issued)
    for k in t0:
        assert both[k].shape == (4,) + t0[k].shape
        for i, want in enumerate([t0, t1, t0, t1]):
            np.testing.assert_array_equal(both[k][i], want[k], err_msg=k)


# ---------------------------------------------------------------------------------------------
# Trainer level

FLAGS = dict(aux_spatial=True, aux_unit_count=True, aux_contrastive=True, aux_opponent_modeling=True)
ZERO = dict(aux_spatial_coef=0.0, aux_unit_count_coef=0.0, aux_contrastive_coef=0.0,
            aux_opponent_modeling_coef=0.0)
# One epoch of one minibatch and no effective gradient clipping: each parameter's Adam step is a
# function of its own gradient, so a term that does not reach a parameter cannot move it.
ONE_STEP = SMALL.replace(opponents="passiveAI:4", num_selfplay_envs=0, update_epochs=1,
                         num_minibatches=1, max_grad_norm=1e9, total_timesteps=4 * 8)


def _one_update(config):
    tr = ppo.make_trainer(config, bots=BOTS)
    key = jax.random.PRNGKey(5)
    runner0 = jit(tr.init, fast=True)(key)
    runner, metrics = jit(lambda r: tr.update_chunk(r, 1), fast=True)(runner0)
    return jax.device_get(runner0.params["params"]), jax.device_get(runner.params["params"]), \
        jax.device_get(metrics)


@pytest.fixture(scope="module")
def updates():
    return {"off": _one_update(ONE_STEP), "zero": _one_update(ONE_STEP.replace(**FLAGS, **ZERO)),
            "on": _one_update(ONE_STEP.replace(**FLAGS))}


def _flat(tree, prefix=()):
    out = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out.update(_flat(v, prefix + (k,)))
        else:
            out[prefix + (k,)] = np.asarray(v)
    return out


def test_zero_coefficient_equals_flag_off_and_nonzero_moves_only_encoder_and_heads(updates):
    (init_off, off), m_off = map(_flat, updates["off"][:2]), updates["off"][2]
    (init_zero, zero), m_zero = map(_flat, updates["zero"][:2]), updates["zero"][2]
    (init_on, on), m_on = map(_flat, updates["on"][:2]), updates["on"][2]
    heads = {p for p in on if p[0].startswith("aux_")}
    assert {p[0] for p in heads} == {"aux_ownership", "aux_unit_count", "aux_contrastive",
                                     "aux_opponent"}
    shared = set(off)
    assert shared == set(on) - heads == set(zero) - heads
    for p in shared:  # the heads' modules leave the shared initialisation alone
        np.testing.assert_array_equal(init_on[p], init_off[p], err_msg=str(p))
    # Coefficient 0: bit-identical to the flags off; the heads get no gradient.
    for p in shared:
        np.testing.assert_array_equal(zero[p], off[p], err_msg=str(p))
    for p in heads:
        np.testing.assert_array_equal(zero[p], init_zero[p], err_msg=str(p))
    # The thesis's coefficients: the actor's and critic's own parameters are those of the flags
    # off; the encoder (backbone) and every head move.
    for p in shared:
        if p[0] != "backbone":
            np.testing.assert_array_equal(on[p], off[p], err_msg=str(p))
    moved = [p for p in shared if p[0] == "backbone" and not np.array_equal(on[p], off[p])]
    assert len(moved) >= 0.5 * sum(p[0] == "backbone" for p in shared), moved
    for p in heads:
        assert not np.array_equal(on[p], init_on[p]), p
    # Each term is logged (and the logger reports it); L_total adds c_i L_i (Eq. 9.10).
    for m in (m_zero, m_on):
        for name in ("ownership", "unit_count", "contrastive", "opponent"):
            v = np.asarray(m[f"aux_{name}"])
            assert v.shape == (1,) and np.isfinite(v).all() and (v > 0).all(), name
    np.testing.assert_array_equal(m_zero["loss"], m_off["loss"])
    extra = sum(c * float(m_on[f"aux_{n}"][0]) for n, c in
                aux_lib.coefficients(ONE_STEP.replace(**FLAGS)).items())
    np.testing.assert_allclose(float(m_on["loss"][0]), float(m_zero["loss"][0]) + extra, rtol=1e-5)
    # InfoNCE over a minibatch of 32 starts near log(32) (untrained embeddings).
    assert abs(float(m_on["aux_contrastive"][0]) - np.log(32)) < 0.5
    scalars = summarize(m_on, ["passiveAI"])
    assert scalars["losses/aux_opponent"] == pytest.approx(float(m_on["aux_opponent"][0]))

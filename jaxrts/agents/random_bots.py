"""The randomised bots of MicroRTS 0.6.0 as pure JAX policies (spec §4.2–4.5).

Each is `policy(key, params, state, bot_state, player) -> (ActionList, bot_state)`. They keep no
memory, so `bot_state` is passed through unchanged (any pytree, e.g. `()`), and the returned
`ActionList` has one entry per slot (`params.num_slots`), issued in list order like Java's
`PlayerAction`.

* `random_ai` (Java `ai.RandomAI`): for each free own unit in unit order, an action uniformly at
  random among its legal actions (`legal_actions`) that are consistent with the reservations so
  far (in-progress assignments of both players, then the actions already chosen in this call).
  Java draws without replacement until one is consistent (`PlayerActionGenerator.getRandom`);
  consistency of a unit's candidates does not change while it draws, so that is exactly the
  uniform distribution over the consistent ones. NONE is always consistent.
* `random_biased_ai` (Java `ai.RandomBiasedAI`): for each free own unit in unit order, one draw
  from its legal list with weight 5 for ATTACK_LOCATION, HARVEST and RETURN and 1 for MOVE,
  PRODUCE and NONE (`util.Sampler.weighted`); the action is kept if consistent with the
  reservations so far, else the unit gets its NONE(10).
* `random_biased_single_unit_ai` (Java `ai.RandomBiasedSingleUnitAI`, gym's "randomAI"): one free
  own unit, uniform among them (`r.nextInt(n)`), draws as in RandomBiasedAI (against the
  in-progress reservations only); it comes first in the list, then every other free own unit in
  unit order gets NONE(10) (`fillWithNones`).

Consistency is Java's `ResourceUsage.consistentWith` (`issue.cost_consistent` for the cost half,
asymmetric as in Java): RandomBiasedAI asks `candidate.consistentWith(accumulated)`, RandomAI
`accumulated.consistentWith(candidate)`; positions clash when a MOVE destination or PRODUCE cell
is already reserved. A player with no free unit gets an empty list (`canExecuteAnyAction`).

These port the *distributions*, drawn with `jax.random`; Java's own draws (a fresh unseeded
`Random` per RandomAI call, the JVM-wide static `util.Sampler.generator`) are not emulated. One
uniform per slot is drawn up front, and a draw is a masked categorical by inverse CDF over the
unit's candidate weights (Java's `Sampler.weighted` algorithm), so a call costs `N` random numbers,
not `N*K`. The free units are visited in unit order by one loop (trip count: their number,
maximised over a `vmap_games` batch), which enumerates the visited unit's `K` candidates
(`legal_actions.legal_actions_of`, one row: the enumeration reads the board only, never the
reservations, so it does not matter when it is made), draws, and checks the draw against the
earlier units' accepted reservations. Enumerating only the free units, not the whole slot table,
matters on CPU: a table has `num_slots` rows (256 on a 16x16 map) and a game a few dozen units,
and XLA:CPU runs the enumeration's cell lookups (gathers) element by element.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from jaxrts.agents import legal_actions as la
from jaxrts.env import issue as issue_lib
from jaxrts.env.batching import batch_max
from jaxrts.env.state import (ATTACK, HARVEST, NONE, PRODUCE, RETURN, ActionList, GameParams,
                              GameState)

# Java `RandomBiasedAI.BIASED_ACTION_WEIGHT` / `REGULAR_ACTION_WEIGHT`.
BIASED_WEIGHT = 5.0
REGULAR_WEIGHT = 1.0
BIASED_TYPES = (ATTACK, HARVEST, RETURN)
CANDIDATE_WEIGHT = np.where(np.isin(la.CAND_TYPE, BIASED_TYPES), BIASED_WEIGHT, REGULAR_WEIGHT)

_BIG = jnp.iinfo(jnp.int32).max

Policy = Callable[..., tuple[ActionList, object]]


def _free_units_in_order(state: GameState, player):
    """The slots of `player`'s free units in unit-list order (creation key), padded with 0, and
    their count."""
    free = state.alive & ~state.busy & (state.owner.astype(jnp.int32) == player)
    order = jnp.argsort(jnp.where(free, state.creation_key, _BIG)).astype(jnp.int32)
    return order, jnp.sum(free).astype(jnp.int32)


def _reservation_space(params: GameParams) -> int:
    """Size of the bitmap of reserved positions: `rules.reserved_position` lies in
    `[0, W*H + 2W)`, at most `Hp*Wp + 2*Wp`."""
    return params.padded_height * params.padded_width + 2 * params.padded_width


def _pending(params: GameParams, state: GameState):
    """Java's starting `ResourceUsage`: the usage of every in-progress assignment (both players),
    as a position bitmap and a per-player cost."""
    size = _reservation_space(params)
    pos, cost = issue_lib.pending_reservations(params, state)
    bitmap = jnp.zeros((size,), bool).at[jnp.where(pos >= 0, pos, size)].set(True, mode="drop")
    return bitmap, cost


def _player_cost(cost, player):
    """A candidate cost charged to `player` as Java's per-player `resourcesUsed` vector."""
    return jnp.where(jnp.arange(2) == player, cost[..., None], 0)


def _to_action_list(state: GameState, units, choice) -> ActionList:
    """Entries `(units[i], candidate choice[i])`; unused entries (`units[i] = -1`) are all
    zeros, as in `ActionList.empty`, whatever `choice` holds there. An ATTACK's target is the
    unit's cell plus the candidate's offset (`legal_actions.LegalActions.target_x/y`)."""
    used = units >= 0
    safe = jnp.maximum(units, 0)
    t = jnp.asarray(la.CAND_TYPE)[choice]
    is_attack = t == ATTACK
    target_x = state.x[safe].astype(jnp.int32) + jnp.asarray(la.CAND_DX)[choice]
    target_y = state.y[safe].astype(jnp.int32) + jnp.asarray(la.CAND_DY)[choice]

    def field(cond, value):
        return jnp.where(used & cond, value, 0).astype(jnp.int32)

    return ActionList(
        unit=units.astype(jnp.int32),
        action_type=field(True, t),
        direction=field(~is_attack & (t != NONE), jnp.asarray(la.CAND_DIR)[choice]),
        produce_type=field(t == PRODUCE, jnp.asarray(la.CAND_PTYPE)[choice]),
        target_x=field(is_attack, target_x),
        target_y=field(is_attack, target_y),
        duration=field(t == NONE, la.NONE_DURATION))


def _weighted_draw(valid, u):
    """Java `util.Sampler.weighted` over the legal candidates (`valid`, `(..., K)`) with the
    RandomBiasedAI weights and a uniform `u` in [0, 1): the first legal candidate whose running
    weight sum reaches `u * total`. Weights are small integers, exact in float32."""
    w = jnp.where(valid, jnp.asarray(CANDIDATE_WEIGHT, jnp.float32), 0.0)
    cum = jnp.cumsum(w, axis=-1)
    target = u[..., None] * cum[..., -1:]
    return jnp.argmax(valid & (cum >= target), axis=-1).astype(jnp.int32)


def _uniform_draw(ok, u):
    """The `floor(u * n)`-th of the `n` candidates where `ok` (`(K,)`), `u` in [0, 1)."""
    cum = jnp.cumsum(ok.astype(jnp.int32))
    r = jnp.minimum((u * cum[-1]).astype(jnp.int32), cum[-1] - 1)
    return jnp.argmax(ok & (cum > r)).astype(jnp.int32)


def _position_taken(bitmap, position):
    return (position >= 0) & bitmap.at[jnp.where(position >= 0, position, 0)].get(
        mode="fill", fill_value=False)


def random_biased_ai(key, params: GameParams, state: GameState, bot_state, player):
    """Java `ai.RandomBiasedAI.getAction(player, gs)` as a distribution (module doc). Every
    unit's draw is independent of the others' (one uniform per slot, drawn up front); the loop
    enumerates and draws for each free unit in unit order and lets through the draws that are
    consistent with the reservations so far."""
    order, count = _free_units_in_order(state, player)
    u = jax.random.uniform(key, (params.num_slots,))
    bitmap, acc = _pending(params, state)
    resources = state.player_resources
    n = params.num_slots

    def body(i, carry):
        bitmap, acc, choice = carry
        active = i < count
        s = order[i]
        row = la.legal_actions_of(params, state, s)
        k = _weighted_draw(row.valid, u[s])
        pos = row.position[k]
        cost = _player_cost(row.cost[k], player)
        ok = ~_position_taken(bitmap, pos) & issue_lib.cost_consistent(cost, acc, resources)
        take = active & ok
        bitmap = bitmap.at[jnp.where(take & (pos >= 0), pos, bitmap.shape[0])].set(
            True, mode="drop")
        acc = acc + jnp.where(take, cost, 0)
        choice = choice.at[jnp.where(active, i, n)].set(jnp.where(ok, k, la.NONE_INDEX),
                                                       mode="drop")
        return bitmap, acc, choice

    choice = jnp.full((n,), la.NONE_INDEX, jnp.int32)
    _, _, choice = jax.lax.fori_loop(0, batch_max(count), body, (bitmap, acc, choice))
    units = jnp.where(jnp.arange(n) < count, order, -1)
    return _to_action_list(state, units, choice), bot_state


def random_ai(key, params: GameParams, state: GameState, bot_state, player):
    """Java `ai.RandomAI.getAction(player, gs)` as a distribution (module doc). One uniform per
    slot is drawn up front; each unit's consistent set, which depends on the earlier units'
    choices, is formed in the loop and the uniform picks one of its members."""
    order, count = _free_units_in_order(state, player)
    u = jax.random.uniform(key, (params.num_slots,))
    bitmap, acc = _pending(params, state)
    resources = state.player_resources
    n = params.num_slots

    def body(i, carry):
        bitmap, acc, choice = carry
        active = i < count
        s = order[i]
        row = la.legal_actions_of(params, state, s)
        pos = row.position
        cost = _player_cost(row.cost, player)  # (K, 2)
        ok = (row.valid & ~_position_taken(bitmap, pos)
              & issue_lib.cost_consistent(acc[None, :], cost, resources))
        k = _uniform_draw(ok, u[s])
        p = pos[k]
        bitmap = bitmap.at[jnp.where(active & (p >= 0), p, bitmap.shape[0])].set(
            True, mode="drop")
        acc = acc + jnp.where(active, cost[k], 0)
        choice = choice.at[jnp.where(active, i, n)].set(k, mode="drop")
        return bitmap, acc, choice

    choice = jnp.full((n,), la.NONE_INDEX, jnp.int32)
    _, _, choice = jax.lax.fori_loop(0, batch_max(count), body, (bitmap, acc, choice))
    units = jnp.where(jnp.arange(n) < count, order, -1)
    return _to_action_list(state, units, choice), bot_state


def random_biased_single_unit_ai(key, params: GameParams, state: GameState, bot_state, player):
    """Java `ai.RandomBiasedSingleUnitAI.getAction(player, gs)` as a distribution (module doc).
    No loop: only one unit draws, against the in-progress reservations alone."""
    order, count = _free_units_in_order(state, player)
    k_unit, k_action = jax.random.split(key)
    j = jax.random.randint(k_unit, (), 0, jnp.maximum(count, 1))
    s = order[j]
    row = la.legal_actions_of(params, state, s)
    k = _weighted_draw(row.valid, jax.random.uniform(k_action, ()))
    bitmap, acc = _pending(params, state)
    ok = (~_position_taken(bitmap, row.position[k])
          & issue_lib.cost_consistent(_player_cost(row.cost[k], player), acc,
                                      state.player_resources))
    n = params.num_slots
    i = jnp.arange(n)
    # Entry 0: the chosen unit; entries 1..count-1: the others in unit order (skipping j).
    rest = order[jnp.where(i - 1 < j, i - 1, i)]
    units = jnp.where(i == 0, s, rest)
    units = jnp.where(i < count, units, -1)
    choice = jnp.where(i == 0, jnp.where(ok, k, la.NONE_INDEX), la.NONE_INDEX)
    return _to_action_list(state, units, choice), bot_state


# The names gym-microrts uses (`microrts_ai.randomAI` is RandomBiasedSingleUnitAI) and the Java
# class names.
RANDOM_BOTS: dict[str, Policy] = {
    "randomAI": random_biased_single_unit_ai,
    "randomBiasedAI": random_biased_ai,
    "RandomAI": random_ai,
    "RandomBiasedAI": random_biased_ai,
    "RandomBiasedSingleUnitAI": random_biased_single_unit_ai,
}

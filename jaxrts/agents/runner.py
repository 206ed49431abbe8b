"""Batched bot-vs-bot games: many games, one compiled program.

`play_games(params, bot0, bot1, num_envs)` plays `num_envs` games of the map in `params` from its
initial state, each cycle as `tests.Experimenter` (and the oracle's `step_bots`) does: both bots
choose on the same state, player 0's list is issued, then player 1's, then one `cycle()`. A game
stops when it is over or its time reaches the cap (Table 6.1's per-map limit, `params.max_cycles`,
which `maps.load_map` sets from `maps.map_max_cycles`); a stopped game is frozen while the others
go on, and the loop ends when every game has stopped.

A bot is a `rush.BotSpec` (deterministic bots; a spec with a leading batch axis gives every game
its own bot, so a whole pairing matrix is one call), a `registry.Bot` (its spec, or its policy
with its own `init_bot_state`, e.g. CoacAI) or any policy callable
`policy(key, params, state, bot_state, player) -> (ActionList, bot_state)` (e.g. the random bots).

With `record=True` every cycle also leaves three fingerprints per game (both action lists and the
state after the cycle), uint32 polynomial hashes of exactly what `oracle.player_action_entries`
and `JavaGame.canonical()` describe, so a long batched run can be checked against Java games
without storing the trajectories (see `entries_fingerprint`, `state_fingerprint`).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from jaxrts.agents import primitives as P
from jaxrts.agents.abstraction import init_bot_state
from jaxrts.agents.rush import BotSpec, scripted_policy
from jaxrts.env import game
from jaxrts.env.batching import vmap_games
from jaxrts.env.state import ATTACK, NONE, PRODUCE, ActionList, GameParams, GameState

_M = 0x01000193  # per-field multiplier (FNV prime)
_Q = 0x9E3779B1  # per-row multiplier


def _poly(vals, mult, axis=-1):
    """sum_k vals[k] * mult^(k+1) over `axis`, wrapping mod 2^32."""
    vals = vals.astype(jnp.uint32)
    k = vals.shape[axis]
    powers = jnp.cumprod(jnp.full((k,), mult, jnp.uint32))
    shape = [1] * vals.ndim
    shape[axis] = k
    return jnp.sum(vals * powers.reshape(shape), axis=axis, dtype=jnp.uint32)


def entries_fingerprint(actions: ActionList, state: GameState):
    """Hash of a bot's list as `player_action_entries` writes it: per used entry, in order,
    `(x, y, type, parameter, produce type or -1, target x or -1, target y or -1)` with the unit's
    pre-issue position; parameter = NONE's duration, the direction, or -1 for ATTACK."""
    used = actions.unit >= 0
    s = jnp.maximum(actions.unit, 0)
    t = actions.action_type
    rows = jnp.stack([
        state.x[s].astype(jnp.int32), state.y[s].astype(jnp.int32), t,
        jnp.where(t == NONE, actions.duration, jnp.where(t == ATTACK, -1, actions.direction)),
        jnp.where(t == PRODUCE, actions.produce_type, -1),
        jnp.where(t == ATTACK, actions.target_x, -1), jnp.where(t == ATTACK, actions.target_y, -1),
    ], axis=-1)
    row_h = jnp.where(used, _poly(rows, _M) + 1, 0).astype(jnp.uint32)
    rank = jnp.cumsum(used) - 1  # entries are packed at the front, but do not rely on it
    powers = jnp.cumprod(jnp.full((used.shape[0],), _Q, jnp.uint32))
    return jnp.sum(jnp.where(used, row_h * powers[jnp.maximum(rank, 0)], 0), dtype=jnp.uint32)


def state_fingerprint(state: GameState):
    """Hash of `JavaGame.canonical()` (time, resources, units in list order with their pending
    action, assignment insertion order), computed from the JAX state as
    `compare.canonical_from_jax` lays it out."""
    n = state.alive.shape[0]
    order = P.argsort_valid(state.creation_key, state.alive)
    pos = jnp.zeros((n,), jnp.int32).at[order].set(jnp.arange(n, dtype=jnp.int32))
    alive = state.alive[order]
    busy = state.busy[order] & alive
    f = lambda a: a[order].astype(jnp.int32)  # noqa: E731
    t, dur = f(state.action_type), f(state.action_duration)
    directional = (t >= 1) & (t <= 4)
    rows = jnp.stack([
        f(state.unit_type), f(state.owner), f(state.x), f(state.y), f(state.hp),
        f(state.resources), busy.astype(jnp.int32),
        jnp.where(busy, t, -1),
        jnp.where(busy, jnp.where(t == NONE, dur, jnp.where(directional, f(state.action_dir), -1)), -1),
        jnp.where(busy & (t == PRODUCE), f(state.action_produce_type), -1),
        jnp.where(busy & (t == ATTACK), f(state.action_target_x), -1),
        jnp.where(busy & (t == ATTACK), f(state.action_target_y), -1),
        jnp.where(busy, f(state.action_start), -1), jnp.where(busy, dur, -1),
    ], axis=-1)
    powers = jnp.cumprod(jnp.full((n,), _Q, jnp.uint32))
    units_h = jnp.sum(jnp.where(alive, (_poly(rows, _M) + 1) * powers, 0), dtype=jnp.uint32)
    # Assignment order: list positions of the busy units, by insertion.
    sbusy = state.busy & state.alive
    aorder = P.argsort_valid(state.action_seq, sbusy)
    valid = sbusy[aorder]
    assign_h = jnp.sum(jnp.where(valid, (pos[aorder].astype(jnp.uint32) + 1) * powers, 0),
                       dtype=jnp.uint32)
    head = jnp.stack([state.time, state.player_resources[0], state.player_resources[1],
                      jnp.sum(state.alive).astype(jnp.int32)])
    return _poly(jnp.stack([_poly(head, _M), units_h, assign_h]), _Q)


class GamesResult(NamedTuple):
    """`winner` (-1: draw or cut off), `cycles` (the game's length: its time when it stopped),
    `over` (ended by game over, not by the cap), `fingerprints` `(B, T, 3)` uint32 per cycle
    (player 0's list, player 1's list, the state after the cycle; zeros after the game
    stopped), or None without `record`."""

    winner: jnp.ndarray
    cycles: jnp.ndarray
    over: jnp.ndarray
    fingerprints: jnp.ndarray | None


def _init_of(bot):
    """The bot's memory initialiser: a policy's own `init_bot_state` attribute (bots with a
    memory other than the abstraction layer's table, e.g. `economy.economy_rush`), else the
    table's."""
    return getattr(bot, "init_bot_state", init_bot_state)


def _as_policy(bot):
    """`(policy(spec, key, params, state, bs, player), spec or None, init_bot_state)`. A bot
    with a memory of its own (a `registry.Bot` without a spec, e.g. CoacAI) brings its
    `init_bot_state`; a plain callable its own `init_bot_state` attribute if it has one
    (`_init_of`), else the abstraction table's (which it may ignore)."""
    if isinstance(bot, BotSpec):
        return (lambda spec, *a: scripted_policy(spec, *a)), bot, init_bot_state
    if hasattr(bot, "policy") and hasattr(bot, "init_bot_state"):
        if getattr(bot, "spec", None) is not None:
            return _as_policy(bot.spec)
        return (lambda spec, *a: bot.policy(*a)), None, bot.init_bot_state
    if callable(bot):
        return (lambda spec, *a: bot(*a)), None, _init_of(bot)
    raise TypeError(f"a bot must be a rush.BotSpec or a policy callable (or a registry.Bot), "
                    f"got {type(bot)!r}")


def _batch_spec(spec, num_envs):
    if spec is None:
        return None
    return jax.tree.map(lambda a: jnp.broadcast_to(a, (num_envs,)) if a.ndim == 0 else a, spec)


def play_games(params: GameParams, bot0, bot1, num_envs: int, key=None,
               max_cycles: int | None = None, record: bool = False) -> GamesResult:
    """Play `num_envs` games of bot0 (player 0) vs bot1 (player 1) from the map's initial state
    (see the module doc). `params` is one map (shared) or a batch of `num_envs` maps of one
    padded size. `max_cycles` (static) is the cap; default `params.max_cycles` (the largest in a
    batch; each game still stops at its own map's cap). Jit-compatible; `record`,
    `num_envs`, `max_cycles` and the policies are static."""
    if key is None:
        key = jax.random.PRNGKey(0)
    batched_params = params.width.ndim == 1
    if max_cycles is None:
        max_cycles = int(jnp.max(params.max_cycles))
    p0, spec0, init0 = _as_policy(bot0)
    p1, spec1, init1 = _as_policy(bot1)
    spec0, spec1 = _batch_spec(spec0, num_envs), _batch_spec(spec1, num_envs)
    p_axis = 0 if batched_params else None
    s0_axis = None if spec0 is None else 0
    s1_axis = None if spec1 is None else 0

    def one_cycle(params, spec0, spec1, state, bs0, bs1, key):
        k0, k1 = jax.random.split(key)
        a0, bs0 = p0(spec0, k0, params, state, bs0, 0)
        a1, bs1 = p1(spec1, k1, params, state, bs1, 1)
        new, info = game.step(params, state, a0, a1)
        fp = None
        if record:
            fp = jnp.stack([entries_fingerprint(a0, state), entries_fingerprint(a1, state),
                            state_fingerprint(new)])
        stop = info.terminated | (new.time >= jnp.minimum(params.max_cycles, max_cycles))
        return new, bs0, bs1, stop, info.winner, info.terminated, fp

    step_all = vmap_games(one_cycle, in_axes=(p_axis, s0_axis, s1_axis, 0, 0, 0, 0))
    init_one = lambda params: (game.init(params), init0(params), init1(params))  # noqa: E731
    if batched_params:
        state, bs0, bs1 = jax.vmap(init_one)(params)
    else:
        state, bs0, bs1 = jax.vmap(lambda _: init_one(params))(jnp.arange(num_envs))
    done = jnp.zeros((num_envs,), bool)
    winner = jnp.full((num_envs,), -1, jnp.int8)
    over = jnp.zeros((num_envs,), bool)
    fps = jnp.zeros((num_envs, max_cycles if record else 0, 3), jnp.uint32)

    def cond(c):
        return (c[0] < max_cycles) & ~jnp.all(c[5])

    def body(c):
        t, key, state, bs0, bs1, done, winner, over, fps = c
        key, sub = jax.random.split(key)
        keys = jax.random.split(sub, num_envs)
        new, nbs0, nbs1, stop, win, term, fp = step_all(params, spec0, spec1, state, bs0, bs1,
                                                        keys)
        keep = lambda a, b: jnp.where(  # noqa: E731
            done.reshape(done.shape + (1,) * (a.ndim - 1)), a, b)
        state = jax.tree.map(keep, state, new)
        bs0 = jax.tree.map(keep, bs0, nbs0)
        bs1 = jax.tree.map(keep, bs1, nbs1)
        if record:
            fps = fps.at[:, t].set(jnp.where(done[:, None], 0, fp))
        winner = jnp.where(done, winner, win)
        over = jnp.where(done, over, term)
        return t + 1, key, state, bs0, bs1, done | stop, winner, over, fps

    c = (jnp.int32(0), key, state, bs0, bs1, done, winner, over, fps)
    _, _, state, _, _, done, winner, over, fps = jax.lax.while_loop(cond, body, c)
    return GamesResult(winner=winner, cycles=state.time, over=over,
                       fingerprints=fps if record else None)


def make_runner(bot0, bot1, num_envs: int, max_cycles: int | None = None,
                record: bool = False) -> Callable:
    """A jitted `run(params, key) -> GamesResult` for a fixed pairing (see `play_games`).
    BotSpecs passed here are baked in; pass them to `play_games` under your own jit to
    vary them."""
    return jax.jit(lambda params, key: play_games(params, bot0, bot1, num_envs, key, max_cycles,
                                                  record))


class RolloutResult(NamedTuple):
    """Totals of a fixed-length rollout: games finished (over or capped), player 0 and player 1
    wins, and the final states (for chaining)."""

    finished: jnp.ndarray
    wins0: jnp.ndarray
    wins1: jnp.ndarray
    state: GameState


def rollout(params: GameParams, bot0, bot1, num_envs: int, num_cycles: int, key=None,
            state=None) -> RolloutResult:
    """`num_cycles` cycles of `num_envs` bot-vs-bot games with automatic reset (a finished game
    restarts from the map's initial state with fresh bot tables), as one `lax.scan`: constant
    work per call, the shape a training loop uses for opponent games and what the throughput
    benchmark times. `params` is one map (shared). Static: the bots, `num_envs`, `num_cycles`."""
    if key is None:
        key = jax.random.PRNGKey(0)
    p0, spec0, init0 = _as_policy(bot0)
    p1, spec1, init1 = _as_policy(bot1)
    spec0, spec1 = _batch_spec(spec0, num_envs), _batch_spec(spec1, num_envs)
    fresh_bs0, fresh_bs1 = init0(params), init1(params)

    def one_cycle(spec0, spec1, state, bs0, bs1, key):
        k0, k1 = jax.random.split(key)
        a0, bs0 = p0(spec0, k0, params, state, bs0, 0)
        a1, bs1 = p1(spec1, k1, params, state, bs1, 1)
        new, info = game.step(params, state, a0, a1)
        done = info.terminated | info.truncated
        new = game.reset_where(params, new, done)
        bs0 = jax.tree.map(lambda f, b: jnp.where(done, f, b), fresh_bs0, bs0)
        bs1 = jax.tree.map(lambda f, b: jnp.where(done, f, b), fresh_bs1, bs1)
        return new, bs0, bs1, done, info.terminated & (info.winner == 0), \
            info.terminated & (info.winner == 1)

    step_all = vmap_games(one_cycle, in_axes=(None if spec0 is None else 0,
                                              None if spec1 is None else 0, 0, 0, 0, 0))
    if state is None:
        state = jax.vmap(lambda _: game.init(params))(jnp.arange(num_envs))
    bs0 = jax.vmap(lambda _: fresh_bs0)(jnp.arange(num_envs))
    bs1 = jax.vmap(lambda _: fresh_bs1)(jnp.arange(num_envs))

    def body(c, _):
        key, state, bs0, bs1, fin, w0, w1 = c
        key, sub = jax.random.split(key)
        state, bs0, bs1, done, a, b = step_all(spec0, spec1, state, bs0, bs1,
                                               jax.random.split(sub, num_envs))
        return (key, state, bs0, bs1, fin + jnp.sum(done), w0 + jnp.sum(a), w1 + jnp.sum(b)), None

    z = jnp.zeros((), jnp.int32)
    (_, state, _, _, fin, w0, w1), _ = jax.lax.scan(body, (key, state, bs0, bs1, z, z, z), None,
                                                    length=num_cycles)
    return RolloutResult(finished=fin, wins0=w0, wins1=w1, state=state)

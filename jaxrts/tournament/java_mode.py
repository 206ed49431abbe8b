"""Games against the original Java bots, played in the Java engine (gym-microrts 0.6.0 via JPype).

A matchup with a Java agent cannot run in the vmapped JAX loop: the Java bot needs the Java game.
`play_game` therefore drives one `jaxrts.validation.oracle.JavaGame` cycle by cycle, the Java
engine being the game of record, with the JAX agent's policy called step by step:

- both players choose on the same pre-issue state (`tests.Experimenter`'s order): a Java bot
  through `bot.getAction`, a JAX bot on a JAX *mirror* of the game; then player 0's action is
  issued (`issueSafe`), then player 1's, then `cycle()`. A network's rows ("rows" agents) are
  decoded by Java's `JNIAI` when issued, so a player-1 network sees player 0's new assignments,
  exactly as in the JAX engine's `step`.
- The mirror is a JAX `GameState` stepped with the same two actions (the Java bot's list becomes
  an `ActionList` with `action_list_from_java`). It exists so that a JAX bot keeps its memory
  (`bot_state`, keyed by unit slots) consistent: rebuilding the JAX state from Java every cycle
  would renumber the slots. The mirror is compared with the Java game every
  `config.java_check_every` cycles (and at the end); a difference is an engine fidelity bug and
  stops the game with the first difference.

The game ends when Java says it is over or at the map's cycle limit (a draw), as in the JAX loop.
Java bots get a fresh instance per game and the engine's static random generators are reseeded
from the game's identity, so the deterministic Java bots repeat; CoacAI, Mayari and the random
bots draw from generators that cannot be reseeded (spec microrts-bots.md §9) and do not.
"""

from __future__ import annotations

import numpy as np

from jaxrts.tournament.agents import JaxAgent, make_java_bot
from jaxrts.tournament.config import AgentSpec, TournamentConfig, map_stem

__all__ = ["MirrorDiverged", "java_player_action", "play_game"]

NONE, MOVE, HARVEST, RETURN, PRODUCE, ATTACK = range(6)

_jitted: dict = {}


class MirrorDiverged(AssertionError):
    """The JAX mirror of a Java game differs from the Java game (an engine bug)."""


def _jit_policy(agent: JaxAgent, player: int, fast: bool):
    from jaxrts.compile_options import jit

    # The agent itself is part of the key (not its id, which a collected agent's successor
    # may reuse), so a cached program always belongs to a live agent's policy.
    key = (agent.policy, player, fast)
    if key not in _jitted:
        _jitted[key] = jit(lambda k, p, s, b: agent.policy(k, p, s, b, player), fast=fast)
    return _jitted[key]


def _jit_step(fast: bool):
    from jaxrts.compile_options import jit
    from jaxrts.env import game

    if ("step", fast) not in _jitted:
        _jitted[("step", fast)] = jit(game.step, fast=fast)
    return _jitted[("step", fast)]


def java_player_action(jg, state, action):
    """A JAX `ActionList` as a Java `PlayerAction` for the Java game `jg`, entries in list order.

    Each entry's slot is looked up on the JAX mirror `state` (its `x, y`), and the Java unit
    standing there acts; the mirror and the Java game hold the same units."""
    J = jg.J
    types = list(jg.utt.getUnitTypes())
    pa = J.PlayerAction()
    f = {k: np.asarray(getattr(action, k)) for k in (
        "unit", "action_type", "direction", "produce_type", "target_x", "target_y", "duration")}
    xs, ys, alive = np.asarray(state.x), np.asarray(state.y), np.asarray(state.alive)
    for i in range(f["unit"].shape[0]):
        s = int(f["unit"][i])
        if s < 0:
            continue
        if not alive[s]:
            raise ValueError(f"java_player_action: entry {i} names dead slot {s}")
        u = jg.pgs.getUnitAt(int(xs[s]), int(ys[s]))
        if u is None:
            raise MirrorDiverged(f"java_player_action: no Java unit at ({xs[s]}, {ys[s]}) for "
                                 f"slot {s}")
        t = int(f["action_type"][i])
        if t == NONE:
            ua = J.UnitAction(NONE, int(f["duration"][i]))
        elif t in (MOVE, HARVEST, RETURN):
            ua = J.UnitAction(t, int(f["direction"][i]))
        elif t == PRODUCE:
            ua = J.UnitAction(t, int(f["direction"][i]), types[int(f["produce_type"][i])])
        elif t == ATTACK:
            ua = J.UnitAction(t, int(f["target_x"][i]), int(f["target_y"][i]))
        else:
            raise ValueError(f"java_player_action: entry {i} has action type {t}")
        pa.addUnitAction(u, ua)
    return pa


def _game_seed(config: TournamentConfig, stem: str, p0: str, p1: str, game: int) -> int:
    from jaxrts.tournament.runner import game_key_data

    kd = game_key_data(config.seed, stem, p0, p1, game)
    return int(kd[0]) * 1000003 + int(kd[1])


def play_game(config: TournamentConfig, map_path: str, p0, p1, agent_a: str, agent_b: str,
              game: int):
    """Play one game in the Java engine between `p0` and `p1` (each a `JaxAgent` or a java
    `AgentSpec`) and return its `GameRecord` (backend "java")."""
    import jax
    import jax.numpy as jnp

    from jaxrts.env import game as game_lib
    from jaxrts.env.maps import load_map, resolve_map_path
    from jaxrts.tournament.runner import game_key_data, make_record
    from jaxrts.validation import compare, oracle

    oracle.java_classes()
    oracle.silence_java_output(stdout=True, stderr=False)
    stem = map_stem(map_path)
    seats = (p0, p1)
    names = tuple(a.name for a in seats)
    limit = config.cycles_for(map_path)
    path = resolve_map_path(map_path)
    oracle.seed_java_random(_game_seed(config, stem, names[0], names[1], game) & 0x7FFFFFFF)
    jg = oracle.JavaGame(str(path), config.utt_version)
    params = load_map(path, utt_version=config.utt_version, max_cycles=limit)
    state = game_lib.init(params)
    step = _jit_step(config.xla_fast_compile)
    capacity = params.num_slots
    bots, memory, policies = {}, {}, {}
    for p, a in enumerate(seats):
        if isinstance(a, AgentSpec):
            bots[p] = make_java_bot(a.bot, jg.utt)
        elif isinstance(a, JaxAgent):
            memory[p] = a.init_state(params, p)
            policies[p] = _jit_policy(a, p, config.xla_fast_compile)
        else:
            raise TypeError(f"play_game: seat {p} is neither a JaxAgent nor a java AgentSpec")
    key = jax.random.wrap_key_data(jnp.asarray(game_key_data(config.seed, stem, *names, game)))
    check = config.java_check_every

    def compare_now():
        try:
            compare.assert_same_game(jg, state, params)
        except AssertionError as e:
            raise MirrorDiverged(f"{stem} {names[0]} vs {names[1]} game {game}: the JAX mirror "
                                 f"left the Java game: {e}") from None

    compare_now()
    over = False
    while not over and jg.time < limit:
        key, *ks = jax.random.split(key, 3)
        jax_actions, java_lists = {}, {}
        for p in (0, 1):  # both choose on the pre-issue state
            if p in bots:
                pa, entries = jg.bot_action(bots[p], p)
                java_lists[p] = pa
                jax_actions[p] = oracle.action_list_from_java(entries, state, capacity)
            else:
                act, memory[p] = policies[p](ks[p], params, state, memory[p])
                jax_actions[p] = act
        for p in (0, 1):  # issue player 0, then player 1
            if p in bots:
                jg.issue(java_lists[p])
            elif seats[p].kind == "rows":
                jg.issue(jg.agent_action(p, np.asarray(jax_actions[p].rows)[
                    _true_cells(params)]))
            else:
                jg.issue(java_player_action(jg, state, jax_actions[p]))
        over = jg.cycle()
        state, _ = step(params, state, jax_actions[0], jax_actions[1])
        if check and (over or jg.time % check == 0):
            compare_now()
    winner = jg.winner() if over else -1
    for p, bot in bots.items():
        bot.gameOver(winner)
    return make_record(stem, agent_a, agent_b, game, names[0], names[1], winner, jg.time, over,
                       "java")


def _true_cells(params):
    """Indices of the true board's cells in the padded `y*Wp + x` layout (rows for Java)."""
    W, H = int(np.asarray(params.width)), int(np.asarray(params.height))
    Wp = params.padded_width
    return (np.arange(H)[:, None] * Wp + np.arange(W)[None, :]).reshape(-1)

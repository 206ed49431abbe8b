"""Helpers of the differential tests (tests/env/test_differential.py): one game played in lockstep
on the Java oracle (gym-microrts 0.6.0 through `jaxrts.validation.oracle`) and on the JAX engine,
the complete canonical state compared after every cycle.

- `play_selfplay`: both players send GridNet rows (`JNIGridnetClientSelfPlay.gameStep` order);
  each player's rows come from a policy: "masked" (every component uniform among the bits the
  Java mask allows, 0 where none is) or "random" (every component uniform in its range, no mask).
- `play_vs_bot`: the bot env (`JNIGridnetClient.gameStep`): player 0 rows, player 1 a Java bot
  whose `PlayerAction`, recorded before `issueSafe`, is fed to JAX as an `ActionList`.
- `play_bots`: both players Java bots (`step_bots`), both fed to JAX as `ActionList`s.

A map may be padded on the JAX side (`pad=(Hp, Wp)`): the JAX rows are laid out on the padded
grid (cell `y*Wp + x`), Java gets the true-size rows. Every failure raises an `AssertionError`
naming the game (map, seed, players) and then `compare.assert_same_game`'s `cycle N: <field>`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxrts.env import game
from jaxrts.env.maps import BENCHMARK_MAPS, load_map, resolve_map_path
from jaxrts.env.state import AgentRows
from jaxrts.validation import compare, oracle

# One jitted step for every test: jax caches one executable per (padded shape, action kinds).
STEP = jax.jit(game.step)
INIT = jax.jit(game.init)
# The learner's rows on seat 1 against an opponent on seat 0 (the RL env's `step_seated`).
STEP_LEARNER_P1 = jax.jit(lambda p, s, rows, opp: game.step_seated(p, s, rows, opp, 1))

# Exclusive upper bounds of the 7 row components: type, 4 directions, produce type, attack cell.
ROW_HIGH = np.array([6, 4, 4, 4, 4, 7, 49])
# Segments of the 78-mask (index 0 of Java's 79 is the source bit) for the 7 components.
MASK_SEGMENTS = ((0, 6), (6, 10), (10, 14), (14, 18), (18, 22), (22, 29), (29, 78))

SMALL_MAPS = ("maps/8x8/basesWorkers8x8A.xml", "maps/8x8/FourBasesWorkers8x8.xml",
              "maps/NoWhereToRun9x8.xml", "maps/16x16/TwoBasesBarracks16x16.xml",
              "maps/itsNotSafe.xml")


def map_id(path: str) -> str:
    """A short test id: the file stem."""
    name = Path(path).name
    return name[:-4] if name.endswith(".xml") else name


def java_map_path(path: str) -> str:
    """The Java side loads the sdist's own copy of the map where it has one (so the cycle-0
    comparison also checks the repository's map files), else the repository's copy
    (basesWorkers32x32A is not in the sdist)."""
    from jaxrts.validation.java import sdist_maps_dir

    p = Path(path)
    rel = Path(*p.parts[1:]) if p.parts and p.parts[0] == "maps" else p
    q = sdist_maps_dir() / rel
    return str(q if q.is_file() else resolve_map_path(path))


@functools.lru_cache(maxsize=None)
def params_for(path: str, pad: tuple[int, int] | None = None, utt_version: int = 1,
               max_units=None):
    return load_map(path, pad_to=pad, utt_version=utt_version, max_units=max_units)


# ------------------------------------------------------------------------------------------------
# Row policies: (H*W, 7) int32 rows on the true board, from the player's Java masks.

def masked_rows(rng: np.random.Generator, mask: np.ndarray) -> np.ndarray:
    """Every component drawn uniformly, independently, among the allowed bits of its segment of
    the cell's 78-mask (`mask[:, 1:]`); 0 where the segment allows nothing (all cells without an
    idle own unit)."""
    m = mask[:, 1:]
    out = np.zeros((m.shape[0], 7), np.int32)
    for k, (lo, hi) in enumerate(MASK_SEGMENTS):
        part = m[:, lo:hi] > 0
        score = np.where(part, rng.random(part.shape) + 1.0, 0.0)
        out[:, k] = np.argmax(score, axis=1)
    return out


def random_rows(rng: np.random.Generator, n_cells: int) -> np.ndarray:
    """Every component uniform in its full range, mask ignored: invalid, conflicting and
    unaffordable rows included (and garbage rows on cells without an idle own unit)."""
    return rng.integers(0, ROW_HIGH, size=(n_cells, 7)).astype(np.int32)


POLICIES = ("masked", "random")


@dataclass
class Board:
    """The true size and the JAX (padded) size of a game."""

    W: int
    H: int
    Wp: int
    Hp: int

    def rows(self, policy: str, rng: np.random.Generator, mask: np.ndarray | None):
        """`(java_rows (H*W, 7), jax_rows (Hp*Wp, 7))`. With "random", the padding cells of the
        JAX rows get garbage too (no unit stands there, so they must be ignored)."""
        if policy == "masked":
            r = masked_rows(rng, mask)
            full = np.zeros((self.Hp, self.Wp, 7), np.int32)
            full[:self.H, :self.W] = r.reshape(self.H, self.W, 7)
        elif policy == "random":
            full = random_rows(rng, self.Hp * self.Wp).reshape(self.Hp, self.Wp, 7)
            r = np.ascontiguousarray(full[:self.H, :self.W]).reshape(self.H * self.W, 7)
        else:
            raise ValueError(f"unknown policy {policy!r}")
        return r, AgentRows(jnp.asarray(full.reshape(self.Hp * self.Wp, 7)))


def _board(params) -> Board:
    return Board(W=int(params.width), H=int(params.height), Wp=params.padded_width,
                 Hp=params.padded_height)


# ------------------------------------------------------------------------------------------------

@dataclass
class Result:
    cycles: int  # cycles played
    gameover: bool
    winner: int
    units: int  # units alive at the end
    max_busy: int  # most pending assignments seen after one cycle
    # StepInfo totals over the game (what the game exercised): rows dropped by the decoder's
    # reservations (NONE(1)), actions replaced by NONE(ETA) as illegal, and conflict victims of
    # `issue` (CANCEL_BOTH or NONE(-1)).
    dropped: int = 0
    invalid: int = 0
    cancelled: int = 0


def _check(label: str, g, state, params, info=None) -> None:
    """Compare the complete canonical state (and the step's game over / winner)."""
    try:
        compare.assert_same_game(g, state, params)
    except AssertionError as e:
        raise AssertionError(f"{label}: {e}") from None
    if info is not None:
        jax_ow = (bool(info.game_over), int(info.winner))
        java_ow = (g.gameover(), g.winner())
        if jax_ow != java_ow:
            raise AssertionError(f"{label}: cycle {g.time}: StepInfo (game_over, winner) "
                                 f"jax={jax_ow} java={java_ow}")


def _pending(g) -> int:
    return int(g.gs.getUnitActions().size())


class _Tally:
    def __init__(self):
        self.busy = self.dropped = self.invalid = self.cancelled = 0

    def add(self, g, info):
        self.busy = max(self.busy, _pending(g))
        self.dropped += int(np.count_nonzero(np.asarray(info.dropped)))
        self.invalid += int(np.count_nonzero(np.asarray(info.invalid)))
        self.cancelled += int(np.count_nonzero(np.asarray(info.cancelled)))

    def result(self, g) -> Result:
        return Result(cycles=g.time, gameover=g.gameover(), winner=g.winner(),
                      units=int(g.pgs.getUnits().size()), max_busy=self.busy,
                      dropped=self.dropped, invalid=self.invalid, cancelled=self.cancelled)


def _replay(label: str, g, params, cycles: int, java_step, step=None) -> Result:
    """Play `cycles` cycles (or to game over): `java_step(state)` advances the Java game one step
    and returns the JAX actions `(a0, a1)` for the same step; the full state is compared after
    every cycle."""
    state = INIT(params)
    _check(label, g, state, params)
    tally = _Tally()
    for _ in range(cycles):
        a0, a1 = java_step(state)
        state, info = (step or STEP)(params, state, a0, a1)
        _check(label, g, state, params, info)
        tally.add(g, info)
        if g.gameover():
            break
    return tally.result(g)


def _action_lists(label: str, g, state, capacity: int, *entry_lists):
    """The recorded bot entries as `ActionList`s on the pre-step JAX board."""
    try:
        return tuple(oracle.action_list_from_java(e, state, capacity) for e in entry_lists)
    except ValueError as e:
        raise AssertionError(f"{label}: cycle {g.time - 1} (pre-step): bot entries do not "
                             f"match the JAX board: {e}") from None


def play_selfplay(map_path: str, seed: int, cycles: int, policy0: str = "masked",
                  policy1: str = "masked", pad: tuple[int, int] | None = None,
                  utt_version: int = 1, max_units=None) -> Result:
    """A self-play game of `cycles` cycles (or to game over), compared every cycle."""
    label = (f"selfplay map={map_id(map_path)} seed={seed} p0={policy0} p1={policy1}"
             + (f" pad={pad}" if pad else "") + (f" utt=v{utt_version}" if utt_version != 1 else "")
             + (f" max_units={max_units}" if max_units else ""))
    params = params_for(map_path, pad, utt_version, max_units)
    board = _board(params)
    rng = np.random.default_rng(seed)
    g = oracle.JavaGame(java_map_path(map_path), utt_version=utt_version)

    def java_step(state):
        m0, m1 = g.masks(0), g.masks(1)  # both on the pre-step state, as gym's agent sees them
        j0, x0 = board.rows(policy0, rng, m0)
        j1, x1 = board.rows(policy1, rng, m1)
        g.step_selfplay(j0, j1)
        return x0, x1

    return _replay(label, g, params, cycles, java_step)


def play_vs_bot(map_path: str, bot_name: str, seed: int, cycles: int,
                policy0: str = "masked", pad: tuple[int, int] | None = None) -> Result:
    """A bot-env game: player 0 rows from `policy0`, player 1 the Java bot `bot_name`."""
    label = (f"vs-bot map={map_id(map_path)} bot={bot_name} seed={seed} p0={policy0}"
             + (f" pad={pad}" if pad else ""))
    params = params_for(map_path, pad)
    board = _board(params)
    rng = np.random.default_rng(seed)
    oracle.seed_java_random(seed)
    g = oracle.JavaGame(java_map_path(map_path))
    bot = oracle.make_bot(bot_name, g.utt)

    def java_step(state):
        j0, x0 = board.rows(policy0, rng, g.masks(0))
        entries = g.step_vs_bot(j0, bot)
        return (x0,) + _action_lists(label, g, state, params.num_slots, entries)

    return _replay(label, g, params, cycles, java_step)


def play_bots(map_path: str, bot0: str, bot1: str, cycles: int, seed: int = 0) -> Result:
    """Both players Java bots (`tests.Experimenter`'s loop), both fed to JAX as `ActionList`s."""
    label = f"bots map={map_id(map_path)} p0={bot0} p1={bot1} seed={seed}"
    params = params_for(map_path)
    oracle.seed_java_random(seed)
    g = oracle.JavaGame(java_map_path(map_path))
    b0, b1 = oracle.make_bot(bot0, g.utt), oracle.make_bot(bot1, g.utt)

    def java_step(state):
        e0, e1 = g.step_bots(b0, b1)
        return _action_lists(label, g, state, params.num_slots, e0, e1)

    return _replay(label, g, params, cycles, java_step)


def play_learner_p1_vs_bot(map_path: str, bot_name: str, seed: int, cycles: int) -> Result:
    """The learner's rows on player 1 against a Java bot on player 0 (an order Java's bot env
    never plays): both decide on the pre-issue state, the bot's list is issued first, then the
    rows are decoded on the state holding it. JAX plays it with `game.step_seated(seat=1)`."""
    label = f"learner-p1 map={map_id(map_path)} bot={bot_name} seed={seed}"
    params = params_for(map_path)
    board = _board(params)
    rng = np.random.default_rng(seed)
    oracle.seed_java_random(seed)
    g = oracle.JavaGame(java_map_path(map_path))
    bot = oracle.make_bot(bot_name, g.utt)

    def java_step(state):
        j1, x1 = board.rows("masked", rng, g.masks(1))
        pa0, entries = g.bot_action(bot, 0)
        g.issue(pa0)
        g.issue(g.agent_action(1, j1))
        if g.cycle():
            bot.gameOver(g.gs.winner())
        (opp,) = _action_lists(label, g, state, params.num_slots, entries)
        return x1, opp

    return _replay(label, g, params, cycles, java_step, step=STEP_LEARNER_P1)


__all__ = ["play_learner_p1_vs_bot", "BENCHMARK_MAPS", "INIT", "POLICIES", "ROW_HIGH", "SMALL_MAPS", "STEP", "Result",
           "java_map_path", "map_id", "masked_rows", "params_for", "play_bots", "play_selfplay",
           "play_vs_bot", "random_rows"]

"""The round-robin runner: every pair of agents on every map, sides alternating, the games of a
matchup vmapped in JAX; results appended to a CSV as games finish, resumable without replaying.

Schedule. For each map and each unordered pair `(a, b)` (config order, `a` first), the matchup's
`games_per_matchup` games alternate seats: even game indices put `a` on player 0, odd ones `b`, so
every ordered pair is played equally often.

Batches. The game loop is compiled once per map and per pair of action kinds ("list" for bots,
"rows" for networks); each seat's agents are `lax.switch` branches. A batch holds games whose
seats run the same branch (with `batch: "map"`, every such game of the map, all matchups
together; with `batch: "matchup"`, one matchup's games of one seat order), so the branch is an
unbatched runtime argument and the switch really runs one policy per seat; agents sharing a
program (the scripted bots) are told apart per game by their data, or per batch where the data
is large (a network's weights: `PER_GAME_DATA_LIMIT`). The batches of a program are padded to
one length, so a new matchup costs no compile. A batch is a queue played on `lanes` lanes: when
a game ends, its lane takes the next game of the queue (fresh state and memories, the game's
own key), so a batch costs about the sum of its games' lengths, not its size times its longest
game. The loop runs in chunks of `chunk_steps` cycles (a `lax.while_loop` that also stops once
every game of the batch has ended); between chunks the host appends the newly finished games to
the CSV and advances the progress bar. With `dedupe_deterministic` (default), a pair of
deterministic agents (policies that ignore their key) plays one game per seat order, recorded
for each of its games with those seats: they would be the same game.

Reproducibility. A game's random key is derived from the config seed and the game's identity (map
name, the two agents' names in seat order, game index), never from its batch or position, so a
game gives the same result whichever batch, lane or cycle it is played on: an interrupted
tournament resumes by playing only the games missing from the CSV. A Java agent's matchups run
in the Java engine (`java_mode`), one game at a time, appended the same way.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import os
import sys
import time
import zlib
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from jaxrts.replay.trace import (concat_steps, initial_frame, input_record, pack_lists,
                                 save_trace, snapshot)
from jaxrts.tournament.config import ConfigError, TournamentConfig, map_stem

__all__ = ["CSV_FIELDS", "GameRecord", "Progress", "read_results", "run_tournament", "schedule",
           "game_key_data", "Tournament"]

CSV_FIELDS = ("map", "agent_a", "agent_b", "game", "agent_p0", "agent_p1", "winner",
              "winner_agent", "cycles", "terminated", "backend")
RESULTS_FILE = "results.csv"
CONFIG_COPY = "tournament_config.json"
# Fields that change what a game's result is: a resumed run must agree on them.
_GAME_FIELDS = ("seed", "sampling", "utt_version")


@dataclasses.dataclass(frozen=True)
class GameRecord:
    """One finished game. `winner`: the winning seat (0/1) or -1 for a draw (a game reaching the
    cycle limit included); `cycles`: the game's length; `terminated`: it ended by elimination."""

    map: str
    agent_a: str
    agent_b: str
    game: int
    agent_p0: str
    agent_p1: str
    winner: int
    winner_agent: str
    cycles: int
    terminated: bool
    backend: str

    @property
    def key(self) -> tuple:
        return (self.map, self.agent_a, self.agent_b, self.game)

    def row(self) -> dict:
        d = dataclasses.asdict(self)
        d["terminated"] = int(self.terminated)
        return d

    @classmethod
    def from_row(cls, row: dict) -> "GameRecord":
        return cls(map=row["map"], agent_a=row["agent_a"], agent_b=row["agent_b"],
                   game=int(row["game"]), agent_p0=row["agent_p0"], agent_p1=row["agent_p1"],
                   winner=int(row["winner"]), winner_agent=row["winner_agent"],
                   cycles=int(row["cycles"]), terminated=bool(int(row["terminated"])),
                   backend=row["backend"])


def make_record(map_name, a, b, game, p0, p1, winner, cycles, terminated, backend) -> GameRecord:
    winner = int(winner)
    return GameRecord(map=map_name, agent_a=a, agent_b=b, game=int(game), agent_p0=p0,
                      agent_p1=p1, winner=winner,
                      winner_agent="draw" if winner < 0 else (p0 if winner == 0 else p1),
                      cycles=int(cycles), terminated=bool(terminated), backend=backend)


def schedule(config: TournamentConfig) -> list[tuple[str, str, str, int, str, str]]:
    """Every game of the tournament: `(map, agent_a, agent_b, game, agent_p0, agent_p1)`."""
    out = []
    for m in config.maps:
        stem = map_stem(m)
        for a, b in itertools.combinations(config.agent_names, 2):
            for g in range(config.games_per_matchup):
                p0, p1 = (a, b) if g % 2 == 0 else (b, a)
                out.append((stem, a, b, g, p0, p1))
    return out


def game_key_data(seed: int, map_name: str, p0: str, p1: str, game: int) -> np.ndarray:
    """The `jax.random` key data of one game (uint32[2]), from its identity only."""
    h = zlib.crc32(f"{map_name}\0{p0}\0{p1}\0{game}".encode())
    return np.array([np.uint32(seed & 0xFFFFFFFF), np.uint32(h)], dtype=np.uint32)


def read_results(path: str | Path) -> list[GameRecord]:
    """The records of a results CSV (none if it does not exist). A last line cut short by an
    interruption is ignored."""
    path = Path(path)
    if not path.exists():
        return []
    out = []
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            try:
                out.append(GameRecord.from_row(row))
            except (KeyError, TypeError, ValueError):
                continue
    return out


class _CsvSink:
    """Appends records to the results CSV, flushed to disk after each batch of rows."""

    def __init__(self, path: Path):
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists() and path.stat().st_size > 0:
            with path.open("rb") as f:  # an interrupted write may leave a partial last line
                f.seek(-1, os.SEEK_END)
                if f.read(1) != b"\n":
                    with path.open("a") as g:
                        g.write("\n")
        new = not path.exists() or path.stat().st_size == 0
        self.f = path.open("a", newline="")
        self.w = csv.DictWriter(self.f, fieldnames=CSV_FIELDS)
        if new:
            self.w.writeheader()
            self.f.flush()

    def write(self, records: Iterable[GameRecord]) -> None:
        for r in records:
            self.w.writerow(r.row())
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self):
        self.f.close()


class Progress:
    """A dependency-free progress bar on stderr (a line per update when not a terminal)."""

    def __init__(self, total: int, done: int = 0, stream=None, width: int = 30):
        self.total, self.done, self.width = total, done, width
        self.stream = stream if stream is not None else sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.monotonic()
        self.start = done

    def update(self, n: int, desc: str = "") -> None:
        self.done += n
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(frac * self.width)
        rate = (self.done - self.start) / max(time.monotonic() - self.t0, 1e-9)
        line = (f"[{bar:<{self.width}}] {self.done}/{self.total} games "
                f"({rate:.2f}/s) {desc}")
        if self.tty:
            self.stream.write("\r" + line[:160].ljust(160))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


# ------------------------------------------------------------------------------------------------
# The JAX game loop

# A shared program's data (per agent) up to this many elements is gathered per game, so games of
# several of its agents share a batch (the scripted bots' `BotSpec`); larger data (a network's
# weights) is indexed once per batch, and the batches are split by agent instead: a per-game
# gather would copy the weights for every game and make every layer a batched-weights product.
PER_GAME_DATA_LIMIT = 1024


class _Program:
    """The compiled game loop of one map for one pair of action kinds (see the module doc).

    A batch is a queue of games played on `lanes` lanes: a lane whose game ended takes the next
    game of the queue at the following cycle (fresh state, bot memories and the game's own key),
    so the loop runs about `sum(lengths) / lanes` cycles instead of `len(batch) * max(length)`
    game-steps, and a game is the same game whichever lane or cycle it starts on. With traces,
    every game has its own lane from cycle 0 (the snapshots are per lane)."""

    def __init__(self, params, agents0, agents1, chunk_steps: int, trace: bool,
                 lanes: int | None = None, fast_compile: bool = False):
        from jaxrts.compile_options import jit

        self.params = params
        self.agents0, self.agents1 = tuple(agents0), tuple(agents1)
        self.groups0, self.where0 = _groups(self.agents0)
        self.groups1, self.where1 = _groups(self.agents1)
        self.chunk_steps = int(chunk_steps)
        self.trace = bool(trace)
        self.lanes = None if not lanes else int(lanes)
        self._pad0 = _action_capacity(params, self.groups0, 0)
        self._pad1 = _action_capacity(params, self.groups1, 1)
        self._chunk = jit(self._chunk_impl, fast=fast_compile)

    def seat_index(self, seat: int, name: str) -> np.ndarray:
        """The runtime index `(group, member)` of agent `name` on `seat`."""
        agents, where = (self.agents0, self.where0) if seat == 0 else (self.agents1, self.where1)
        k = [a.name for a in agents].index(name)
        return np.asarray(where[k], np.int32)

    def batch_key(self, seat: int, name: str) -> tuple:
        """What the games of one batch share on `seat`: the group, and the member too where the
        group's data is indexed per batch (`_Group.member_axis == "batch"`)."""
        b, m = (int(v) for v in self.seat_index(seat, name))
        groups = self.groups0 if seat == 0 else self.groups1
        return (b, m if groups[b].member_axis == "batch" else None)

    def lane_count(self, queue: int) -> int:
        return queue if (self.trace or self.lanes is None) else min(self.lanes, queue)

    # -- per game ----------------------------------------------------------------------------
    def _policy(self, groups, pad, player, branch, bmember, member, key, state, states):
        """Seat `player`'s action: `branch` (unbatched) picks the group, the member of a shared
        program is `member` (per game) or `bmember` (per batch) by the group's `member_axis`."""
        import jax

        def run(b):
            grp = groups[b]

            def f(key, state, states):
                if grp.program is None:
                    action, new = grp.policy(key, self.params, state, states[b], player)
                else:
                    m = {None: 0, "batch": bmember, "game": member}[grp.member_axis]
                    data = jax.tree.map(lambda x: x[m], grp.data)
                    action, new = grp.program(*data, key, self.params, state, states[b], player)
                return _pad_action(action, pad), states[:b] + (new,) + states[b + 1:]
            return f

        if len(groups) == 1:
            return run(0)(key, state, states)
        return jax.lax.switch(branch, [run(b) for b in range(len(groups))], key, state, states)

    def _fresh(self):
        """A new game's lane: the map's initial state and every group's initial memory."""
        from jaxrts.env import game

        return {"state": game.init(self.params),
                "s0": tuple(g.init_state(self.params, 0) for g in self.groups0),
                "s1": tuple(g.init_state(self.params, 1) for g in self.groups1)}

    def _step_lane(self, b0, bm0, b1, bm1, m0, m1, lane):
        import jax
        import jax.numpy as jnp

        from jaxrts.env import game

        key, k0, k1 = jax.random.split(jax.random.wrap_key_data(lane["key"]), 3)
        a0, s0 = self._policy(self.groups0, self._pad0, 0, b0, bm0, m0, k0, lane["state"],
                              lane["s0"])
        a1, s1 = self._policy(self.groups1, self._pad1, 1, b1, bm1, m1, k1, lane["state"],
                              lane["s1"])
        state, info = game.step(self.params, lane["state"], a0, a1)
        end = info.terminated | info.truncated
        newly = ~lane["done"] & end
        # With traces, each seat's input of the step (the replay's re-steppable record).
        inputs = (input_record(a0), input_record(a1)) if self.trace else None
        return ({**lane, "state": state, "s0": s0, "s1": s1, "key": jax.random.key_data(key),
                 "done": lane["done"] | end},
                newly, info.winner.astype(jnp.int32), state.time, info.terminated, inputs)

    def _carry(self, lanes: int, queue: int, key_width: int):
        """The loop's starting carry (host zeros): every lane idle, no game finished."""
        import jax

        lane = jax.eval_shape(self._fresh)
        lane = jax.tree.map(lambda s: np.zeros((lanes,) + s.shape, s.dtype), lane)
        lane.update(key=np.zeros((lanes, key_width), np.uint32),
                    game=np.full(lanes, -1, np.int32),
                    done=np.ones(lanes, bool))
        res = {"winner": np.full(queue, -1, np.int32), "cycles": np.zeros(queue, np.int32),
               "terminated": np.zeros(queue, bool), "finished": np.zeros(queue, bool)}
        return {"lanes": lane, "res": res, "next": np.zeros((), np.int32)}

    def _refill(self, c, q):
        """Idle lanes take the next games of the queue (in queue order)."""
        import jax
        import jax.numpy as jnp

        lanes, nxt = c["lanes"], c["next"]
        idle = lanes["done"]

        def load(c):
            take = nxt + jnp.cumsum(idle) - 1
            get = idle & (take < q["n"])
            g = jnp.where(get, take, 0)
            fresh = self._fresh()

            def put(new, old):  # fresh leaf (unbatched) into the idle lanes
                m = idle.reshape(idle.shape + (1,) * (old.ndim - 1))
                return jnp.where(m, new[None], old)

            new = {k: jax.tree.map(put, fresh[k], lanes[k]) for k in fresh}
            new.update(key=jnp.where(get[:, None], q["key_data"][g], lanes["key"]),
                       game=jnp.where(get, g, jnp.where(idle, -1, lanes["game"])),
                       done=idle & ~get)
            return {**c, "lanes": new, "next": nxt + jnp.sum(get).astype(jnp.int32)}

        return jax.lax.cond(jnp.any(idle) & (nxt < q["n"]), load, lambda c: c, c)

    def _chunk_impl(self, carry, q, b0, bm0, b1, bm1):
        """Up to `chunk_steps` cycles of a batch. `q`: the queue (`key_data`, the members
        `m0`, `m1` per game, `n` the number of real games, the rest padding); `b*` the seats'
        groups, `bm*` their per-batch members (unbatched, so `lax.switch` really runs one
        policy)."""
        import jax
        import jax.numpy as jnp

        from jaxrts.env.batching import vmap_games

        step = vmap_games(
            lambda m0, m1, lane: self._step_lane(b0, bm0, b1, bm1, m0, m1, lane))
        queued = jnp.arange(q["key_data"].shape[0]) < q["n"]

        def advance(c):
            c = self._refill(c, q)
            lanes = c["lanes"]
            g = jnp.maximum(lanes["game"], 0)
            lanes, newly, winner, cycles, term, inputs = step(q["m0"][g], q["m1"][g], lanes)
            newly = newly & (lanes["game"] >= 0)
            at = jnp.where(newly, lanes["game"], q["key_data"].shape[0])  # else dropped
            res = c["res"]
            res = {"winner": res["winner"].at[at].set(winner, mode="drop"),
                   "cycles": res["cycles"].at[at].set(cycles, mode="drop"),
                   "terminated": res["terminated"].at[at].set(term, mode="drop"),
                   "finished": res["finished"].at[at].set(True, mode="drop")}
            return {**c, "lanes": lanes, "res": res}, inputs

        if self.trace:
            def body(c, _):
                c, inputs = advance(c)
                snap = {f"frame_{k}": v for k, v in snapshot(c["lanes"]["state"]).items()}
                for seat, rec in enumerate(inputs):
                    snap.update({f"input{seat}_{k}": v for k, v in rec.items()})
                return c, snap
            return jax.lax.scan(body, carry, None, length=self.chunk_steps)

        def cond(c):
            return (c[1] < self.chunk_steps) & ~jnp.all(c[0]["res"]["finished"] | ~queued)

        carry, _ = jax.lax.while_loop(cond, lambda c: (advance(c[0])[0], c[1] + 1),
                                      (carry, jnp.zeros((), jnp.int32)))
        return carry, None

    # -- host --------------------------------------------------------------------------------
    def play(self, key_data: np.ndarray, idx0, idx1, on_finished, queue: int | None = None):
        """Play a batch of games to the end; `on_finished(indices, winner, cycles, terminated,
        traces)` is called after each chunk with the games that ended in it. `idx0`/`idx1`:
        `(branch, members)` of each seat, the branch one int, `members` one per game. `queue`:
        the batch is padded to this many games (batches of one size share one compile)."""
        import jax

        n = len(key_data)
        size = max(n, int(queue or 0))
        lanes = self.lane_count(size)

        def pad(x, dtype):
            out = np.zeros((size,) + np.shape(x)[1:], dtype)
            out[:n] = x
            return out

        m0, m1 = np.asarray(idx0[1], np.int32), np.asarray(idx1[1], np.int32)
        scalar = {}
        for name, (groups, b, m) in {"0": (self.groups0, idx0[0], m0),
                                     "1": (self.groups1, idx1[0], m1)}.items():
            if groups[int(b)].member_axis == "batch" and np.any(m != m[0]):
                raise ValueError(f"seat {name}: the games of a batch must share group "
                                 f"{int(b)}'s member (its data is indexed per batch)")
            scalar[name] = (np.int32(b), np.int32(m[0]))
        q = {"key_data": pad(key_data, np.uint32), "m0": pad(m0, np.int32),
             "m1": pad(m1, np.int32), "n": np.int32(n)}
        carry = self._carry(lanes, size, q["key_data"].shape[1])
        reported = np.zeros(n, bool)
        snaps = []
        while not reported.all():
            carry, snap = self._chunk(carry, q, *scalar["0"], *scalar["1"])
            if snap is not None:  # (steps, lanes, ...): lists packed per chunk (host memory)
                snaps.append(pack_lists(jax.device_get(snap)))
            res = jax.device_get(carry["res"])
            new = np.nonzero(res["finished"][:n] & ~reported)[0]
            if new.size:
                traces = None
                if self.trace:
                    traces = concat_steps(snaps)
                on_finished(new, res["winner"][new], res["cycles"][new], res["terminated"][new],
                            traces)
                reported[new] = True


@dataclasses.dataclass
class _Group:
    """One `lax.switch` branch: a policy of its own, or a shared program with stacked data.
    `member_axis`: how a game finds its member's data: None (one member), "game" (gathered per
    game; small data) or "batch" (one member per batch; data over `PER_GAME_DATA_LIMIT`)."""

    policy: object
    program: object
    init_state: object
    data: object = None
    members: list = dataclasses.field(default_factory=list)
    member_axis: str | None = None


def _groups(agents):
    """Branches for the agents of one seat and each agent's `(branch, member)` index."""
    import jax
    import jax.numpy as jnp

    groups, where, datas = [], [], []
    for a in agents:
        for b, g in enumerate(groups):
            if (a.program is not None and g.program is a.program
                    and g.init_state is a.init_state
                    and jax.tree.structure(a.data) == jax.tree.structure(datas[b][0])
                    and all(np.shape(x) == np.shape(y) for x, y in
                            zip(jax.tree.leaves(a.data), jax.tree.leaves(datas[b][0])))):
                where.append((b, len(g.members)))
                g.members.append(a.name)
                datas[b].append(a.data)
                break
        else:
            where.append((len(groups), 0))
            groups.append(_Group(policy=a.policy, program=a.program, init_state=a.init_state,
                                 members=[a.name]))
            datas.append([a.data])
    for g, d in zip(groups, datas):
        if g.program is not None:
            g.data = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *d)
            size = sum(int(np.size(x)) for x in jax.tree.leaves(d[0]))
            g.member_axis = (None if len(d) == 1 else
                             "game" if size <= PER_GAME_DATA_LIMIT else "batch")
    return groups, where


def _group_call(grp, params, key, state, bot_state, player):
    """A group's policy with its first member's data (for tracing)."""
    if grp.program is None:
        return grp.policy(key, params, state, bot_state, player)
    import jax

    data = jax.tree.map(lambda x: x[0], grp.data)
    return grp.program(*data, key, params, state, bot_state, player)


def _action_capacity(params, groups, player):
    """The largest action-list length the groups of a seat emit (rows: None); one trace per
    group (its members share the program and the data shapes)."""
    import jax

    from jaxrts.env import game
    from jaxrts.env.state import ActionList

    caps = []
    state = jax.eval_shape(game.init, params)
    key = jax.eval_shape(lambda: jax.random.key(0))
    for g in groups:
        bs = jax.eval_shape(lambda: g.init_state(params, player))
        out, _ = jax.eval_shape(lambda k, s, b: _group_call(g, params, k, s, b, player), key,
                                state, bs)
        if isinstance(out, ActionList):
            caps.append(out.unit.shape[0])
    return max(caps) if caps else None


def _pad_action(action, capacity):
    import jax.numpy as jnp

    from jaxrts.env.state import ActionList, AgentRows

    if isinstance(action, AgentRows):  # one dtype, so the lax.switch branches of any agents agree
        return AgentRows(action.rows.astype(jnp.int32))
    if not isinstance(action, ActionList):
        return action
    n = action.unit.shape[0]
    fields = {}
    for f in ("unit", "action_type", "direction", "produce_type", "target_x", "target_y",
              "duration"):
        v = getattr(action, f).astype(jnp.int32)
        if n < capacity:
            fill = -1 if f == "unit" else 0
            v = jnp.concatenate([v, jnp.full((capacity - n,), fill, jnp.int32)])
        fields[f] = v
    return ActionList(**fields)


# ------------------------------------------------------------------------------------------------
# The tournament

class Tournament:
    """A validated config bound to its output directory: resumable runs and their records."""

    def __init__(self, config: TournamentConfig, output_dir: str | Path | None = None,
                 jax_agents: dict | None = None):
        """`jax_agents`: ready `JaxAgent`s by name that replace the config's specs of that name
        (e.g. a policy with in-memory parameters during training)."""
        self.config = config
        self.out = Path(output_dir if output_dir is not None else config.output_dir)
        self.results_path = self.out / RESULTS_FILE
        self.jax_agents = {}
        self.java_agents = {}
        from jaxrts.tournament.agents import build_jax_agent

        # Build every agent now: an agent that cannot be built fails before any game runs.
        given = dict(jax_agents or {})
        for spec in config.agents:
            if spec.name in given:
                self.jax_agents[spec.name] = given[spec.name]
            elif spec.type == "java":
                self.java_agents[spec.name] = spec
            else:
                self.jax_agents[spec.name] = build_jax_agent(spec, config.sampling)
        self._check_previous()

    def _check_previous(self):
        prev = self.out / CONFIG_COPY
        if not prev.exists():
            return
        old = json.loads(prev.read_text())
        new = self.config.to_dict()
        for f in _GAME_FIELDS:
            if old.get(f) != new.get(f):
                raise ConfigError(f"{f}: {self.out} holds results played with {f}="
                                  f"{old.get(f)!r}, not {new.get(f)!r}; use another output_dir")
        for m in self.config.maps:
            stem = map_stem(m)
            if stem in old.get("cycles", {}) and old["cycles"][stem] != self.config.cycles_for(m):
                raise ConfigError(f"max_cycles.{stem}: {self.out} holds results with "
                                  f"{old['cycles'][stem]} cycles, not {self.config.cycles_for(m)}")

    def _save_config(self):
        self.out.mkdir(parents=True, exist_ok=True)
        d = self.config.to_dict()
        prev = self.out / CONFIG_COPY
        cycles = json.loads(prev.read_text()).get("cycles", {}) if prev.exists() else {}
        cycles.update({map_stem(m): self.config.cycles_for(m) for m in self.config.maps})
        d["cycles"] = cycles
        prev.write_text(json.dumps(d, indent=2) + "\n")

    def records(self) -> list[GameRecord]:
        """The finished games of this tournament's schedule (other rows of the CSV ignored)."""
        wanted = {(m, a, b, g) for m, a, b, g, _, _ in schedule(self.config)}
        seen = {}
        for r in read_results(self.results_path):
            if r.key in wanted:
                seen.setdefault(r.key, r)
        return list(seen.values())

    def pending(self) -> list[tuple]:
        done = {r.key for r in self.records()}
        return [s for s in schedule(self.config) if s[:4] not in done]

    def run(self, progress: bool = True, stream=None) -> list[GameRecord]:
        """Play every game not yet in the CSV; returns all the schedule's records."""
        cfg = self.config
        self._save_config()
        todo = self.pending()
        total = len(schedule(cfg))
        bar = Progress(total, total - len(todo), stream=stream) if progress else None
        sink = _CsvSink(self.results_path)
        try:
            by_map: dict[str, list] = {}
            for s in todo:
                by_map.setdefault(s[0], []).append(s)
            for m in cfg.maps:
                games = by_map.get(map_stem(m), [])
                if games:
                    self._run_map(m, games, sink, bar)
        finally:
            sink.close()
            if bar:
                bar.close()
        return self.records()

    def _run_map(self, map_path: str, games: list, sink: _CsvSink, bar: Progress | None):
        cfg = self.config
        stem = map_stem(map_path)
        jax_games = [g for g in games if g[4] in self.jax_agents and g[5] in self.jax_agents]
        java_games = [g for g in games if g not in jax_games]
        if jax_games:
            self._run_jax_map(map_path, jax_games, sink, bar)
        if java_games:
            from jaxrts.tournament import java_mode

            for g in java_games:
                _, a, b, gi, p0, p1 = g
                rec = java_mode.play_game(cfg, map_path, self._entrant(p0), self._entrant(p1),
                                          a, b, gi)
                sink.write([rec])
                if bar:
                    bar.update(1, f"{stem} {p0} vs {p1} (java)")

    def _entrant(self, name):
        return self.jax_agents.get(name) or self.java_agents[name]

    def _run_jax_map(self, map_path: str, games: list, sink: _CsvSink, bar: Progress | None):
        from jaxrts.env.maps import load_map

        cfg = self.config
        stem = map_stem(map_path)
        params = load_map(map_path, utt_version=cfg.utt_version,
                          max_cycles=cfg.cycles_for(map_path))
        kinds = {}
        for name, ag in self.jax_agents.items():
            kinds.setdefault(ag.kind, []).append(name)
        # Deterministic pairs: one game per seat order, its result copied to the other games.
        copies: dict[tuple, list] = {}
        if cfg.dedupe_deterministic:
            reps: dict[tuple, tuple] = {}
            kept = []
            for g in games:
                if self.jax_agents[g[4]].deterministic and self.jax_agents[g[5]].deterministic:
                    k = (g[1], g[2], g[4], g[5])
                    if k in reps:
                        copies[reps[k]].append(g)
                        continue
                    reps[k] = g
                    copies[g] = []
                kept.append(g)
            games = kept
        programs = {}
        # "matchup": one batch per matchup and seat order; "map": one batch per pair of policy
        # branches (kinds and programs; and agents, where a shared program's data is indexed
        # per batch) holding every such game of the map. Either way a batch's seats each run
        # one branch (a real `lax.switch`), and agents sharing a program are told apart per
        # game by their data. The batches of a program are padded to one queue length, so
        # they share its compile.
        batches: dict[tuple, list] = {}
        for g in games:
            k0, k1 = self.jax_agents[g[4]].kind, self.jax_agents[g[5]].kind
            if (k0, k1) not in programs:
                programs[(k0, k1)] = _Program(
                    params, [self.jax_agents[n] for n in kinds[k0]],
                    [self.jax_agents[n] for n in kinds[k1]], cfg.chunk_steps, cfg.save_traces,
                    lanes=cfg.lanes, fast_compile=cfg.xla_fast_compile)
            prog = programs[(k0, k1)]
            key = ((k0, k1) + prog.batch_key(0, g[4]) + prog.batch_key(1, g[5])
                   if cfg.batch == "map" else (k0, k1, g[1], g[2], g[4], g[5]))
            batches.setdefault(key, []).append(g)
        queue = {}
        for key, batch in batches.items():
            queue[key[:2]] = max(queue.get(key[:2], 0), len(batch))
        trace_dir = self.out / "traces" / stem
        frame0 = initial_frame(params) if cfg.save_traces else None
        for key, batch in batches.items():
            prog = programs[key[:2]]
            key_data = np.stack([game_key_data(cfg.seed, stem, g[4], g[5], g[3]) for g in batch])
            w0 = np.stack([prog.seat_index(0, g[4]) for g in batch])
            w1 = np.stack([prog.seat_index(1, g[5]) for g in batch])
            idx0, idx1 = (int(w0[0, 0]), w0[:, 1]), (int(w1[0, 0]), w1[:, 1])

            def finished(idx, winner, cycles, terminated, traces, batch=batch):
                recs = []
                for j, i in enumerate(idx):
                    for _, a, b, gi, p0, p1 in [batch[i]] + copies.get(batch[i], []):
                        recs.append(make_record(stem, a, b, gi, p0, p1, winner[j], cycles[j],
                                                terminated[j], "jax"))
                        if traces is not None:
                            n = int(cycles[j])
                            save_game_trace(trace_dir / f"{a}_vs_{b}_g{gi}.npz", params,
                                            frame0, {k: v[:n, i] for k, v in traces.items()},
                                            p0, p1, int(winner[j]), stem,
                                            {"terminated": bool(terminated[j]),
                                             "seed": cfg.seed})
                sink.write(recs)
                if bar:
                    bar.update(len(recs), f"{stem} ({len(batch)} games in the batch)")


            prog.play(key_data, idx0, idx1, finished, queue=queue[key[:2]])


def trace_path(out_dir, record) -> Path:
    """Where `save_traces` writes a game's trace: `traces/<map>/<a>_vs_<b>_g<game>.npz`."""
    return (Path(out_dir) / "traces" / record.map
            / f"{record.agent_a}_vs_{record.agent_b}_g{record.game}.npz")


def save_game_trace(path, params, frame0: dict, steps: dict, p0: str, p1: str, winner: int,
                    map_name: str, meta: dict) -> Path:
    """One game's version-2 trace (`jaxrts.replay.trace`) from the loop's per-step records
    (`frame_*`: the state after each step, `input{seat}_*`: the inputs of the step) and the
    map's initial frame."""
    steps = pack_lists(steps)  # this game's own longest list
    frames = {k[6:]: np.concatenate([np.asarray(frame0[k[6:]])[None], v])
              for k, v in steps.items() if k.startswith("frame_")}
    inputs = tuple({k[len(f"input{s}_"):]: v for k, v in steps.items()
                    if k.startswith(f"input{s}_")} for s in (0, 1))
    return save_trace(path, params=params, frames=frames, inputs=inputs, agent_p0=p0,
                      agent_p1=p1, winner=winner, map_name=map_name, meta=meta)


def run_tournament(config: TournamentConfig, output_dir=None, progress: bool = True,
                   report: bool = True, stream=None, jax_agents: dict | None = None,
                   all_replays: bool = False):
    """Run (or resume) a tournament and, by default, write its reports (`all_replays`: a
    replay page for every saved game, not one per matchup and seat order). Returns the
    records."""
    t = Tournament(config, output_dir, jax_agents=jax_agents)
    records = t.run(progress=progress, stream=stream)
    if report:
        from jaxrts.tournament.report import write_reports

        write_reports(config, records, t.out, all_replays=all_replays)
    return records

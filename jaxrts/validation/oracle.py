"""The Java oracle: one gym-microrts 0.6.0 `rts.GameState` driven from Python.

`JavaGame` wraps a Java game state and drives it through the exact entry points gym uses:

- `masks(player)`: `tests.JNIGridnetClientSelfPlay.getMasks(player)` (source bit + 78 per cell),
  computed by a client object whose `gs`/`pgs` fields point at this game;
- `step_selfplay(rows0, rows1)`: the game part of `JNIGridnetClientSelfPlay.gameStep` (player 0
  decoded by `JNIAI.getAction`, filled with NONE(1) and `issueSafe`d, then player 1 decoded on the
  state that already holds player 0's assignments, then one `cycle()`); `step_selfplay_client`
  calls that Java method itself;
- `step_vs_bot(rows0, bot)`: the order of `JNIGridnetClient.gameStep` (agent and bot both choose on
  the pre-issue state, `issueSafe(agent)`, `issueSafe(bot)`, `cycle()`), returning the bot's
  `PlayerAction` as plain entries recorded before `issueSafe` rewrote them;
- `canonical()`: the full state as plain Python (see `compare.py` for the same structure built from
  a JAX `GameState`), and `to_jax_state` / `from_jax_state` to move a state between the engines.

As in gym's Python (`vec_env.py: step_async`), agent rows are sent only for the cells whose source
mask bit is 1, in ascending cell order, with the cell index prepended. (Java would skip the other
rows anyway; the filter only matters for speed and for mirroring gym exactly.)

The Java classes are looked up with `jpype.JClass`: the repository's own Python package `tests`
shadows Java's `tests` package, so `import tests` must never be used for the JNI clients.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from jaxrts.validation.java import OracleUnavailable, sdist_maps_dir, start_jvm

__all__ = [
    "BOTS", "JavaGame", "OracleUnavailable", "action_list_from_java", "canonical_to_jax_state",
    "java_classes", "make_bot", "player_action_entries", "resolve_java_map", "seed_java_random",
    "silence_java_output",
]

NONE, MOVE, HARVEST, RETURN, PRODUCE, ATTACK = range(6)
_DIRECTIONAL = (MOVE, HARVEST, RETURN, PRODUCE)
MASK_LEN = 79  # 1 source bit + 6 types + 4*4 directions + 7 produce types + 7*7 attack cells

_J: SimpleNamespace | None = None


def java_classes() -> SimpleNamespace:
    """Start the JVM (once) and return the Java classes the oracle uses."""
    global _J
    if _J is not None:
        return _J
    start_jvm()
    import jpype

    C = jpype.JClass
    _J = SimpleNamespace(
        jpype=jpype,
        JArray=jpype.JArray,
        JInt=jpype.JInt,
        UnitTypeTable=C("rts.units.UnitTypeTable"),
        PhysicalGameState=C("rts.PhysicalGameState"),
        GameState=C("rts.GameState"),
        Player=C("rts.Player"),
        Unit=C("rts.units.Unit"),
        UnitAction=C("rts.UnitAction"),
        UnitActionAssignment=C("rts.UnitActionAssignment"),
        PlayerAction=C("rts.PlayerAction"),
        JNIAI=C("ai.jni.JNIAI"),
        SelfPlayClient=C("tests.JNIGridnetClientSelfPlay"),
        RewardFunctionInterface=C("ai.rewardfunction.RewardFunctionInterface"),
        StringWriter=C("java.io.StringWriter"),
        System=C("java.lang.System"),
    )
    # `GameState.time` is protected; set it through reflection when building a state.
    _J.time_field = _J.GameState.class_.getDeclaredField("time")
    _J.time_field.setAccessible(True)
    return _J


# ------------------------------------------------------------------------------------------------
# Bots and Java-side randomness

# name -> (Java class, constructed with the UTT?). gym's `microrts_ai.py` builds PassiveAI,
# RandomBiasedAI and RandomBiasedSingleUnitAI without arguments and the others with the UTT;
# the abstraction-layer bots then use their default pathfinding (AStarPathFinding).
BOTS = {
    "PassiveAI": ("ai.PassiveAI", False),
    "RandomAI": ("ai.RandomAI", False),
    "RandomBiasedAI": ("ai.RandomBiasedAI", False),
    "RandomBiasedSingleUnitAI": ("ai.RandomBiasedSingleUnitAI", False),
    "WorkerRush": ("ai.abstraction.WorkerRush", True),
    "LightRush": ("ai.abstraction.LightRush", True),
    "HeavyRush": ("ai.abstraction.HeavyRush", True),
    "RangedRush": ("ai.abstraction.RangedRush", True),
    "EconomyRush": ("ai.abstraction.EconomyRush", True),
    "WorkerDefense": ("ai.abstraction.WorkerDefense", True),
    "LightDefense": ("ai.abstraction.LightDefense", True),
    "HeavyDefense": ("ai.abstraction.HeavyDefense", True),
    "RangedDefense": ("ai.abstraction.RangedDefense", True),
    "WorkerRushPlusPlus": ("ai.abstraction.WorkerRushPlusPlus", True),
    "POWorkerRush": ("ai.abstraction.partialobservability.POWorkerRush", True),
    "POLightRush": ("ai.abstraction.partialobservability.POLightRush", True),
    "POHeavyRush": ("ai.abstraction.partialobservability.POHeavyRush", True),
    "PORangedRush": ("ai.abstraction.partialobservability.PORangedRush", True),
    "CoacAI": ("ai.coac.CoacAI", True),
    "NaiveMCTS": ("ai.mcts.naivemcts.NaiveMCTS", True),
}
_BOT_ALIASES = {k.lower(): k for k in BOTS}
_BOT_ALIASES.update({"passive": "PassiveAI", "random": "RandomBiasedAI",
                     "randombiased": "RandomBiasedAI", "workerrushai": "WorkerRush",
                     "lightrushai": "LightRush", "coac": "CoacAI"})


def make_bot(name: str, utt=None, utt_version: int = 1):
    """A fresh Java bot by name (see `BOTS`; case-insensitive), built as gym builds it.

    `utt`: the Java `UnitTypeTable` of the game (pass `game.utt`); default a new table of
    `utt_version`. Random bots draw from static Java generators: see `seed_java_random`."""
    J = java_classes()
    key = _BOT_ALIASES.get(str(name).lower())
    if key is None:
        raise ValueError(f"make_bot: unknown bot {name!r}; known: {', '.join(BOTS)}")
    cls_name, with_utt = BOTS[key]
    cls = J.jpype.JClass(cls_name)
    if not with_utt:
        return cls()
    if utt is None:
        utt = J.UnitTypeTable() if utt_version == 1 else J.UnitTypeTable(int(utt_version))
    return cls(utt)


# Static generators the engine and the random bots draw from (java-oracle-notes.md).
_STATIC_RANDOMS = (("util.Sampler", "generator"), ("rts.PlayerActionGenerator", "r"),
                   ("rts.GameState", "r"), ("rts.UnitAction", "r"))


def seed_java_random(seed: int) -> None:
    """Reseed the static `java.util.Random` objects of the engine and the random bots, so that
    a game with RandomBiasedAI (or v3 damage) repeats. Seeding a bot instance does nothing."""
    J = java_classes()
    for cls_name, field in _STATIC_RANDOMS:
        f = J.jpype.JClass(cls_name).class_.getDeclaredField(field)
        f.setAccessible(True)
        f.get(None).setSeed(int(seed))


def silence_java_output(stdout: bool = True, stderr: bool = False) -> None:
    """Send Java's `System.out` (and optionally `System.err`) to a null stream."""
    J = java_classes()
    OutputStream = J.jpype.JClass("java.io.OutputStream")
    PrintStream = J.jpype.JClass("java.io.PrintStream")
    null = PrintStream(OutputStream.nullOutputStream())
    if stdout:
        J.System.setOut(null)
    if stderr:
        J.System.setErr(null)


def player_action_entries(pa) -> list[tuple[int, int, int, int, int, int, int]]:
    """A Java `PlayerAction` as a list of `(x, y, action_type, parameter, unit_type_id or -1,
    target_x, target_y)` in its order. `x, y` is the unit's current position; the target is the
    absolute ATTACK_LOCATION cell and -1, -1 for every other type; `parameter` is the NONE
    duration or the direction (-1 for ATTACK). Read before `issueSafe`, which rewrites the pairs."""
    out = []
    for p in pa.getActions():
        u, ua = p.m_a, p.m_b
        t = int(ua.getType())
        ut = ua.getUnitType()
        if t == ATTACK:
            tx, ty, param = int(ua.getLocationX()), int(ua.getLocationY()), -1
        else:
            tx, ty, param = -1, -1, int(ua.getDirection())
        out.append((int(u.getX()), int(u.getY()), t, param,
                    -1 if ut is None else int(ut.ID), tx, ty))
    return out


# ------------------------------------------------------------------------------------------------
# Map paths

def resolve_java_map(map_path) -> Path:
    """An existing path as given; otherwise looked up in the sdist's `maps/` folder (a leading
    `maps/` is allowed)."""
    p = Path(map_path)
    if p.exists():
        return p
    rel = Path(*p.parts[1:]) if p.parts and p.parts[0] == "maps" else p
    q = sdist_maps_dir() / rel
    if q.exists():
        return q
    raise FileNotFoundError(f"map {map_path!s} not found (neither as given nor under {q.parent})")


def _write_blank_map(width: int, height: int, terrain: np.ndarray) -> str:
    """A temporary map XML with this size and terrain and no units: only used to size a
    JNI client's mask arrays (the client's own state is replaced by the oracle's)."""
    t = "".join(str(int(v)) for v in np.asarray(terrain).reshape(-1))
    xml = (f'<rts.PhysicalGameState width="{width}" height="{height}"><terrain>{t}</terrain>'
           '<players><rts.Player ID="0" resources="0"/><rts.Player ID="1" resources="0"/>'
           '</players><units></units></rts.PhysicalGameState>')
    fd, path = tempfile.mkstemp(prefix="jaxrts_blank_", suffix=".xml")
    with os.fdopen(fd, "w") as f:
        f.write(xml)
    return path


# ------------------------------------------------------------------------------------------------

class JavaGame:
    """One Java game (`rts.GameState`) of the gym-microrts 0.6.0 engine.

    `map_path`: a map XML (absolute, relative, or relative to the sdist's `maps/`), loaded with
    `PhysicalGameState.load`. `utt_version`: 1 is `UnitTypeTable()` (gym's table), else
    `UnitTypeTable(version)`. `reset_ids`: set the JVM-wide `Unit.next_ID` to 0 before loading, so
    the unit IDs of a game repeat (no rule depends on them).

    State-changing methods bump an internal version that invalidates the cached source masks; if
    you change `self.gs` behind the oracle's back, call `touch()`.
    """

    def __init__(self, map_path=None, utt_version: int = 1, *, reset_ids: bool = True, _gs=None):
        J = java_classes()
        self.J = J
        self.utt_version = int(utt_version)
        if _gs is not None:  # one table per game: PRODUCE equality compares UnitType objects
            self.utt = _gs.getUnitTypeTable()
        else:
            self.utt = (J.UnitTypeTable() if self.utt_version == 1
                        else J.UnitTypeTable(self.utt_version))
        self.max_attack_radius = int(self.utt.getMaxAttackRange()) * 2 + 1
        self._read_utt()
        self.map_path = None if map_path is None else str(resolve_java_map(map_path))
        self._client = None
        self._client_size = None
        self._map_size = None
        self._blank_map = None
        self._version = 0
        self._source_cache: dict[int, tuple[int, np.ndarray]] = {}
        if _gs is not None:
            self._set_gs(_gs)
        elif self.map_path is not None:
            self.reset(reset_ids=reset_ids)
        else:
            raise ValueError("JavaGame needs a map_path (or use JavaGame.from_jax_state)")

    # -- set-up ----------------------------------------------------------------------------------
    def _read_utt(self):
        types = list(self.utt.getUnitTypes())
        self.type_names = [str(t.name) for t in types]
        self.type_ids = {n: i for i, n in enumerate(self.type_names)}
        for i, t in enumerate(types):
            assert int(t.ID) == i, "UnitType IDs are expected in insertion order"
        self._move_time = [int(t.moveTime) for t in types]
        self._attack_time = [int(t.attackTime) for t in types]
        self._harvest_time = [int(t.harvestTime) for t in types]
        self._produce_time = [int(t.produceTime) for t in types]

    def reset(self, reset_ids: bool = True) -> None:
        """Reload the map (as the JNI clients' `reset` does): time 0, no assignments."""
        if self.map_path is None:
            raise ValueError("reset: this game was not loaded from a map")
        if reset_ids:
            self.J.Unit.next_ID = 0
        pgs = self.J.PhysicalGameState.load(self.map_path, self.utt)
        self._map_size = (int(pgs.getWidth()), int(pgs.getHeight()))
        self._set_gs(self.J.GameState(pgs, self.utt))

    def _set_gs(self, gs) -> None:
        self.gs = gs
        self.pgs = gs.getPhysicalGameState()
        self.width = int(self.pgs.getWidth())
        self.height = int(self.pgs.getHeight())
        if self._client is not None:
            if self._client_size == (self.width, self.height):
                self._client.gs = gs
                self._client.pgs = self.pgs
            else:  # the client's mask arrays have the old size
                self._client = None
        self.touch()

    def touch(self) -> None:
        """Mark the state as changed (drops cached source masks)."""
        self._version += 1
        self._source_cache.clear()

    @property
    def client(self):
        """A `JNIGridnetClientSelfPlay` whose `gs`/`pgs` are this game's (no reward functions)."""
        if self._client is None:
            J = self.J
            path = self.map_path
            if path is None or self._map_size != (self.width, self.height):
                terrain = np.array([[int(self.pgs.getTerrain(x, y)) for x in range(self.width)]
                                    for y in range(self.height)])
                if self._blank_map:
                    os.unlink(self._blank_map)
                self._blank_map = path = _write_blank_map(self.width, self.height, terrain)
            c = J.SelfPlayClient(J.JArray(J.RewardFunctionInterface)(0), "", path, self.utt,
                                 False)
            c.gs = self.gs
            c.pgs = self.pgs
            self._client = c
            self._client_size = (self.width, self.height)
        return self._client

    def __del__(self):
        if getattr(self, "_blank_map", None):
            try:
                os.unlink(self._blank_map)
            except Exception:  # noqa: BLE001 - also at interpreter shutdown
                pass

    # -- simple queries --------------------------------------------------------------------------
    @property
    def time(self) -> int:
        return int(self.gs.getTime())

    def gameover(self) -> bool:
        return bool(self.gs.gameover())

    def winner(self) -> int:
        return int(self.gs.winner())

    # -- masks -----------------------------------------------------------------------------------
    def masks(self, player: int) -> np.ndarray:
        """`getMasks(player)` as `(H*W, 79)` int32: index 0 is the source bit (an idle unit of
        `player` stands here), then the 78 type/parameter bits of gym's layout."""
        # np.asarray copies a multi-dimensional Java array (the client reuses it next call).
        m = np.asarray(self.client.getMasks(int(player))).reshape(self.height * self.width,
                                                                    MASK_LEN)
        self._source_cache[int(player)] = (self._version, m[:, 0].copy())
        return m

    def source_mask(self, player: int) -> np.ndarray:
        """`(H*W,)` int32: 1 where an idle unit of `player` stands (the masks' source bit)."""
        player = int(player)
        hit = self._source_cache.get(player)
        if hit is not None and hit[0] == self._version:
            return hit[1]
        # One `getMasks` call (JNI + one array copy) beats walking the unit list from Python.
        return self.masks(player)[:, 0].copy()

    # -- actions ---------------------------------------------------------------------------------
    def java_rows(self, rows, player: int):
        """gym's `step_async` for one env: the `(H*W, 7)` rows of the source cells of `player`,
        with the cell index prepended, ascending, as a Java `int[][]`."""
        J = self.J
        rows = np.asarray(rows, dtype=np.int32)
        n = self.height * self.width
        if rows.shape != (n, 7):
            raise ValueError(f"rows must have shape (H*W, 7) = ({n}, 7), got {rows.shape}")
        cells = np.nonzero(self.source_mask(player))[0]
        if cells.size == 0:
            return J.JArray(J.JArray(J.JInt))(0)
        sel = np.concatenate([cells[:, None].astype(np.int32), rows[cells]], axis=1)
        return J.JArray.of(np.ascontiguousarray(sel))

    def agent_action(self, player: int, rows):
        """`JNIAI.getAction(player, gs, rows)`: decode (`PlayerAction.fromActionArrays`) plus
        `fillWithNones(gs, player, 1)`, on the current state. Returns the Java `PlayerAction`."""
        return self.client.ais[int(player)].getAction(int(player), self.gs,
                                                      self.java_rows(rows, player))

    def issue(self, player_action) -> bool:
        """`gs.issueSafe(pa)` (validity replacement, then `issue` with conflict resolution)."""
        r = bool(self.gs.issueSafe(player_action))
        self.touch()
        return r

    def cycle(self) -> bool:
        """`gs.cycle()`; returns game over."""
        r = bool(self.gs.cycle())
        self.touch()
        return r

    def step_selfplay(self, rows0, rows1) -> bool:
        """One step of `JNIGridnetClientSelfPlay.gameStep`: player 0's rows decoded and filled
        (`JNIAI.getAction`) and `issueSafe`d, then player 1's decoded on the state that already
        holds player 0's assignments and `issueSafe`d, then `cycle()`. Returns game over; no
        auto-reset. The client's reward trace and observations (no effect on the game) are
        skipped; `step_selfplay_client` calls the Java method itself."""
        self.issue(self.agent_action(0, rows0))
        self.issue(self.agent_action(1, rows1))
        return self.cycle()

    def step_selfplay_client(self, rows0, rows1) -> bool:
        """The same step through `JNIGridnetClientSelfPlay.gameStep` itself (slower: it also
        clones the board for its reward trace and builds both observations)."""
        a0 = self.java_rows(rows0, 0)
        a1 = self.java_rows(rows1, 1)
        self.client.gameStep(a0, a1)
        self.touch()
        return bool(self.gs.gameover())

    def bot_action(self, bot, player: int = 1):
        """`bot.getAction(player, gs)` on the current state: `(java PlayerAction, entries)`,
        the entries (`player_action_entries`) recorded before anything is issued."""
        pa = bot.getAction(int(player), self.gs)
        return pa, player_action_entries(pa)

    def step_vs_bot(self, rows0, bot) -> list:
        """One step of `JNIGridnetClient.gameStep(rows0, player=0)` against a Java bot as player 1:
        agent decode and bot choice on the pre-issue state, `issueSafe(agent)`, `issueSafe(bot)`,
        `cycle()`, and `bot.gameOver(winner)` if the game ended. Returns the bot's entries
        (`player_action_entries`, pre-issue). Game over: `self.gameover()` afterwards."""
        pa0 = self.agent_action(0, rows0)
        pa1, entries = self.bot_action(bot, 1)
        self.issue(pa0)
        self.issue(pa1)
        if self.cycle():
            bot.gameOver(self.gs.winner())
        return entries

    def step_bots(self, bot0, bot1) -> tuple[list, list]:
        """`tests.Experimenter`'s loop: both bots choose on the same state, issue p0, p1, cycle.
        Returns both entry lists."""
        pa0, e0 = self.bot_action(bot0, 0)
        pa1, e1 = self.bot_action(bot1, 1)
        self.issue(pa0)
        self.issue(pa1)
        self.cycle()
        return e0, e1

    # -- snapshots -------------------------------------------------------------------------------
    def to_json(self) -> dict:
        """`GameState.toJSON` parsed: units in list order, `actions` in insertion order."""
        w = self.J.StringWriter()
        self.gs.toJSON(w)
        return json.loads(str(w.toString()))

    def _eta(self, utype: int, atype: int, param: int, ptype: int) -> int:
        """`UnitAction.ETA(unit)` (RETURN lasts moveTime)."""
        if atype == NONE:
            return param
        if atype in (MOVE, RETURN):
            return self._move_time[utype]
        if atype == ATTACK:
            return self._attack_time[utype]
        if atype == HARVEST:
            return self._harvest_time[utype]
        if atype == PRODUCE:
            return self._produce_time[ptype]
        return 0

    def canonical(self) -> dict:
        """The full state as plain Python:

        `{time, resources: [r0, r1], gameover, winner, units: [...], assignment_order: [...]}`;
        units in unit-list order, each `{type, owner, x, y, hp, resources, action}` with `action`
        None when idle, else `{type, param, produce_type, target_x, target_y, start, duration}`
        (param: NONE's duration, the direction of MOVE/HARVEST/RETURN/PRODUCE, -1 for ATTACK;
        produce_type -1 unless PRODUCE; targets -1 unless ATTACK; start: issue cycle; duration:
        ETA). `assignment_order`: list positions of the busy units in `unitActions` order."""
        d = self.to_json()
        pgs = d["pgs"]
        units, id_to_pos = [], {}
        tid = self.type_ids
        for i, u in enumerate(pgs["units"]):
            id_to_pos[u["ID"]] = i
            units.append({"type": tid[u["type"]], "owner": u["player"], "x": u["x"], "y": u["y"],
                          "hp": u["hitpoints"], "resources": u["resources"], "action": None})
        order = []
        for a in d["actions"]:
            pos = id_to_pos[a["ID"]]
            ua = a["action"]
            t = ua["type"]
            ptype = tid[ua["unitType"]] if (t == PRODUCE and "unitType" in ua) else -1
            if t == ATTACK:
                param, tx, ty = -1, ua["x"], ua["y"]
            else:
                param, tx, ty = ua.get("parameter", -1), -1, -1
            unit = units[pos]
            unit["action"] = {"type": t, "param": param, "produce_type": ptype,
                              "target_x": tx, "target_y": ty, "start": a["time"],
                              "duration": self._eta(unit["type"], t, param, ptype)}
            order.append(pos)
        players = sorted(pgs["players"], key=lambda p: p["ID"])
        return {"time": d["time"], "resources": [p["resources"] for p in players],
                "gameover": bool(self.gs.gameover()), "winner": int(self.gs.winner()),
                "units": units, "assignment_order": order}

    # -- JAX <-> Java ------------------------------------------------------------------------------
    def to_jax_state(self, params):
        """This state as a jaxrts `GameState` for `params` (same true width/height; any padding).
        Slots follow the unit list (slot i = i-th unit, creation key i), the occupancy grid maps
        cells to slots (-1 empty), assignments get `action_seq` in insertion order. Unused fields
        of idle/empty slots are 0 (owner -1 for empty slots); a busy slot's `action_dir` is the
        direction of MOVE/HARVEST/RETURN/PRODUCE, `action_produce_type` the PRODUCE type,
        `action_target_x/y` the ATTACK cell (0 where the field does not apply)."""
        return canonical_to_jax_state(self.canonical(), params)

    @classmethod
    def from_jax_state(cls, state, params, utt_version: int = 1) -> "JavaGame":
        """A new `JavaGame` holding a Java `GameState` built from a jaxrts `GameState`: terrain
        and size from `params`, units in creation-key order (fresh JVM-unique IDs), pending
        assignments inserted in `action_seq` order with their start times, and the time.
        The Java table is `utt_version`'s (the JAX UTT arrays are not inspected)."""
        J = java_classes()
        utt = J.UnitTypeTable() if utt_version == 1 else J.UnitTypeTable(int(utt_version))
        return cls(None, utt_version, _gs=_build_java_state(J, state, params, utt))

    def load_jax_state(self, state, params) -> None:
        """Replace this game's state by one built from a jaxrts `GameState` (same UTT object)."""
        self._set_gs(_build_java_state(self.J, state, params, self.utt))


# ------------------------------------------------------------------------------------------------
# JAX state conversion (jax imported lazily: the oracle itself needs only numpy)

def _np(x):
    return np.asarray(x)


def canonical_to_jax_state(canon: dict, params):
    """A jaxrts `GameState` from a canonical snapshot (`JavaGame.canonical()` structure)."""
    import jax.numpy as jnp

    from jaxrts.env.state import GameState

    Hp, Wp = params.padded_height, params.padded_width
    N = params.num_slots
    W, H = int(_np(params.width)), int(_np(params.height))
    units = canon["units"]
    n = len(units)
    if n > N:
        raise ValueError(f"to_jax_state: {n} units do not fit in {N} slots")
    from jaxrts.env.maps import slot_table

    alive, utype, owner, x, y, hp, res = slot_table(
        [(u["type"], u["owner"], u["x"], u["y"], u["hp"], u["resources"]) for u in units], N)
    ckey = np.zeros(N, np.int32)
    busy = np.zeros(N, np.bool_)
    a_type = np.zeros(N, np.int8)
    a_dir = np.zeros(N, np.int8)
    a_ptype = np.zeros(N, np.int8)
    a_tx = np.zeros(N, np.int16)
    a_ty = np.zeros(N, np.int16)
    a_start = np.zeros(N, np.int32)
    a_dur = np.zeros(N, np.int32)
    a_seq = np.zeros(N, np.int32)
    occ = np.full((Hp, Wp), -1, np.int16)
    for i, u in enumerate(units):
        ckey[i] = i
        if not (0 <= u["x"] < W and 0 <= u["y"] < H):
            raise ValueError(f"to_jax_state: unit #{i} stands off the {W}x{H} board at "
                             f"({u['x']}, {u['y']})")
        occ[u["y"], u["x"]] = i
    for seq, i in enumerate(canon["assignment_order"]):
        a = units[i]["action"]
        t = a["type"]
        busy[i] = True
        a_type[i] = t
        a_dir[i] = a["param"] if t in _DIRECTIONAL else 0
        a_ptype[i] = a["produce_type"] if t == PRODUCE else 0
        if t == ATTACK:
            a_tx[i], a_ty[i] = a["target_x"], a["target_y"]
        a_start[i], a_dur[i], a_seq[i] = a["start"], a["duration"], seq
    return GameState(
        time=jnp.asarray(canon["time"], jnp.int32),
        player_resources=jnp.asarray(np.array(canon["resources"], np.int32)),
        alive=jnp.asarray(alive), unit_type=jnp.asarray(utype), owner=jnp.asarray(owner),
        x=jnp.asarray(x), y=jnp.asarray(y), hp=jnp.asarray(hp), resources=jnp.asarray(res),
        creation_key=jnp.asarray(ckey), next_creation_key=jnp.asarray(n, jnp.int32),
        busy=jnp.asarray(busy), action_type=jnp.asarray(a_type), action_dir=jnp.asarray(a_dir),
        action_produce_type=jnp.asarray(a_ptype), action_target_x=jnp.asarray(a_tx),
        action_target_y=jnp.asarray(a_ty), action_start=jnp.asarray(a_start),
        action_duration=jnp.asarray(a_dur), action_seq=jnp.asarray(a_seq),
        next_seq=jnp.asarray(len(canon["assignment_order"]), jnp.int32),
        occupancy=jnp.asarray(occ.reshape(-1)))


def _build_java_state(J, state, params, utt):
    """A Java `rts.GameState` equal to the jaxrts `state` (see `JavaGame.from_jax_state`)."""
    W, H = int(_np(params.width)), int(_np(params.height))
    terrain = _np(params.terrain)[:H, :W].astype(np.int32).reshape(-1)
    pgs = J.PhysicalGameState(W, H)
    pgs.setTerrain(J.JArray(J.JInt)(terrain.tolist()))
    # The public (width, height) constructor leaves the unit-position cache unallocated, and
    # `cycle()` would throw on it; allocate it as the loader's constructor does (zeros, not ready).
    pgs.unitPositionCache = J.JArray(J.JInt)(W * H)
    pres = _np(state.player_resources)
    for p in range(2):
        pgs.addPlayer(J.Player(p, int(pres[p])))
    alive = _np(state.alive)
    slots = np.nonzero(alive)[0]
    slots = slots[np.argsort(_np(state.creation_key)[slots], kind="stable")]
    f = {k: _np(getattr(state, k)) for k in (
        "unit_type", "owner", "x", "y", "hp", "resources", "busy", "action_type", "action_dir",
        "action_produce_type", "action_target_x", "action_target_y", "action_start",
        "action_duration", "action_seq")}
    types = list(utt.getUnitTypes())
    base = int(J.Unit.next_ID)
    java_units = {}
    for rank, s in enumerate(slots):
        u = J.Unit(base + rank, int(f["owner"][s]), types[int(f["unit_type"][s])],
                   int(f["x"][s]), int(f["y"][s]), int(f["resources"][s]))
        u.setHitPoints(int(f["hp"][s]))
        pgs.addUnit(u)
        java_units[int(s)] = u
    gs = J.GameState(pgs, utt)
    J.time_field.setInt(gs, int(_np(state.time)))
    busy = [int(s) for s in slots if f["busy"][s]]
    busy.sort(key=lambda s: int(f["action_seq"][s]))
    for s in busy:
        t = int(f["action_type"][s])
        if t == NONE:
            ua = J.UnitAction(NONE, int(f["action_duration"][s]))
        elif t in (MOVE, HARVEST, RETURN):
            ua = J.UnitAction(t, int(f["action_dir"][s]))
        elif t == PRODUCE:
            ua = J.UnitAction(t, int(f["action_dir"][s]), types[int(f["action_produce_type"][s])])
        elif t == ATTACK:
            ua = J.UnitAction(t, int(f["action_target_x"][s]), int(f["action_target_y"][s]))
        else:
            raise ValueError(f"from_jax_state: slot {s} has action type {t}")
        u = java_units[s]
        gs.unitActions.put(u, J.UnitActionAssignment(u, ua, int(f["action_start"][s])))
    return gs


def action_list_from_java(entries, state, capacity: int):
    """Bot entries (`player_action_entries`) as a jaxrts `ActionList` of `capacity` entries.

    Each entry's unit is found by its position on the (pre-issue) JAX `state` (units occupy
    distinct cells). ATTACK keeps the absolute target; NONE's parameter becomes `duration`;
    MOVE/HARVEST/RETURN/PRODUCE take the direction from the parameter and PRODUCE its type.
    Fields that do not apply are 0 (as in `ActionList.empty`)."""
    import jax.numpy as jnp

    from jaxrts.env.state import ActionList

    entries = list(entries)
    if len(entries) > capacity:
        raise ValueError(f"action_list_from_java: {len(entries)} entries exceed capacity "
                         f"{capacity}")
    alive = _np(state.alive)
    xs, ys = _np(state.x), _np(state.y)
    cols = {k: np.zeros(capacity, np.int32) for k in (
        "action_type", "direction", "produce_type", "target_x", "target_y", "duration")}
    unit = np.full(capacity, -1, np.int32)
    for i, (x, y, t, param, ptype, tx, ty) in enumerate(entries):
        hits = np.nonzero(alive & (xs == x) & (ys == y))[0]
        s = int(hits[0]) if len(hits) else -1
        if s < 0:
            raise ValueError(f"action_list_from_java: entry {i} {entries[i]}: no unit at "
                             f"({x}, {y}) in the JAX state")
        unit[i] = s
        cols["action_type"][i] = t
        if t == NONE:
            cols["duration"][i] = param
        elif t in _DIRECTIONAL:
            cols["direction"][i] = param
            if t == PRODUCE:
                cols["produce_type"][i] = ptype
        elif t == ATTACK:
            cols["target_x"][i], cols["target_y"][i] = tx, ty
    return ActionList(unit=jnp.asarray(unit), **{k: jnp.asarray(v) for k, v in cols.items()})

"""Replay traces: one game as `.npz`, version 2 (states, pending actions, inputs, the map) or the
tournament's version 1 (states only). The format is documented in `docs/REPLAYS.md`.

Version 2 holds, per cycle `t = 0..n` (frame 0 is the map's initial state, frame `t` the state
after `t` steps), every unit slot's table row *and* its pending assignment (the fields of
`GameState` that Java's `UnitActionAssignment` holds), both players' resources, and, per step
`t = 0..n-1`, each player's input to `game.step` (GridNet rows or a bot's ordered action list).
It also carries the game's `GameParams` leaf by leaf, so a trace re-steps through `game.step`
without the map file, the agents or their keys (`restep`): the inputs are the game.

Only numpy and the env layer are imported here (the tournament and the trainer write traces;
the viewer reads them).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

__all__ = ["VERSION", "UNIT_FIELDS", "V1_UNIT_FIELDS", "LIST_FIELDS", "Trace", "snapshot",
           "input_record", "initial_frame", "save_trace", "load_trace", "restep",
           "frames_from_states", "pack_lists", "concat_steps"]

VERSION = 2
# Per-slot fields of a frame (GameState names). V1 traces hold the first seven.
UNIT_FIELDS = ("alive", "unit_type", "owner", "x", "y", "hp", "resources", "busy", "action_type",
               "action_dir", "action_produce_type", "action_target_x", "action_target_y",
               "action_start", "action_duration")
V1_UNIT_FIELDS = UNIT_FIELDS[:7]
FRAME_FIELDS = UNIT_FIELDS + ("player_resources", "time")
# An `ActionList` entry's fields, stored as int16 (slots < 2**15, coordinates < 256).
LIST_FIELDS = ("unit", "action_type", "direction", "produce_type", "target_x", "target_y",
               "duration")


def snapshot(state) -> dict:
    """The frame of a `GameState` (jittable; under vmap a frame per game)."""
    return {k: getattr(state, k) for k in FRAME_FIELDS}


def input_record(action) -> dict:
    """One player's input of a step, as stored: `{"rows": int8 (cells, 7)}` for `AgentRows`
    (every component fits int8: the largest is the attack index, < 49), else the list's fields
    as int16. Jittable."""
    import jax.numpy as jnp

    from jaxrts.env.state import AgentRows

    if isinstance(action, AgentRows):
        return {"rows": action.rows.astype(jnp.int8)}
    return {f: getattr(action, f).astype(jnp.int16) for f in LIST_FIELDS}


def initial_frame(params) -> dict:
    """Frame 0 on the host: the map's initial state."""
    import jax

    from jaxrts.env import game

    return jax.device_get(snapshot(game.init(params)))


def frames_from_states(states) -> dict:
    """Host frames `{field: (T, ...)}` of a stacked `GameState` (leading axis: cycles)."""
    import jax

    return {k: np.asarray(v) for k, v in jax.device_get(snapshot(states)).items()}


def pack_lists(rec: dict, axis: int = -1) -> dict:
    """Host records with each seat's action-list entries packed: the used entries (`unit >=
    0`) first, in list order, and the list cut to the longest use. `issue_action_list` skips
    an unused entry, so the packed list issues exactly as the full one; a bot's list is
    mostly unused capacity (one entry per slot), which would otherwise be most of a trace."""
    out = dict(rec)
    for seat in (0, 1):
        key = f"input{seat}_unit"
        if key not in rec:
            continue
        unit = np.asarray(rec[key])
        order = np.argsort(unit < 0, axis=axis, kind="stable")
        k = max(1, int((unit >= 0).sum(axis=axis).max(initial=0)))
        for f in LIST_FIELDS:
            v = np.take_along_axis(np.asarray(rec[f"input{seat}_{f}"]), order, axis=axis)
            out[f"input{seat}_{f}"] = np.take(v, np.arange(k), axis=axis)
    return out


def concat_steps(chunks: list, axis: int = -1) -> dict:
    """Concatenate per-chunk step records along their first axis, padding packed lists to the
    longest (`unit` -1, the other fields 0: unused entries)."""
    out = {}
    for k in chunks[0]:
        parts = [np.asarray(c[k]) for c in chunks]
        width = max(p.shape[axis] for p in parts)
        if any(p.shape[axis] != width for p in parts):
            fill = -1 if k.endswith("_unit") else 0
            padded = []
            for p in parts:
                pad = [(0, 0)] * p.ndim
                pad[axis] = (0, width - p.shape[axis])
                padded.append(np.pad(p, pad, constant_values=fill))
            parts = padded
        out[k] = np.concatenate(parts)
    return out


def _params_leaves(params) -> dict:
    from flax import serialization

    import jax

    d = serialization.to_state_dict(jax.device_get(params))
    out = {f"param_{k}": np.asarray(v) for k, v in d.items() if k != "utt"}
    out.update({f"param_utt_{k}": np.asarray(v) for k, v in d["utt"].items()})
    return out


def _params_from_leaves(z) -> "object":
    import jax.numpy as jnp

    from jaxrts.env.state import GameParams
    from jaxrts.env.units import UnitTypeTable

    utt = UnitTypeTable(**{f.name: jnp.asarray(z[f"param_utt_{f.name}"])
                           for f in dataclasses.fields(UnitTypeTable)})
    kw = {f.name: jnp.asarray(z[f"param_{f.name}"]) for f in dataclasses.fields(GameParams)
          if f.name != "utt"}
    return GameParams(utt=utt, **kw)


@dataclasses.dataclass
class Trace:
    """A loaded trace. `frames[field]`: `(T, N)` per slot, `(T, 2)` player resources, `(T,)`
    time; version 2 has `T = n + 1` frames from cycle 0, version 1 `T = n` from cycle 1 and only
    `V1_UNIT_FIELDS`. `inputs`: per seat a dict (`rows` `(n, cells, 7)` or the list fields
    `(n, L)`), None for version 1. `params`: the game's `GameParams` (version 2; for version 1
    the map found by `load_trace`, or None)."""

    version: int
    agent_p0: str
    agent_p1: str
    winner: int
    map_name: str
    frames: dict
    width: int
    height: int
    terrain: np.ndarray  # (height, width) int8, the true board
    inputs: tuple | None = None
    params: object = None
    meta: dict = dataclasses.field(default_factory=dict)

    @property
    def cycles(self) -> int:
        """The game's length in cycles (the last frame's time)."""
        return int(self.frames["time"][-1])

    def input_kind(self, seat: int) -> str | None:
        if self.inputs is None:
            return None
        return "rows" if "rows" in self.inputs[seat] else "list"

    @property
    def result(self) -> str:
        if self.winner < 0:
            return "draw" if self.meta.get("terminated", True) else "draw (cycle limit)"
        return f"{self.agent_p0 if self.winner == 0 else self.agent_p1} (player {self.winner}) won"


def save_trace(path, *, params, frames: dict, inputs: tuple, agent_p0: str, agent_p1: str,
               winner: int, map_name: str, meta: dict | None = None) -> Path:
    """Write a version-2 trace. `frames`: host arrays `{FRAME_FIELDS: (n + 1, ...)}` from cycle
    0; `inputs`: `(seat 0, seat 1)` dicts of `input_record` arrays `(n, ...)`."""
    n = int(frames["time"].shape[0]) - 1
    for seat, rec in enumerate(inputs):
        for k, v in rec.items():
            if v.shape[0] != n:
                raise ValueError(f"input {seat}.{k}: {v.shape[0]} steps for {n + 1} frames")
    h, w = int(params.height), int(params.width)
    out = {"version": np.int32(VERSION), "agent_p0": agent_p0, "agent_p1": agent_p1,
           "winner": np.int32(winner), "map": map_name,
           "terrain": np.asarray(params.terrain)[:h, :w].astype(np.int8),
           "meta": json.dumps(meta or {})}
    # Slots past the last one ever alive never change (no unit ever stood in them): stored
    # once, as their frame-0 values (`tail_*`), not once per cycle.
    ever = np.nonzero(np.asarray(frames["alive"]).any(axis=0))[0]
    used = int(ever[-1]) + 1 if ever.size else 0
    if not all((np.asarray(frames[k])[:, used:] == np.asarray(frames[k])[:1, used:]).all()
               for k in UNIT_FIELDS):
        used = int(np.asarray(frames["alive"]).shape[1])
    for k in FRAME_FIELDS:
        v = np.asarray(frames[k])
        if k in UNIT_FIELDS:
            out[f"tail_{k}"] = v[0, used:]
            v = v[:, :used]
        out[f"frame_{k}"] = v
    for seat, rec in enumerate(inputs):
        out.update({f"input{seat}_{k}": np.asarray(v) for k, v in rec.items()})
    out.update(_params_leaves(params))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **out)
    return path


def _v1_map(path: Path, map_path):
    """The map of a version-1 trace: `map_path`, else the tournament's map of the trace's
    directory name (`<out>/traces/<map stem>/<game>.npz`, the maps listed in
    `<out>/tournament_config.json`), else a map of that stem under `maps/`."""
    from jaxrts.env.maps import MAPS_DIR, load_map

    stem = path.parent.name
    cfg = path.parent.parent.parent / "tournament_config.json"
    utt, cycles = 1, None
    if map_path is None and cfg.exists():
        d = json.loads(cfg.read_text())
        utt = int(d.get("utt_version", 1))
        cycles = d.get("cycles", {}).get(stem)
        for m in d.get("maps", []):
            if Path(m).stem == stem:
                map_path = m
                break
    if map_path is None:
        found = sorted(MAPS_DIR.rglob(f"{stem}.xml"))
        if not found:
            raise FileNotFoundError(f"{path}: a version-1 trace holds no map and none named "
                                    f"{stem!r} was found; pass its map (--map)")
        map_path = found[0]
    return load_map(map_path, utt_version=utt, max_cycles=cycles), stem


def load_trace(path, map_path=None) -> Trace:
    """Open a version-2 or version-1 trace (`map_path`: the map of a version-1 trace, if it
    cannot be found from where the tournament wrote it)."""
    path = Path(path)
    with np.load(path, allow_pickle=False) as z:
        z = {k: z[k] for k in z.files}
    version = int(z["version"]) if "version" in z else 1
    common = dict(agent_p0=str(z["agent_p0"]), agent_p1=str(z["agent_p1"]),
                  winner=int(z["winner"]))
    if version == 1:
        params, stem = _v1_map(path, map_path)
        h, w = int(params.height), int(params.width)
        frames = {k: z[k] for k in V1_UNIT_FIELDS + ("player_resources", "time")}
        return Trace(version=1, map_name=stem, frames=frames, width=w, height=h,
                     terrain=np.asarray(params.terrain)[:h, :w], params=params, **common)
    if version != VERSION:
        raise ValueError(f"{path}: trace version {version} (this reader knows 1 and 2)")
    frames = {k: z[f"frame_{k}"] for k in FRAME_FIELDS}
    for k in UNIT_FIELDS:  # the never-used slots, constant
        tail = z[f"tail_{k}"]
        if tail.size:
            frames[k] = np.concatenate(
                [frames[k], np.broadcast_to(tail, (frames[k].shape[0],) + tail.shape)], axis=1)
    inputs = tuple({k[len(f"input{s}_"):]: v for k, v in z.items()
                    if k.startswith(f"input{s}_")} for s in (0, 1))
    terrain = z["terrain"]
    return Trace(version=2, map_name=str(z["map"]), frames=frames, width=terrain.shape[1],
                 height=terrain.shape[0], terrain=terrain, inputs=inputs,
                 params=_params_from_leaves(z), meta=json.loads(str(z["meta"])), **common)


def _action(rec: dict):
    import jax.numpy as jnp

    from jaxrts.env.state import ActionList, AgentRows

    if "rows" in rec:
        return AgentRows(jnp.asarray(rec["rows"], jnp.int32))
    return ActionList(**{f: jnp.asarray(rec[f], jnp.int32) for f in LIST_FIELDS})


def restep(trace: Trace, fast_compile: bool = False) -> dict:
    """Re-play a version-2 trace through `game.step` from the map's initial state and its
    recorded inputs (one `lax.scan`); returns the frames `{field: (n + 1, ...)}` it gives.
    `fast_compile`: `compile_options.FAST_COMPILE` (the engine is integer-only: same frames)."""
    import jax

    from jaxrts.compile_options import jit
    from jaxrts.env import game

    if trace.inputs is None:
        raise ValueError("a version-1 trace holds no inputs: it cannot be re-stepped")
    params = trace.params

    def run(params, in0, in1):
        def body(state, x):
            state, _ = game.step(params, state, _action(x[0]), _action(x[1]))
            return state, snapshot(state)

        s0 = game.init(params)
        _, frames = jax.lax.scan(body, s0, (in0, in1))
        return snapshot(s0), frames

    first, rest = jax.device_get(jit(run, fast=fast_compile)(params, *trace.inputs))
    return {k: np.concatenate([np.asarray(first[k])[None], np.asarray(rest[k])])
            for k in FRAME_FIELDS}

"""A trace as one self-contained HTML file: canvas board, controls and the game's data inline.

No network: the script and the data are in the page. The data is a *change list* per unit field:
for every slot ever alive and every field of `trace.UNIT_FIELDS`, the frames at which the value
changes and the new values (a dead slot keeps its last values, so it costs nothing until it is
reused), plus the players' resources the same way. Most fields change every few cycles at most,
so a 5,000-cycle game is a few hundred thousand changes; the int32 arrays are gzipped and
base64-encoded in the page, and the browser inflates them with `DecompressionStream`. A frame is
drawn by a binary search per slot and field (no per-frame copy of the board is ever built), so
seeking anywhere costs the same as stepping.

`window.replay` is the page's API (the tests and the benchmarks drive it): `seek(frame)`,
`ready`, `loadMs`, `cellSize`, `frames`, `lastDraw` (the units, hp, resources and pending
actions the last draw drew, and its time in ms) and `hpBar(x, y, hp, maxHp)`, the hp bar's
rectangle (see `docs/REPLAYS.md` for the layout).
"""

from __future__ import annotations

import base64
import gzip
import html
import json
from pathlib import Path

import numpy as np

from jaxrts.env.render import COLORS, TYPE_COLORS, TYPE_LETTERS
from jaxrts.replay.page import TEMPLATE
from jaxrts.replay.trace import UNIT_FIELDS, Trace

__all__ = ["encode", "render_html", "write_html", "cell_size_for"]

HP_FULL = COLORS["hp"]
HP_LOST = COLORS["hp_lost"]


def cell_size_for(width: int, height: int) -> int:
    """The board's cell size in px: about 640 px for the longer side, 10 to 48 px a cell."""
    return int(max(10, min(48, 640 // max(width, height))))


def _changes(a: np.ndarray):
    """`(starts, frames, values)` of a `(T, S)` array: per column the frames where the value
    differs from the previous frame (frame 0 always) and the values there."""
    T, S = a.shape
    diff = np.ones((T, S), bool)
    diff[1:] = a[1:] != a[:-1]
    cols, rows = np.nonzero(diff.T)  # column-major: each slot's changes in frame order
    starts = np.zeros(S + 1, np.int64)
    np.add.at(starts, cols + 1, 1)
    return np.cumsum(starts).astype(np.int32), rows.astype(np.int32), a.T[diff.T].astype(np.int32)


def _hold_dead(frames: dict, slots: int) -> dict:
    """Each field with a dead slot's values held at their last living values (the viewer
    draws no dead slot; holding them makes its change list shorter)."""
    alive = frames["alive"][:, :slots]
    T = alive.shape[0]
    # Index of the last frame <= t at which the slot was alive (or t itself if never yet).
    idx = np.where(alive, np.arange(T)[:, None], 0)
    idx = np.maximum.accumulate(idx, axis=0)
    out = {}
    for k in UNIT_FIELDS:
        if k not in frames:
            continue
        v = frames[k][:, :slots]
        out[k] = v if k == "alive" else np.take_along_axis(v, idx, axis=0)
    return out


def encode(trace: Trace) -> tuple[dict, bytes]:
    """The page's data: a JSON header and one binary blob of int32 arrays (see the module
    doc); the header names each array's offset and length in the blob."""
    frames = trace.frames
    ever = np.nonzero(frames["alive"].any(axis=0))[0]
    slots = int(ever[-1]) + 1 if ever.size else 0
    units = _hold_dead(frames, slots)
    parts, index = [], {}
    at = 0

    def put(name, arr):
        nonlocal at
        arr = np.ascontiguousarray(arr, "<i4")
        parts.append(arr.tobytes())
        index[name] = [at, int(arr.size)]
        at += arr.size

    for k, v in units.items():
        s, f, val = _changes(v.astype(np.int32))
        put(f"{k}.starts", s)
        put(f"{k}.frames", f)
        put(f"{k}.values", val)
    s, f, val = _changes(frames["player_resources"].astype(np.int32))
    put("res.starts", s)
    put("res.frames", f)
    put("res.values", val)
    put("time", frames["time"].astype(np.int32))
    params = trace.params
    max_hp = ([int(v) for v in np.asarray(params.utt.hp)] if params is not None
              else [1] * len(TYPE_LETTERS))
    header = {
        "version": trace.version, "agents": [trace.agent_p0, trace.agent_p1],
        "winner": trace.winner, "result": trace.result, "map": trace.map_name,
        "width": trace.width, "height": trace.height,
        "terrain": np.asarray(trace.terrain).astype(int).ravel().tolist(),
        "frames": int(frames["time"].shape[0]), "slots": slots,
        "fields": [k for k in UNIT_FIELDS if k in units], "index": index,
        "maxHp": max_hp, "cellSize": cell_size_for(trace.width, trace.height),
        "maxCycles": int(params.max_cycles) if params is not None else None,
        "pending": "action_type" in units,
        "colors": {k: "rgb(%d,%d,%d)" % v for k, v in COLORS.items()},
        "typeColors": ["rgb(%d,%d,%d)" % TYPE_COLORS[t] for t in sorted(TYPE_COLORS)],
        "typeLetters": [TYPE_LETTERS[t] for t in sorted(TYPE_LETTERS)],
        "mobile": ([bool(v) for v in np.asarray(params.utt.can_move)] if params is not None
                   else [False, False, False, True, True, True, True]),
    }
    return header, b"".join(parts)


def render_html(trace: Trace, title: str | None = None) -> str:
    """The page of a trace (a string of HTML with everything inline)."""
    header, blob = encode(trace)
    data = base64.b64encode(gzip.compress(blob, compresslevel=9, mtime=0)).decode("ascii")
    title = title or f"{trace.agent_p0} vs {trace.agent_p1} on {trace.map_name}"
    page = TEMPLATE
    # JSON inside <script>: "</" must not appear (it could close the element).
    meta = json.dumps(header, separators=(",", ":")).replace("</", "<\\/")
    return (page.replace("__TITLE__", html.escape(title))
            .replace("__META__", meta).replace("__DATA__", data))


def write_html(trace: Trace, path, title: str | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_html(trace, title), encoding="utf-8")
    return path

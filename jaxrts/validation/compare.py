"""Comparing a JAX `GameState` with the Java oracle's state.

`canonical_from_jax(state, params)` builds, from a jaxrts `GameState`, exactly the structure that
`JavaGame.canonical()` builds from Java:

    {"time": int, "resources": [r0, r1], "gameover": bool, "winner": int,
     "units": [{"type", "owner", "x", "y", "hp", "resources", "action"}, ...],   # unit-list order
     "assignment_order": [list positions of the busy units, in assignment insertion order]}

`action` is None for an idle unit, else `{"type", "param", "produce_type", "target_x", "target_y",
"start", "duration"}` with one convention on both sides: `param` is NONE's duration and the direction
of MOVE/HARVEST/RETURN/PRODUCE (-1 for ATTACK), `produce_type` is -1 unless PRODUCE, the targets are
-1 unless ATTACK, `start` is the issue cycle and `duration` the ETA.

Unit-list order on the JAX side is ascending `creation_key` among alive slots, and insertion order
is ascending `action_seq` among busy alive slots; only the orders are compared, never the raw keys.
`gameover`/`winner` are computed from the units with the rule of `PhysicalGameState.gameover()`.
"""

from __future__ import annotations

import numpy as np

from jaxrts.env.units import TYPE_NAMES

NONE, MOVE, HARVEST, RETURN, PRODUCE, ATTACK = range(6)
ACTION_NAMES = ("NONE", "MOVE", "HARVEST", "RETURN", "PRODUCE", "ATTACK")
_DIRECTIONAL = (MOVE, HARVEST, RETURN, PRODUCE)
_UNIT_FIELDS = ("type", "owner", "x", "y", "hp", "resources")
_ACTION_FIELDS = ("type", "param", "produce_type", "target_x", "target_y", "start", "duration")

__all__ = ["assert_same_game", "canonical_from_jax", "first_difference", "gameover_winner"]


def gameover_winner(units) -> tuple[bool, int]:
    """`PhysicalGameState.gameover()` and `winner()` from canonical units: over when no player
    or exactly one player has units (resources do not count); winner the survivor, else -1."""
    has = [False, False]
    for u in units:
        if u["owner"] in (0, 1):
            has[u["owner"]] = True
    n = sum(has)
    over = n <= 1
    return over, (has.index(True) if n == 1 else -1)


def canonical_from_jax(state, params=None) -> dict:
    """The canonical snapshot (module docstring) of a single (un-batched) jaxrts `GameState`.
    `params` is accepted for symmetry and is not needed."""
    f = {k: np.asarray(getattr(state, k)) for k in (
        "alive", "unit_type", "owner", "x", "y", "hp", "resources", "creation_key", "busy",
        "action_type", "action_dir", "action_produce_type", "action_target_x", "action_target_y",
        "action_start", "action_duration", "action_seq")}
    if f["alive"].ndim != 1:
        raise ValueError(f"canonical_from_jax: expected one game, got alive of shape "
                         f"{f['alive'].shape} (index the batch first)")
    slots = np.nonzero(f["alive"])[0]
    slots = slots[np.argsort(f["creation_key"][slots], kind="stable")]
    pos_of = {int(s): i for i, s in enumerate(slots)}
    units = []
    for s in slots:
        u = {"type": int(f["unit_type"][s]), "owner": int(f["owner"][s]), "x": int(f["x"][s]),
             "y": int(f["y"][s]), "hp": int(f["hp"][s]), "resources": int(f["resources"][s]),
             "action": None}
        if f["busy"][s]:
            t = int(f["action_type"][s])
            dur = int(f["action_duration"][s])
            u["action"] = {
                "type": t,
                "param": dur if t == NONE else (int(f["action_dir"][s]) if t in _DIRECTIONAL
                                                else -1),
                "produce_type": int(f["action_produce_type"][s]) if t == PRODUCE else -1,
                "target_x": int(f["action_target_x"][s]) if t == ATTACK else -1,
                "target_y": int(f["action_target_y"][s]) if t == ATTACK else -1,
                "start": int(f["action_start"][s]),
                "duration": dur,
            }
        units.append(u)
    busy = [int(s) for s in slots if f["busy"][s]]
    busy.sort(key=lambda s: int(f["action_seq"][s]))
    over, winner = gameover_winner(units)
    return {"time": int(np.asarray(state.time)),
            "resources": [int(v) for v in np.asarray(state.player_resources)],
            "gameover": over, "winner": winner, "units": units,
            "assignment_order": [pos_of[s] for s in busy]}


def _describe(i: int, u: dict) -> str:
    t = u["type"]
    name = TYPE_NAMES[t] if 0 <= t < len(TYPE_NAMES) else f"type{t}"
    owner = "neutral" if u["owner"] < 0 else f"p{u['owner']}"
    return f"unit #{i} ({name} {owner} at ({u['x']},{u['y']}))"


def _describe_action(a) -> str:
    if a is None:
        return "idle"
    t = a["type"]
    name = ACTION_NAMES[t] if 0 <= t < len(ACTION_NAMES) else f"type{t}"
    if t == NONE:
        body = f"duration {a['duration']}"
    elif t == ATTACK:
        body = f"target ({a['target_x']},{a['target_y']}), duration {a['duration']}"
    elif t == PRODUCE:
        pt = a["produce_type"]
        pname = TYPE_NAMES[pt] if 0 <= pt < len(TYPE_NAMES) else str(pt)
        body = f"{pname} dir {a['param']}, duration {a['duration']}"
    else:
        body = f"dir {a['param']}, duration {a['duration']}"
    return f"{name}({body}, issued at {a['start']})"


def first_difference(java: dict, jax: dict) -> str | None:
    """The first difference between two canonical snapshots as a human message, or None.

    Checked in this order: time, player resources, unit count, each unit's fields and pending
    action (in list order), assignment insertion order, game over, winner."""
    if java["time"] != jax["time"]:
        return f"time: java={java['time']} jax={jax['time']}"
    for p in range(2):
        if java["resources"][p] != jax["resources"][p]:
            return (f"player {p} resources: java={java['resources'][p]} "
                    f"jax={jax['resources'][p]}")
    ju, xu = java["units"], jax["units"]
    for i in range(min(len(ju), len(xu))):
        a, b = ju[i], xu[i]
        for k in _UNIT_FIELDS:
            if a[k] != b[k]:
                msg = f"{_describe(i, a)}: {k} java={a[k]} jax={b[k]}"
                if k == "type":
                    msg += f" ({_name(a[k])} vs {_name(b[k])})"
                return msg
        aa, ba = a["action"], b["action"]
        if (aa is None) != (ba is None):
            return (f"{_describe(i, a)}: action java={_describe_action(aa)} "
                    f"jax={_describe_action(ba)}")
        if aa is not None:
            for k in _ACTION_FIELDS:
                if aa[k] != ba[k]:
                    return (f"{_describe(i, a)}: action {k} java={aa[k]} jax={ba[k]} "
                            f"(java {_describe_action(aa)}, jax {_describe_action(ba)})")
    if len(ju) != len(xu):
        longer, side = (ju, "java") if len(ju) > len(xu) else (xu, "jax")
        extra = ", ".join(_describe(i, longer[i]) for i in range(min(len(ju), len(xu)),
                                                                 len(longer)))
        return f"unit count: java={len(ju)} jax={len(xu)}; only in {side}: {extra}"
    if list(java["assignment_order"]) != list(jax["assignment_order"]):
        jo, xo = list(java["assignment_order"]), list(jax["assignment_order"])
        k = next((j for j in range(min(len(jo), len(xo))) if jo[j] != xo[j]), min(len(jo), len(xo)))
        return (f"assignment insertion order (unit list positions): java={jo} jax={xo}; first "
                f"differs at rank {k}")
    if bool(java["gameover"]) != bool(jax["gameover"]):
        return f"gameover: java={java['gameover']} jax={jax['gameover']}"
    if java["winner"] != jax["winner"]:
        return f"winner: java={java['winner']} jax={jax['winner']}"
    return None


def _name(t: int) -> str:
    return TYPE_NAMES[t] if 0 <= t < len(TYPE_NAMES) else f"type{t}"


def assert_same_game(java_game, jax_state, params=None, cycle: int | None = None) -> None:
    """Raise `AssertionError("cycle N: <first difference>")` unless the Java game and the JAX
    state have the same canonical snapshot. `cycle` defaults to the Java game's time."""
    java = java_game.canonical()
    jax = canonical_from_jax(jax_state, params)
    diff = first_difference(java, jax)
    if diff is not None:
        n = java["time"] if cycle is None else cycle
        raise AssertionError(f"cycle {n}: {diff}")

"""Host-side rendering of a `GameState`: a text grid, an RGB image, PNG files and GIF animations.

Everything here is plain numpy / Pillow on the host (never jitted). Every function accepts a state
and params whose leaves are JAX or numpy arrays, and draws only the true `width x height` board,
never the padding of a padded map.

Text cells are three characters wide, separated by a space (`render_text`):

    ###  wall                    .   empty cell
    $25  Resource with 25 left   $++ a Resource with 100 or more left
    B K W L H R  (middle char) Base, barracKs, Worker, Light, Heavy, Ranged of player 0 (upper
                 case); b k w l h r the same for player 1 (lower case); ? unknown type or owner
    1st char  *  the unit carries resources
    3rd char  the pending action: ^ > v < move (direction), h harvest, r return, p produce,
              x attack, z wait (a busy NONE); blank when idle
    e.g. `*W>` a player-0 worker carrying resources, moving right; ` l ` an idle player-1 light

The image (`render_rgb`) follows MicroRTS's panel: a dark board with grid lines, grey walls, green
resources, buildings as squares and mobile units as circles filled with the colour of their type and
outlined in the owner's colour (player 0 blue, player 1 red), an hp bar at the top of each unit's
cell, a small green square on units carrying resources, and a line for busy units (to the move
target cell, to the attack target, or to the edge toward the harvest/return/produce cell; a produce
also outlines the product's shape in the target cell).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from typing import Any

import jax
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from jaxrts.env.state import (ACTION_NAMES, ATTACK, DIR_DX, DIR_DY, HARVEST, MOVE, NONE, PRODUCE,
                              RETURN, GameParams, GameState)
from jaxrts.env.units import (BARRACKS, BASE, HEAVY, LIGHT, NUM_TYPES, RANGED, RESOURCE, TYPE_NAMES,
                              WORKER)

__all__ = [
    "TYPE_LETTERS", "render_text", "render_rgb", "save_png", "save_gif", "frames", "COLORS",
]

# ------------------------------------------------------------------------------------------------
# Text

TYPE_LETTERS = {RESOURCE: "$", BASE: "B", BARRACKS: "K", WORKER: "W", LIGHT: "L", HEAVY: "H",
                RANGED: "R"}
DIR_NAMES = ("up", "right", "down", "left")
_MOVE_ARROWS = "^>v<"
_ACTION_CHARS = {HARVEST: "h", RETURN: "r", PRODUCE: "p", ATTACK: "x", NONE: "z"}
WALL_CELL, EMPTY_CELL = "###", " . "

LEGEND = (
    "legend: ### wall  ' . ' empty  $n Resource with n left ($++: 100 or more)\n"
    "        B K W L H R = Base barracKs Worker Light Heavy Ranged; upper case P0, lower case P1\n"
    "        1st char * = carrying resources; 3rd char = pending action: ^>v< move, h harvest,\n"
    "        r return, p produce, x attack, z wait"
)


def _host(tree: Any) -> Any:
    """The pytree with every leaf as a numpy array (one device-to-host transfer)."""
    return jax.tree_util.tree_map(np.asarray, jax.device_get(tree))


def _check_single(state: GameState, params: GameParams) -> None:
    if np.ndim(state.time) != 0:
        raise ValueError(
            f"render: expected one GameState, got one with leading axes {np.shape(state.time)}; "
            f"index it (jax.tree_util.tree_map(lambda a: a[i], state)) or use save_gif/frames")
    if np.ndim(params.width) != 0:
        raise ValueError(
            f"render: expected one GameParams, got a batch with leading axes "
            f"{np.shape(params.width)}; index it first")


def _board(params: GameParams) -> tuple[int, int]:
    """The true (height, width), checked against the padded terrain."""
    h, w = int(params.height), int(params.width)
    hp, wp = params.terrain.shape[-2:]
    if not (0 < h <= hp and 0 < w <= wp):
        raise ValueError(f"render: true size {h}x{w} does not fit the padded terrain {hp}x{wp}")
    return h, w


def _visible_units(state: GameState, h: int, w: int) -> np.ndarray:
    """Slots of alive units on the true board, in slot order."""
    alive = state.alive.astype(bool)
    x, y = state.x.astype(np.int64), state.y.astype(np.int64)
    on_board = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    return np.nonzero(alive & on_board)[0]


def _unit_cell(state: GameState, i: int) -> str:
    t, o = int(state.unit_type[i]), int(state.owner[i])
    if t == RESOURCE:
        amount = int(state.resources[i])
        return f"${amount:<2d}" if 0 <= amount < 100 else "$++"
    letter = TYPE_LETTERS.get(t, "?")
    if o == 1:
        letter = letter.lower()
    elif o != 0:
        letter = "?"
    carry = "*" if int(state.resources[i]) > 0 else " "
    act = " "
    if bool(state.busy[i]):
        a = int(state.action_type[i])
        if a == MOVE:
            d = int(state.action_dir[i])
            act = _MOVE_ARROWS[d] if 0 <= d < 4 else "m"
        else:
            act = _ACTION_CHARS.get(a, "?")
    return carry + letter + act


def _counts_line(state: GameState, slots: np.ndarray) -> str:
    parts = []
    for label, owner_ok in (("P0", lambda o: o == 0), ("P1", lambda o: o == 1),
                            ("neutral", lambda o: o not in (0, 1))):
        counts = np.zeros(NUM_TYPES + 1, np.int64)
        left = 0
        for i in slots:
            if owner_ok(int(state.owner[i])):
                t = int(state.unit_type[i])
                counts[t if 0 <= t < NUM_TYPES else NUM_TYPES] += 1
                if t == RESOURCE:
                    left += int(state.resources[i])
        items = [f"{counts[t]} {TYPE_NAMES[t]}" for t in range(NUM_TYPES) if counts[t]]
        if counts[NUM_TYPES]:
            items.append(f"{counts[NUM_TYPES]} unknown")
        if label == "neutral":
            if not items:
                continue
            if counts[RESOURCE]:
                items[0] += f" ({left} left)"
        parts.append(f"{label}: " + (", ".join(items) if items else "no units"))
    return " | ".join(parts)


def _unit_line(state: GameState, params: GameParams, i: int) -> str:
    t, o = int(state.unit_type[i]), int(state.owner[i])
    name = TYPE_NAMES[t] if 0 <= t < NUM_TYPES else f"type{t}"
    who = f"P{o}" if o in (0, 1) else "--"
    max_hp = int(params.utt.hp[t]) if 0 <= t < NUM_TYPES else 0
    s = (f"  slot {i:>3} {who} {name:<8} ({int(state.x[i])},{int(state.y[i])}) "
         f"hp {int(state.hp[i])}/{max_hp}")
    r = int(state.resources[i])
    if t == RESOURCE:
        s += f" amount {r}"
    elif r:
        s += f" carrying {r}"
    if bool(state.busy[i]):
        a = int(state.action_type[i])
        aname = ACTION_NAMES[a] if 0 <= a < len(ACTION_NAMES) else f"action{a}"
        d = int(state.action_dir[i])
        dname = DIR_NAMES[d] if 0 <= d < 4 else f"dir{d}"
        if a == ATTACK:
            detail = f" ({int(state.action_target_x[i])},{int(state.action_target_y[i])})"
        elif a == PRODUCE:
            pt = int(state.action_produce_type[i])
            detail = f" {TYPE_NAMES[pt] if 0 <= pt < NUM_TYPES else pt} {dname}"
        elif a in (MOVE, HARVEST, RETURN):
            detail = f" {dname}"
        else:
            detail = ""
        done = int(state.action_start[i]) + int(state.action_duration[i])
        s += f"  busy {aname}{detail} until t={done}"
    return s


def render_text(state: GameState, params: GameParams, *, legend: bool = True,
                unit_list: bool = False) -> str:
    """The board as text: a header (time, both players' resources, unit counts), the grid with x
    labels on top and y labels on the left (three characters a cell and a space between cells,
    see the module docstring),
    then optionally the legend and one line per unit (in Java's unit-list order)."""
    state, params = _host(state), _host(params)
    _check_single(state, params)
    h, w = _board(params)
    res = state.player_resources
    lines = [f"time {int(state.time)}   P0 resources {int(res[0])}   P1 resources {int(res[1])}",
             _counts_line(state, _visible_units(state, h, w))]

    terrain = params.terrain[:h, :w]
    grid = [[WALL_CELL if terrain[yy, xx] else EMPTY_CELL for xx in range(w)] for yy in range(h)]
    taken = np.zeros((h, w), bool)
    for i in _visible_units(state, h, w):
        xx, yy = int(state.x[i]), int(state.y[i])
        if not taken[yy, xx]:  # a legal state has one unit a cell; the lowest slot wins otherwise
            grid[yy][xx] = _unit_cell(state, i)
            taken[yy, xx] = True
    lines.append("    " + " ".join(f"{xx:^3d}"[:3] for xx in range(w)).rstrip())
    for yy in range(h):
        lines.append(f"{yy:>3d} " + " ".join(grid[yy]))
    if legend:
        lines.append(LEGEND)
    if unit_list:
        slots = _visible_units(state, h, w)
        order = slots[np.argsort(state.creation_key[slots], kind="stable")]
        lines.append("units:")
        lines.extend(_unit_line(state, params, int(i)) for i in order)
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# Image

COLORS = {
    "background": (20, 20, 20),
    "grid": (50, 50, 50),
    "wall": (110, 110, 110),
    "resource": (0, 180, 0),
    "player0": (40, 110, 255),
    "player1": (255, 50, 50),
    "neutral": (200, 200, 200),
    "hp": (0, 230, 0),
    "hp_lost": (150, 0, 0),
    "move": (235, 235, 235),
    "attack": (255, 200, 0),
    "harvest": (130, 255, 130),
    "return": (130, 255, 130),
    "produce": (200, 160, 255),
    "text": (255, 255, 255),
    "bar": (90, 90, 90),
}
TYPE_COLORS = {
    RESOURCE: COLORS["resource"],
    BASE: (255, 255, 255),
    BARRACKS: (200, 200, 200),
    WORKER: (160, 160, 160),
    LIGHT: (255, 140, 0),
    HEAVY: (255, 235, 0),
    RANGED: (0, 220, 220),
}
_ACTION_COLORS = {MOVE: "move", ATTACK: "attack", HARVEST: "harvest", RETURN: "return",
                  PRODUCE: "produce"}


@functools.lru_cache(maxsize=32)
def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=max(6, size))
    except (TypeError, ValueError, OSError, ImportError):  # no FreeType: the bitmap font
        return ImageFont.load_default()


def _text_centered(draw: ImageDraw.ImageDraw, cx: float, cy: float, s: str, font, fill) -> None:
    l, t, r, b = draw.textbbox((0, 0), s, font=font)
    draw.text((cx - (l + r) / 2, cy - (t + b) / 2), s, font=font, fill=fill)


def _owner_color(o: int) -> tuple[int, int, int]:
    return COLORS["player0"] if o == 0 else COLORS["player1"] if o == 1 else COLORS["neutral"]


def _is_mobile(params: GameParams, t: int) -> bool:
    return 0 <= t < NUM_TYPES and bool(params.utt.can_move[t]) and t != RESOURCE


def _shape_box(x: int, y: int, cs: int, t: int) -> tuple[int, int, int, int]:
    pad = max(2, cs // 8)
    if t == WORKER:
        pad = max(pad, cs // 4 - 1)
    return (x * cs + pad, y * cs + pad, x * cs + cs - 1 - pad, y * cs + cs - 1 - pad)


def _draw_info_bar(draw: ImageDraw.ImageDraw, state: GameState, params: GameParams, top: int,
                   width: int, height: int) -> None:
    font = _font(int(height * 0.7))
    x = 2.0
    res = state.player_resources
    for s, color in ((f"t {int(state.time)} ", COLORS["text"]),
                     (f"P0 {int(res[0])} ", COLORS["player0"]),
                     (f"P1 {int(res[1])}", COLORS["player1"])):
        l, t, r, b = draw.textbbox((0, 0), s, font=font)
        draw.text((x, top + (height - 2 - (t + b)) / 2), s, font=font, fill=color)
        x += draw.textlength(s, font=font)
    max_cycles = max(1, int(params.max_cycles))
    frac = min(1.0, max(0.0, int(state.time) / max_cycles))
    bar_w = int(round(frac * width))
    if bar_w:
        draw.rectangle((0, top + height - 2, bar_w - 1, top + height - 1), fill=COLORS["bar"])


def render_rgb(state: GameState, params: GameParams, cell_size: int = 16, *,
               info_bar: bool = False) -> np.ndarray:
    """The board as an `(H*cell_size, W*cell_size, 3)` uint8 image of the true `H x W` board.

    With `info_bar=True` a strip of `max(12, cell_size)` rows is appended below the board with the
    time and both players' resources and a progress bar of `time / max_cycles`."""
    state, params = _host(state), _host(params)
    _check_single(state, params)
    h, w = _board(params)
    cs = int(cell_size)
    if cs < 4:
        raise ValueError(f"render_rgb: cell_size must be at least 4, got {cell_size}")
    bar_h = max(12, cs) if info_bar else 0

    img = np.empty((h * cs + bar_h, w * cs, 3), np.uint8)
    img[:] = COLORS["background"]
    board = img[: h * cs]
    if cs >= 8:  # grid lines on the top and left edge of every cell
        board[::cs, :] = COLORS["grid"]
        board[:, ::cs] = COLORS["grid"]
    walls = params.terrain[:h, :w] != 0
    board[np.repeat(np.repeat(walls, cs, 0), cs, 1)] = COLORS["wall"]
    if info_bar:
        img[h * cs:] = (0, 0, 0)

    pil = Image.fromarray(img)
    draw = ImageDraw.Draw(pil)
    ow = max(1, cs // 8)  # outline width
    slots = _visible_units(state, h, w)

    # Busy units' lines first: the unit shapes are drawn over them.
    lw = max(1, cs // 8)
    for i in slots:
        if not bool(state.busy[i]):
            continue
        a = int(state.action_type[i])
        if a not in _ACTION_COLORS:
            continue
        x, y = int(state.x[i]), int(state.y[i])
        cx, cy = x * cs + cs // 2, y * cs + cs // 2
        color = COLORS[_ACTION_COLORS[a]]
        if a == ATTACK:
            tx, ty = int(state.action_target_x[i]), int(state.action_target_y[i])
            draw.line((cx, cy, tx * cs + cs // 2, ty * cs + cs // 2), fill=color, width=lw)
            continue
        d = int(state.action_dir[i])
        if not 0 <= d < 4:
            continue
        dx, dy = DIR_DX[d], DIR_DY[d]
        draw.line((cx, cy, cx + dx * cs, cy + dy * cs), fill=color, width=lw)
        if a == PRODUCE:
            pt = int(state.action_produce_type[i])
            tx, ty = x + dx, y + dy
            if 0 <= tx < w and 0 <= ty < h and 0 <= pt < NUM_TYPES:
                ghost = _shape_box(tx, ty, cs, pt)
                col = TYPE_COLORS.get(pt, color)
                if _is_mobile(params, pt):
                    draw.ellipse(ghost, outline=col, width=1)
                else:
                    draw.rectangle(ghost, outline=col, width=1)

    for i in slots:
        t, o = int(state.unit_type[i]), int(state.owner[i])
        x, y = int(state.x[i]), int(state.y[i])
        box = _shape_box(x, y, cs, t)
        if t == RESOURCE:
            draw.rectangle(box, fill=COLORS["resource"])
            if cs >= 24:
                _text_centered(draw, x * cs + cs / 2, y * cs + cs / 2, str(int(state.resources[i])),
                               _font(int(cs * 0.4)), (0, 0, 0))
            continue
        fill = TYPE_COLORS.get(t, (255, 0, 255))
        outline = _owner_color(o)
        if _is_mobile(params, t):
            draw.ellipse(box, fill=fill, outline=outline, width=ow)
        else:
            draw.rectangle(box, fill=fill, outline=outline, width=ow)
        # hp bar in the top margin of the cell
        max_hp = int(params.utt.hp[t]) if 0 <= t < NUM_TYPES else 1
        pad = max(2, cs // 8)
        x0, x1 = x * cs + 1, x * cs + cs - 2
        y0, y1 = y * cs + 1, y * cs + pad - 1
        draw.rectangle((x0, y0, x1, y1), fill=COLORS["hp_lost"])
        frac = min(1.0, max(0.0, int(state.hp[i]) / max(1, max_hp)))
        filled = int(round(frac * (x1 - x0 + 1)))
        if filled:
            draw.rectangle((x0, y0, x0 + filled - 1, y1), fill=COLORS["hp"])
        if int(state.resources[i]) > 0:  # carrying
            m = max(2, cs // 4)
            cx, cy = x * cs + cs // 2, y * cs + cs // 2
            draw.rectangle((cx - m // 2, cy - m // 2, cx - m // 2 + m - 1, cy - m // 2 + m - 1),
                           fill=COLORS["resource"])

    if info_bar:
        _draw_info_bar(draw, state, params, h * cs, w * cs, bar_h)
    return np.asarray(pil, dtype=np.uint8).copy()


# ------------------------------------------------------------------------------------------------
# Files


def frames(states: GameState | Sequence[GameState]) -> list[GameState]:
    """A list of single host-side states from a list of states or one state with leading time
    axis (a `lax.scan` trajectory)."""
    if isinstance(states, GameState):
        states = _host(states)
        nd = np.ndim(states.time)
        if nd == 0:
            return [states]
        if nd != 1:
            raise ValueError(
                f"frames: expected a state with one leading time axis, got axes "
                f"{np.shape(states.time)}; select one game of the batch first")
        return [jax.tree_util.tree_map(lambda a, k=k: a[k], states)
                for k in range(states.time.shape[0])]
    return [_host(s) for s in states]


def save_png(state: GameState, params: GameParams, path: str | os.PathLike, cell_size: int = 16,
             *, info_bar: bool = False) -> None:
    """Writes `render_rgb(state, params, cell_size)` as a PNG file."""
    Image.fromarray(render_rgb(state, params, cell_size, info_bar=info_bar)).save(
        os.fspath(path), format="PNG")


def save_gif(states: GameState | Sequence[GameState], params: GameParams,
             path: str | os.PathLike, cell_size: int = 16, fps: float = 10, *,
             info_bar: bool = True) -> int:
    """Writes an animated GIF, one frame a state, and returns the number of frames written.

    `states` is a list of `GameState` or one `GameState` with a leading time axis (as stacked by
    `jax.lax.scan`). `params` is one `GameParams`, or a batch with the same leading axis (one per
    frame). The info bar (on by default here) shows the time, which also keeps successive states
    distinct: Pillow merges a frame identical to the previous one into it (summing durations), so
    with `info_bar=False` (or a repeated state) a frame that draws exactly like its predecessor adds
    no frame of its own. The returned count is read back from the written file."""
    seq = frames(states)
    if not seq:
        raise ValueError("save_gif: no states")
    params = _host(params)
    if np.ndim(params.width) == 0:
        per_frame = [params] * len(seq)
    elif np.shape(params.width) == (len(seq),):
        per_frame = [jax.tree_util.tree_map(lambda a, k=k: a[k], params) for k in range(len(seq))]
    else:
        raise ValueError(f"save_gif: params with leading axes {np.shape(params.width)} do not "
                         f"match {len(seq)} states")
    images = [Image.fromarray(render_rgb(s, p, cell_size, info_bar=info_bar))
              for s, p in zip(seq, per_frame)]
    duration = max(20, int(round(1000.0 / float(fps))))
    images[0].save(os.fspath(path), format="GIF", save_all=True, append_images=images[1:],
                   duration=duration, loop=0, disposal=1)
    with Image.open(os.fspath(path)) as gif:
        return int(getattr(gif, "n_frames", 1))

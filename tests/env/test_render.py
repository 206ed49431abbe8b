"""Tests of the host-side renderer (`jaxrts.env.render`) on small hand-built states."""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

from jaxrts.env import render
from jaxrts.env.state import ATTACK, HARVEST, MOVE, NONE, PRODUCE, GameParams, GameState
from jaxrts.env.units import (BARRACKS, BASE, HEAVY, LIGHT, RANGED, RESOURCE, WORKER,
                              unit_type_table)

UTT_HP = np.asarray(unit_type_table(1).hp)
RIGHT, DOWN, LEFT, UP = 1, 2, 3, 0


# ------------------------------------------------------------------------------------------------
# Hand-built states


def make_params(h, w, hp=None, wp=None, walls=(), max_cycles=100) -> GameParams:
    """A map of true size h x w, padded to hp x wp (padding is terrain 1), walls as (x, y)."""
    hp, wp = hp or h, wp or w
    terrain = np.ones((hp, wp), np.int8)
    terrain[:h, :w] = 0
    for x, y in walls:
        terrain[y, x] = 1
    n = hp * wp
    z8, z16 = np.zeros(n, np.int8), np.zeros(n, np.int16)
    return GameParams(
        width=np.int32(w), height=np.int32(h), terrain=terrain, utt=unit_type_table(1),
        init_alive=np.zeros(n, bool), init_type=z8, init_owner=z8 - 1, init_x=z16, init_y=z16,
        init_hp=z16, init_resources=np.zeros(n, np.int32),
        init_player_resources=np.zeros(2, np.int32), max_cycles=np.int32(max_cycles))


def make_state(params: GameParams, units, time=0, player_resources=(0, 0), slots=None) -> GameState:
    """units: dicts with type, owner, x, y and optional hp (default max), resources, action
    (type), dir, target (x, y), produce. Units go in `slots` (default: from the last slot down, so
    slot order differs from list order)."""
    hp_, wp_ = params.terrain.shape
    n = hp_ * wp_
    slots = list(slots) if slots is not None else [n - 1 - k for k in range(len(units))]
    f = dict(
        alive=np.zeros(n, bool), unit_type=np.zeros(n, np.int8), owner=np.full(n, -1, np.int8),
        x=np.zeros(n, np.int16), y=np.zeros(n, np.int16), hp=np.zeros(n, np.int16),
        resources=np.zeros(n, np.int32), creation_key=np.zeros(n, np.int32),
        busy=np.zeros(n, bool), action_type=np.zeros(n, np.int8), action_dir=np.zeros(n, np.int8),
        action_produce_type=np.zeros(n, np.int8), action_target_x=np.zeros(n, np.int16),
        action_target_y=np.zeros(n, np.int16), action_start=np.zeros(n, np.int32),
        action_duration=np.zeros(n, np.int32), action_seq=np.zeros(n, np.int32))
    occ = np.full((hp_, wp_), -1, np.int16)
    for k, (s, u) in enumerate(zip(slots, units)):
        f["alive"][s] = True
        f["unit_type"][s] = u["type"]
        f["owner"][s] = u.get("owner", -1)
        f["x"][s], f["y"][s] = u["x"], u["y"]
        f["hp"][s] = u.get("hp", UTT_HP[u["type"]])
        f["resources"][s] = u.get("resources", 0)
        f["creation_key"][s] = k
        if "action" in u:
            f["busy"][s] = True
            f["action_type"][s] = u["action"]
            f["action_dir"][s] = u.get("dir", 0)
            f["action_produce_type"][s] = u.get("produce", 0)
            tx, ty = u.get("target", (0, 0))
            f["action_target_x"][s], f["action_target_y"][s] = tx, ty
            f["action_start"][s] = time
            f["action_duration"][s] = 10
            f["action_seq"][s] = k
        occ[u["y"], u["x"]] = s
    return GameState(time=np.int32(time), player_resources=np.asarray(player_resources, np.int32),
                     next_creation_key=np.int32(len(units)), next_seq=np.int32(len(units)),
                     occupancy=occ, **f)


def with_arrays(tree, fn):
    return jax.tree_util.tree_map(fn, tree)


WALLS = ((3, 3), (4, 3), (7, 0))
UNITS = [
    dict(type=RESOURCE, x=0, y=0, resources=25),
    dict(type=RESOURCE, x=0, y=7, resources=120),
    dict(type=BASE, owner=0, x=1, y=1, action=PRODUCE, dir=DOWN, produce=WORKER),
    dict(type=WORKER, owner=0, x=2, y=1, resources=1, action=MOVE, dir=RIGHT),
    dict(type=WORKER, owner=0, x=1, y=0, action=HARVEST, dir=LEFT),
    dict(type=HEAVY, owner=0, x=3, y=5),
    dict(type=BASE, owner=1, x=6, y=6, hp=5),
    dict(type=BARRACKS, owner=1, x=6, y=1),
    dict(type=LIGHT, owner=1, x=5, y=5, action=ATTACK, target=(3, 5)),
    dict(type=RANGED, owner=1, x=6, y=4, action=NONE),
    dict(type=WORKER, owner=1, x=7, y=7),
]
P0_CELLS = {(1, 1), (2, 1), (1, 0), (3, 5)}
P1_CELLS = {(6, 6), (6, 1), (5, 5), (6, 4), (7, 7)}


@pytest.fixture
def game():
    params = make_params(8, 8, walls=WALLS)
    return params, make_state(params, UNITS, time=37, player_resources=(5, 3))


# ------------------------------------------------------------------------------------------------
# Text


def grid_cells(text: str, h: int, w: int) -> dict[tuple[int, int], str]:
    """(x, y) -> the 3-character cell of the text grid (parsed from its y-labelled rows)."""
    lines = text.splitlines()
    head = next(k for k, line in enumerate(lines) if line.startswith("    ") and
                line.split() == [str(x) for x in range(w)])
    rows = lines[head + 1: head + 1 + h]
    cells = {}
    for y, row in enumerate(rows):
        assert row[:4] == f"{y:>3d} ", row
        body = row[4:]
        assert len(body) == 4 * w - 1, row
        assert all(body[4 * x + 3] == " " for x in range(w - 1)), row
        for x in range(w):
            cells[(x, y)] = body[4 * x: 4 * x + 3]
    return cells


def test_text_symbols_at_positions(game):
    params, state = game
    text = render.render_text(state, params)
    cells = grid_cells(text, 8, 8)
    expected = {
        (0, 0): "$25", (0, 7): "$++",
        (1, 1): " Bp", (2, 1): "*W>", (1, 0): " Wh", (3, 5): " H ",
        (6, 6): " b ", (6, 1): " k ", (5, 5): " lx", (6, 4): " rz", (7, 7): " w ",
        (3, 3): "###", (4, 3): "###", (7, 0): "###",
    }
    for xy, cell in cells.items():
        assert cell == expected.get(xy, " . "), (xy, cell)


def test_text_header_and_summary(game):
    params, state = game
    lines = render.render_text(state, params, legend=False).splitlines()
    assert re.fullmatch(r"time 37\s+P0 resources 5\s+P1 resources 3", lines[0]), lines[0]
    assert lines[1] == ("P0: 1 Base, 2 Worker, 1 Heavy | "
                        "P1: 1 Base, 1 Barracks, 1 Worker, 1 Light, 1 Ranged | "
                        "neutral: 2 Resource (145 left)")
    text = render.render_text(state, params)
    assert "legend" in text and "legend" not in "\n".join(lines)


def test_text_unit_list(game):
    params, state = game
    text = render.render_text(state, params, unit_list=True)
    ulines = text.split("units:\n", 1)[1].splitlines()
    assert len(ulines) == len(UNITS)
    # Java unit-list order (creation key), not slot order.
    assert "Resource" in ulines[0] and "(0,0)" in ulines[0] and "amount 25" in ulines[0]
    assert "P0 Worker" in ulines[3] and "(2,1)" in ulines[3] and "carrying 1" in ulines[3]
    assert "busy MOVE right until t=47" in ulines[3]
    assert "P1 Base" in ulines[6] and "hp 5/10" in ulines[6]
    assert "busy ATTACK_LOCATION (3,5)" in ulines[8]
    assert "busy PRODUCE Worker down" in ulines[2]


def test_text_deterministic_and_accepts_jax(game):
    params, state = game
    a = render.render_text(state, params, unit_list=True)
    b = render.render_text(with_arrays(state, jnp.asarray), with_arrays(params, jnp.asarray),
                           unit_list=True)
    assert a == b == render.render_text(state, params, unit_list=True)


def test_text_empty_board_and_dead_units():
    params = make_params(4, 4)
    state = make_state(params, [dict(type=WORKER, owner=0, x=2, y=2)])
    state = state.replace(alive=np.zeros_like(state.alive))  # dead slots are not drawn
    text = render.render_text(state, params, legend=False)
    assert set(grid_cells(text, 4, 4).values()) == {" . "}
    assert text.splitlines()[1] == "P0: no units | P1: no units"


def test_text_padded_renders_true_board_only():
    units = UNITS[:4] + [dict(type=WORKER, owner=1, x=3, y=2)]
    small = make_params(4, 5, walls=((3, 3),))
    padded = make_params(4, 5, hp=7, wp=9, walls=((3, 3),))
    units = [u for u in units if u["x"] < 5 and u["y"] < 4]
    t_small = render.render_text(make_state(small, units, time=3), small, unit_list=True)
    t_pad = render.render_text(make_state(padded, units, time=3), padded, unit_list=True)
    cells = grid_cells(t_pad, 4, 5)
    assert len(cells) == 20
    assert [c for c in cells.values() if c == "###"] == ["###"]  # only the real wall, no padding
    # the grid has exactly 4 rows of 5 cells: the next line after the grid is the legend
    lines = t_pad.splitlines()
    assert lines[2].split() == ["0", "1", "2", "3", "4"] and lines[7].startswith("legend")
    # identical apart from the slot numbers in the unit list (N differs)
    strip = lambda t: re.sub(r"slot +\d+", "slot", t)
    assert strip(t_small) == strip(t_pad)


def test_render_rejects_batched_state(game):
    params, state = game
    batched = with_arrays(state, lambda a: np.stack([a, a]))
    with pytest.raises(ValueError, match="leading axes"):
        render.render_text(batched, params)
    with pytest.raises(ValueError, match="leading axes"):
        render.render_rgb(batched, params)


# ------------------------------------------------------------------------------------------------
# RGB

CS = 16


def cell(img, x, y, cs=CS):
    return img[y * cs:(y + 1) * cs, x * cs:(x + 1) * cs]


def count(block, color):
    return int(np.all(block == np.asarray(color, np.uint8), axis=-1).sum())


def test_rgb_shape_dtype(game):
    params, state = game
    img = render.render_rgb(state, params, cell_size=CS)
    assert img.shape == (8 * CS, 8 * CS, 3) and img.dtype == np.uint8
    assert render.render_rgb(state, params, cell_size=10).shape == (80, 80, 3)
    params2 = make_params(4, 6)
    img2 = render.render_rgb(make_state(params2, []), params2, cell_size=12)
    assert img2.shape == (4 * 12, 6 * 12, 3)


def test_rgb_walls_grey_and_background_dark(game):
    params, state = game
    img = render.render_rgb(state, params, cell_size=CS)
    wall = np.asarray(render.COLORS["wall"])
    assert wall[0] == wall[1] == wall[2] and 60 <= wall[0] <= 200  # grey
    for x, y in WALLS:
        assert count(cell(img, x, y), wall) == CS * CS
    # empty, non-wall cells: dark, and no wall colour anywhere else
    for x, y in [(4, 0), (0, 4), (2, 6)]:
        block = cell(img, x, y)
        assert count(block, wall) == 0
        assert block[1:, 1:].max() < 60  # the interior (grid lines on the top/left edge) is dark
    assert count(img, wall) == len(WALLS) * CS * CS, "wall colour outside wall cells"


def test_rgb_player_colours_in_right_cells(game):
    params, state = game
    img = render.render_rgb(state, params, cell_size=CS)
    p0, p1 = render.COLORS["player0"], render.COLORS["player1"]
    for x in range(8):
        for y in range(8):
            block = cell(img, x, y)
            n0, n1 = count(block, p0), count(block, p1)
            if (x, y) in P0_CELLS:
                assert n0 >= 20 and n1 == 0, ((x, y), n0, n1)
            elif (x, y) in P1_CELLS:
                assert n1 >= 20 and n0 == 0, ((x, y), n0, n1)
            else:
                assert n0 == 0 and n1 == 0, ((x, y), n0, n1)


def test_rgb_shapes_markers_and_bars(game):
    params, state = game
    img = render.render_rgb(state, params, cell_size=CS)
    c = render.COLORS
    pad = 2  # max(2, 16 // 8)
    # buildings are squares: the corner of the shape's box carries the outline ...
    base = cell(img, 1, 1)
    assert tuple(base[pad, pad]) == c["player0"]
    assert tuple(base[CS // 2, CS // 2 + 3]) == render.TYPE_COLORS[BASE]
    barracks = cell(img, 6, 1)
    assert tuple(barracks[CS - 1 - pad, CS - 1 - pad]) == c["player1"]
    # ... mobile units are circles: the corner is not outline, the edge midpoint is
    heavy = cell(img, 3, 5)
    assert tuple(heavy[pad, pad]) != c["player0"]
    assert tuple(heavy[CS // 2, pad]) == c["player0"]
    assert tuple(heavy[CS // 2, CS // 2]) == render.TYPE_COLORS[HEAVY]  # over the attack line
    # resources are green
    res = cell(img, 0, 0)
    assert count(res, c["resource"]) >= 100
    # carrying marker: the carrying worker has green in its centre, the other one does not
    assert tuple(cell(img, 2, 1)[CS // 2, CS // 2]) == c["resource"]
    assert count(cell(img, 1, 0), c["resource"]) == 0
    # hp bar: full for the healthy base, half for the damaged one (hp 5/10)
    full, half = count(cell(img, 1, 1), c["hp"]), count(cell(img, 6, 6), c["hp"])
    assert full == CS - 2 and half == (CS - 2) // 2
    assert count(cell(img, 6, 6), c["hp_lost"]) == (CS - 2) - half
    # move line from the worker at (2,1) toward (3,1); the attack line from (5,5) toward (3,5)
    assert count(cell(img, 3, 1), c["move"]) >= CS // 2
    assert count(cell(img, 4, 5), c["attack"]) >= CS - 2
    ys, xs = np.nonzero(np.all(img == np.asarray(c["move"], np.uint8), axis=-1))
    assert set(ys // CS) == {1} and set(xs // CS) == {2, 3}  # only that one line
    # the base's produce points down: a ghost worker outline in (1,2)
    assert count(cell(img, 1, 2), render.TYPE_COLORS[WORKER]) > 0


def test_rgb_unit_moves_with_position():
    """Changing a unit's position moves its drawing, and nothing else changes."""
    params = make_params(4, 4)
    a = render.render_rgb(make_state(params, [dict(type=LIGHT, owner=1, x=0, y=0)]), params)
    b = render.render_rgb(make_state(params, [dict(type=LIGHT, owner=1, x=2, y=3)]), params)
    p1 = render.COLORS["player1"]
    assert count(cell(a, 0, 0), p1) > 0 and count(cell(a, 2, 3), p1) == 0
    assert count(cell(b, 0, 0), p1) == 0 and count(cell(b, 2, 3), p1) > 0
    assert np.array_equal(cell(a, 0, 0), cell(b, 2, 3))
    assert np.array_equal(cell(a, 2, 3), cell(b, 0, 0))


def test_rgb_padded_params_render_true_board_only():
    units = [dict(type=BASE, owner=0, x=0, y=0), dict(type=WORKER, owner=1, x=4, y=2,
                                                      action=MOVE, dir=RIGHT),
             dict(type=RESOURCE, x=2, y=1, resources=7)]
    small = make_params(3, 5, walls=((1, 2),))
    padded = make_params(3, 5, hp=8, wp=8, walls=((1, 2),))
    a = render.render_rgb(make_state(small, units), small)
    b = render.render_rgb(make_state(padded, units), padded)
    assert b.shape == (3 * CS, 5 * CS, 3)
    assert np.array_equal(a, b)
    # the padding (terrain 1) is not drawn as walls
    assert count(b, render.COLORS["wall"]) == CS * CS


def test_rgb_accepts_jax_arrays(game):
    params, state = game
    a = render.render_rgb(state, params)
    b = render.render_rgb(with_arrays(state, jnp.asarray), with_arrays(params, jnp.asarray))
    assert np.array_equal(a, b)


def test_rgb_large_cells_and_info_bar(game):
    params, state = game
    img = render.render_rgb(state, params, cell_size=32)  # large: amounts written on resources
    assert img.shape == (256, 256, 3)
    box = cell(img, 0, 0, 32)[4:28, 4:28]  # the resource's square (pad 4)
    dark = (box[..., 1] < 100).sum()  # the amount's black (anti-aliased) text on the green
    assert 10 < dark < 0.5 * box[..., 1].size
    bar = render.render_rgb(state, params, cell_size=16, info_bar=True)
    assert bar.shape == (8 * 16 + 16, 8 * 16, 3)
    assert np.array_equal(bar[:128], render.render_rgb(state, params, cell_size=16))
    later = render.render_rgb(state.replace(time=np.int32(38)), params, cell_size=16,
                              info_bar=True)
    assert not np.array_equal(bar[128:], later[128:])  # the time is shown


# ------------------------------------------------------------------------------------------------
# Files


def test_save_png_roundtrip(game, tmp_path):
    params, state = game
    path = tmp_path / "board.png"
    render.save_png(state, params, path, cell_size=12)
    with Image.open(path) as im:
        assert im.format == "PNG"
        back = np.asarray(im.convert("RGB"))
    assert np.array_equal(back, render.render_rgb(state, params, cell_size=12))


def trajectory(params, n):
    states = []
    for t in range(n):
        states.append(make_state(params, [dict(type=WORKER, owner=0, x=t % 4, y=1),
                                          dict(type=LIGHT, owner=1, x=3, y=3)], time=t))
    return states


def test_save_gif_list(tmp_path):
    params = make_params(4, 4)
    states = trajectory(params, 5)
    path = tmp_path / "game.gif"
    assert render.save_gif(states, params, path, cell_size=8, fps=10) == 5
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == 5
        assert im.size == (32, 32 + 12)  # info bar of max(12, cell_size) rows
        assert im.info["duration"] == 100
        for k in range(5):  # the worker is in cell (k % 4, 1) of frame k
            im.seek(k)
            frame = np.asarray(im.convert("RGB")).astype(int)
            blue = np.all(np.abs(frame - np.asarray(render.COLORS["player0"])) < 40, axis=-1)
            ys, xs = np.nonzero(blue[:32])
            assert len(xs) and set(xs // 8) == {k % 4} and set(ys // 8) == {1}


def test_save_gif_stacked_scan_and_same_state(tmp_path):
    params = make_params(4, 4)
    s0 = with_arrays(trajectory(params, 1)[0], jnp.asarray)

    def tick(s, _):
        s = s.replace(time=s.time + 1)
        return s, s

    _, stacked = jax.lax.scan(tick, s0, None, length=6)  # (6, ...) leaves, board unchanged
    assert stacked.time.shape == (6,)
    assert len(render.frames(stacked)) == 6
    path = tmp_path / "scan.gif"
    assert render.save_gif(stacked, params, path, cell_size=8, fps=5) == 6
    with Image.open(path) as im:
        assert im.n_frames == 6 and im.info["duration"] == 200
    # params batched along the same axis are accepted too
    pb = with_arrays(params, lambda a: np.stack([np.asarray(a)] * 6))
    assert render.save_gif(stacked, pb, tmp_path / "scan2.gif", cell_size=8) == 6
    # a single state gives a one-frame GIF
    assert render.save_gif(s0, params, tmp_path / "one.gif") == 1
    with pytest.raises(ValueError):
        render.save_gif([], params, tmp_path / "none.gif")

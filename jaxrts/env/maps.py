"""MicroRTS map files → static `GameParams`.

`parse_map` reads a map XML the way Java's `PhysicalGameState.fromXML` does (spec §7) into a small
host-side `MapSpec`, checking everything Java checks and a few things it does not (a unit on a
blocked cell, values that do not fit the state dtypes; see docs/FIDELITY.md "Maps"). `load_map`
turns a `MapSpec` into the `GameParams` of `state.py`, optionally padded to a larger grid, and
`stack_params` stacks maps of one padded size into a batch for `vmap`.

A map is named by a path or by its name (`resolve_map_path`): a path that exists as given,
absolute or relative to the working directory, always wins; otherwise the shipped maps (the
repository's `maps/`, installed as the package `jaxrts.maps`) are the fallback, with one warning
naming the file loaded, so gym-style `"maps/16x16/…xml"` paths work from anywhere and an installed
wheel loads `"basesWorkers16x16A"` by name.
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxrts.env.state import GameParams
from jaxrts.env.units import RESOURCE, TYPE_IDS, TYPE_NAMES, unit_type_table



def _shipped_maps_dir() -> Path:
    """The shipped maps: the package `jaxrts.maps` (the repository's `maps/` in a checkout or an
    editable install, `site-packages/jaxrts/maps` in a wheel), else the checkout's `maps/`."""
    try:
        from importlib.resources import files  # noqa: PLC0415

        return Path(str(files("jaxrts.maps")))
    except (ImportError, TypeError):
        return Path(__file__).resolve().parents[2] / "maps"


MAPS_DIR = _shipped_maps_dir()

# gym-microrts' `max_steps` default, the cycle limit of maps that Table 6.1 does not list.
DEFAULT_MAX_CYCLES = 2000

# Thesis Table 6.1: the cycle limit of each benchmark map, by file stem (spec §10.2).
MAP_CYCLES: dict[str, int] = {
    "basesWorkers8x8A": 3000,
    "FourBasesWorkers8x8": 3000,
    "NoWhereToRun9x8": 4000,
    "basesWorkers16x16A": 4000,
    "TwoBasesBarracks16x16": 4000,
    "DoubleGame24x24": 5000,
    "BWDistantResources32x32": 6000,
    "(4)BloodBath.scmB": 8000,
    "itsNotSafe": 4000,
    "basesWorkers24x24A": 5000,
    "basesWorkers32x32A": 6000,
    "chambers32x32": 6000,
}

# The twelve benchmark maps in Table 6.1 order (eight open maps, then four closed ones), as
# gym-style paths relative to the repository root (the same strings name the sdist's files, except
# basesWorkers32x32A, which the sdist lacks and `maps/` rebuilds).
BENCHMARK_MAPS: tuple[str, ...] = (
    "maps/8x8/basesWorkers8x8A.xml",
    "maps/8x8/FourBasesWorkers8x8.xml",
    "maps/NoWhereToRun9x8.xml",
    "maps/16x16/basesWorkers16x16A.xml",
    "maps/16x16/TwoBasesBarracks16x16.xml",
    "maps/DoubleGame24x24.xml",
    "maps/BWDistantResources32x32.xml",
    "maps/BroodWar/(4)BloodBath.scmB.xml",
    "maps/itsNotSafe.xml",
    "maps/24x24/basesWorkers24x24A.xml",
    "maps/32x32/basesWorkers32x32A.xml",
    "maps/chambers32x32.xml",
)
OPEN_MAPS = BENCHMARK_MAPS[:8]
CLOSED_MAPS = BENCHMARK_MAPS[8:]

# Dtype limits of the state (state.py): coordinates and hp int16, resources int32, and the
# occupancy grid (int16) stores slot indices up to N-1 = H*W-1.
_INT16_MAX = int(np.iinfo(np.int16).max)
_INT32_MAX = int(np.iinfo(np.int32).max)
_MAX_CELLS = _INT16_MAX + 1

# Java's Integer.parseInt / Long.parseLong syntax (no whitespace, no underscores).
_INT_RE = re.compile(r"[+-]?[0-9]+\Z")


class MapError(ValueError):
    """A map file that cannot be loaded; the message names the file and the problem."""


@dataclasses.dataclass(frozen=True)
class MapUnit:
    """One `<units>` child: `type` is the type ID (units.TYPE_IDS), `owner` -1 for neutral."""

    id: int
    type: int
    owner: int
    x: int
    y: int
    hp: int
    resources: int

    @property
    def type_name(self) -> str:
        return TYPE_NAMES[self.type]


@dataclasses.dataclass(frozen=True, eq=False)
class MapSpec:
    """A parsed map, host-side. `terrain[y, x]` (H, W) int8 digits (0 free, else blocked)."""

    name: str  # file stem, e.g. "basesWorkers8x8A" or "(4)BloodBath.scmB"
    path: Path
    width: int
    height: int
    terrain: np.ndarray
    player_resources: tuple[int, int]
    units: tuple[MapUnit, ...]  # XML order = Java's unit-list order

    @property
    def num_walls(self) -> int:
        return int(np.count_nonzero(self.terrain))


# ---------------------------------------------------------------------------------------------
# Parsing


def _int_attr(el: ET.Element, attr: str, where: str, fail) -> int:
    value = el.get(attr)
    if value is None:
        fail(f"{where} has no '{attr}' attribute")
    if not _INT_RE.match(value):
        fail(f"{where} attribute {attr}={value!r} is not an integer")
    return int(value)


def parse_map(path: str | Path) -> MapSpec:
    """Parse a MicroRTS map XML (spec §7) into a `MapSpec`; raise `MapError` if it is malformed."""
    path = Path(path)

    def fail(problem: str):
        raise MapError(f"map {path}: {problem}")

    try:
        data = path.read_bytes()
    except OSError as e:
        fail(f"cannot read the file ({e.strerror or e})")
    try:
        root = ET.fromstring(data)
    except ET.ParseError as e:
        fail(f"not well-formed XML ({e})")

    # Root: width, height (element name not checked, as in Java).
    width = _int_attr(root, "width", f"root element <{root.tag}>", fail)
    height = _int_attr(root, "height", f"root element <{root.tag}>", fail)
    if width <= 0 or height <= 0:
        fail(f"width and height must be positive, got width={width} height={height}")
    if width * height > _MAX_CELLS:
        fail(f"{width}x{height} = {width * height} cells is more than the {_MAX_CELLS} the "
             f"int16 occupancy grid can index")

    # Terrain: exactly W*H digits, row-major, top row first.
    terrain_el = root.find("terrain")
    if terrain_el is None:
        fail("no <terrain> element")
    text = terrain_el.text or ""
    if len(text) != width * height:
        fail(f"<terrain> has {len(text)} characters, expected width*height = "
             f"{width}*{height} = {width * height}")
    bad = [(i, c) for i, c in enumerate(text) if c not in "0123456789"]
    if bad:
        i, c = bad[0]
        fail(f"<terrain> character {i} (x={i % width}, y={i // width}) is {c!r}, not a digit "
             f"({len(bad)} non-digit characters in all)")
    terrain = (np.frombuffer(text.encode("ascii"), np.uint8) - ord("0")).astype(np.int8)
    terrain = terrain.reshape(height, width)

    # Players: exactly two, IDs 0 then 1 (Java's addPlayer requires ID == index).
    players_el = root.find("players")
    if players_el is None:
        fail("no <players> element")
    players = list(players_el)
    if len(players) != 2:
        fail(f"<players> has {len(players)} children, expected exactly 2 (IDs 0 and 1)")
    player_resources = []
    for index, p in enumerate(players):
        where = f"player {index} <{p.tag}>"
        pid = _int_attr(p, "ID", where, fail)
        if pid != index:
            fail(f"{where} has ID={pid}; player IDs must be 0, 1 in this order")
        res = _int_attr(p, "resources", where, fail)
        if res < 0:
            fail(f"{where} has negative resources={res}")
        if res > _INT32_MAX:
            fail(f"{where} resources={res} does not fit int32")
        player_resources.append(res)

    # Units, in XML order.
    units_el = root.find("units")
    if units_el is None:
        fail("no <units> element")
    units: list[MapUnit] = []
    seen_ids: dict[int, int] = {}
    seen_cells: dict[tuple[int, int], int] = {}
    for index, u in enumerate(units_el):
        where = f"unit {index} <{u.tag}>"
        type_name = u.get("type")
        if type_name is None:
            fail(f"{where} has no 'type' attribute (obsolete map format?)")
        if type_name not in TYPE_IDS:
            fail(f"{where} has unknown type {type_name!r}; known types: {', '.join(TYPE_NAMES)}")
        where = f"unit {index} ({type_name})"
        type_id = TYPE_IDS[type_name]
        uid = _int_attr(u, "ID", where, fail)
        owner = _int_attr(u, "player", where, fail)
        x = _int_attr(u, "x", where, fail)
        y = _int_attr(u, "y", where, fail)
        resources = _int_attr(u, "resources", where, fail)
        hp = _int_attr(u, "hitpoints", where, fail)
        where = f"unit {index} ({type_name} ID={uid} at x={x}, y={y})"
        if uid in seen_ids:
            fail(f"{where}: repeated unit ID {uid} (also unit {seen_ids[uid]})")
        if owner not in (-1, 0, 1):
            fail(f"{where}: player={owner}, must be -1 (neutral), 0 or 1")
        if type_id == RESOURCE and owner != -1:
            fail(f"{where}: a Resource must have player=-1, got player={owner}")
        if type_id != RESOURCE and owner == -1:
            fail(f"{where}: a {type_name} must belong to player 0 or 1, got player=-1")
        if not (0 <= x < width and 0 <= y < height):
            fail(f"{where}: outside the {width}x{height} map")
        if terrain[y, x] != 0:
            fail(f"{where}: stands on a blocked terrain cell (terrain digit {terrain[y, x]})")
        if (x, y) in seen_cells:
            fail(f"{where}: two units on one cell (also unit {seen_cells[(x, y)]})")
        if resources < 0:
            fail(f"{where}: negative resources={resources}")
        if resources > _INT32_MAX:
            fail(f"{where}: resources={resources} does not fit int32")
        if hp <= 0:
            fail(f"{where}: hitpoints={hp}, must be positive")
        if hp > _INT16_MAX:
            fail(f"{where}: hitpoints={hp} does not fit int16")
        seen_ids[uid] = index
        seen_cells[(x, y)] = index
        units.append(MapUnit(id=uid, type=type_id, owner=owner, x=x, y=y, hp=hp,
                             resources=resources))

    name = path.name[:-4] if path.name.lower().endswith(".xml") else path.name
    return MapSpec(name=name, path=path, width=width, height=height, terrain=terrain,
                   player_resources=(player_resources[0], player_resources[1]),
                   units=tuple(units))


# ---------------------------------------------------------------------------------------------
# GameParams


class MapFallbackWarning(UserWarning):
    """A map path that does not exist as given was loaded from the shipped maps instead."""


def _shipped_candidates(path: Path) -> list[Path]:
    """Where `path` may name a shipped map: relative to the maps folder, as a gym-style
    `maps/...` path, or (a bare name, with or without `.xml`) any map file of that name."""
    out = [MAPS_DIR / path]
    if path.parts and path.parts[0] == "maps" and len(path.parts) > 1:
        out.append(MAPS_DIR.joinpath(*path.parts[1:]))
    if len(path.parts) == 1:
        stem = path.name[:-4] if path.name.endswith(".xml") else path.name
        out.extend(sorted(MAPS_DIR.rglob(f"{stem}.xml")))
    return out


def resolve_map_path(path: str | Path) -> Path:
    """The file a map name or path refers to.

    A path that exists as given (absolute, or relative to the working directory) always wins.
    Otherwise a relative one falls back to the shipped maps (`_shipped_candidates`); a path that
    looked like a file path (with a folder or the `.xml` suffix) then warns once, naming the
    file loaded, since the caller may have meant a file that is not there. A bare name
    (`"basesWorkers16x16A"`) is a request for a shipped map and loads without a warning; a
    name two shipped maps share is refused, naming both."""
    path = Path(path)
    if path.is_file():
        return path if path.is_absolute() else Path.cwd() / path
    if path.is_absolute():
        raise MapError(f"map {path}: file not found")
    found = list(dict.fromkeys(c for c in _shipped_candidates(path) if c.is_file()))
    if not found:
        raise MapError(f"map {path}: file not found (not in {Path.cwd()}, nor among the shipped "
                       f"maps in {MAPS_DIR})")
    bare = len(path.parts) == 1 and path.suffix != ".xml"
    if bare and len(found) > 1:
        raise MapError(f"map {path}: the name is ambiguous among the shipped maps ("
                       + ", ".join(str(f.relative_to(MAPS_DIR)) for f in found) + "); give its path")
    if not bare:
        warnings.warn(f"map {path}: no such file in {Path.cwd()}; loaded the shipped map "
                      f"{found[0]}", MapFallbackWarning, stacklevel=3)
    return found[0]


def map_digest(path: str | Path) -> tuple[Path, str]:
    """`(resolved absolute path, SHA-256 of its bytes)`: what a run records of its map, so that a
    run is never resumed or loaded against another file of the same name."""
    resolved = resolve_map_path(path).resolve()
    return resolved, hashlib.sha256(resolved.read_bytes()).hexdigest()


def map_max_cycles(name: str) -> int:
    """Table 6.1's cycle limit of a benchmark map (by file stem), else `DEFAULT_MAX_CYCLES`."""
    return MAP_CYCLES.get(name, DEFAULT_MAX_CYCLES)


def slot_table(units, num_slots: int):
    """numpy unit-table columns `(alive, type, owner, x, y, hp, resources)` of length
    `num_slots` in the state's dtypes, with `units` — `(type, owner, x, y, hp, resources)`
    tuples in unit-list order — in the first slots and the rest empty (owner -1)."""
    alive = np.zeros(num_slots, np.bool_)
    columns = [np.zeros(num_slots, np.int8), np.full(num_slots, -1, np.int8),
               np.zeros(num_slots, np.int16), np.zeros(num_slots, np.int16),
               np.zeros(num_slots, np.int16), np.zeros(num_slots, np.int32)]
    for i, unit in enumerate(units):
        alive[i] = True
        for column, value in zip(columns, unit):
            column[i] = value
    return (alive, *columns)


def economic_capacity(spec: MapSpec, utt_version: int = 1) -> int:
    """A bound on the units alive at once when no player's resources ever go negative.

    Each produced unit costs at least `c_min` resources, and everything a player can spend comes
    from its starting resources, the loads carried at the start and what is harvested: the map's
    Resources, plus one load per unit drained by the 0.6.0 harvest of a non-Resource (C5), which
    also removes that unit. With a load no larger than the cheapest product (`h <= c_min`, true
    in UTT v1 and v2) the C5 term cannot add units, so

        alive <= units at start + (starting resources + carried + harvestable) / c_min.

    Resources never go negative with agent rows (the decoder and validity keep every player's
    pending produce costs within its resources, and costs are paid from them at completion) nor
    with bots that check costs cumulatively, as all Java and jaxrts bots do. Capped by the
    number of cells, which always bounds the units.
    """
    utt = unit_type_table(utt_version)
    produced = np.asarray(utt.produces).any(axis=0)
    c_min = int(np.asarray(utt.cost)[produced].min())
    h = int(np.asarray(utt.harvest_amount)[np.asarray(utt.can_harvest)].max())
    cells = spec.width * spec.height
    if h > c_min:
        return cells
    resource = TYPE_IDS["Resource"]
    harvestable = sum(-(-u.resources // h) * h for u in spec.units if u.type == resource)
    carried = sum(u.resources for u in spec.units if u.type != resource)
    budget = sum(spec.player_resources) + carried + harvestable
    return min(cells, len(spec.units) + budget // c_min)


def params_from_spec(spec: MapSpec, utt_version: int = 1,
                     pad_to: tuple[int, int] | None = None,
                     max_cycles: int | None = None,
                     max_units: int | str | None = None) -> GameParams:
    """`GameParams` of a parsed map; see `load_map`."""
    H, W = spec.height, spec.width
    if pad_to is None:
        Hp, Wp = H, W
    else:
        Hp, Wp = (int(v) for v in pad_to)
        if Hp < H or Wp < W:
            raise MapError(f"map {spec.path}: pad_to=(Hp, Wp)=({Hp}, {Wp}) is smaller than the "
                           f"map's (height, width)=({H}, {W})")
        if Hp * Wp > _MAX_CELLS:
            raise MapError(f"map {spec.path}: pad_to=({Hp}, {Wp}) has {Hp * Wp} cells, more than "
                           f"the {_MAX_CELLS} the int16 occupancy grid can index")
    if max_cycles is None:
        max_cycles = map_max_cycles(spec.name)
    if not 0 < int(max_cycles) <= _INT32_MAX:
        raise MapError(f"map {spec.path}: max_cycles={max_cycles} must be a positive int32")

    terrain = np.ones((Hp, Wp), np.int8)
    terrain[:H, :W] = spec.terrain

    n = len(spec.units)
    if max_units is None:
        N = Hp * Wp
    elif max_units == "economic":
        N = economic_capacity(spec, utt_version)
    elif isinstance(max_units, (int, np.integer)) and not isinstance(max_units, bool):
        N = int(max_units)
        if not n <= N <= Hp * Wp:
            raise MapError(f"map {spec.path}: max_units={N} must hold the map's {n} units and "
                           f"be at most the {Hp * Wp} cells")
    else:
        raise MapError(f"map {spec.path}: max_units must be None (one slot per cell), "
                       f"'economic' or an int, got {max_units!r}")
    alive, utype, owner, x, y, hp, res = slot_table(
        [(u.type, u.owner, u.x, u.y, u.hp, u.resources) for u in spec.units], N)

    return GameParams(
        width=jnp.asarray(W, jnp.int32),
        height=jnp.asarray(H, jnp.int32),
        terrain=jnp.asarray(terrain),
        utt=unit_type_table(utt_version),
        init_alive=jnp.asarray(alive),
        init_type=jnp.asarray(utype),
        init_owner=jnp.asarray(owner),
        init_x=jnp.asarray(x),
        init_y=jnp.asarray(y),
        init_hp=jnp.asarray(hp),
        init_resources=jnp.asarray(res),
        init_player_resources=jnp.asarray(np.array(spec.player_resources, np.int32)),
        max_cycles=jnp.asarray(int(max_cycles), jnp.int32),
    )


def load_map(path: str | Path, utt_version: int = 1, pad_to: tuple[int, int] | None = None,
             max_cycles: int | None = None, max_units: int | str | None = None) -> GameParams:
    """Load a map XML into static `GameParams`.

    - `path`: absolute, or relative (looked up as in `resolve_map_path`).
    - `utt_version`: 1 (gym-microrts 0.6.0, default) or 2 (competition table).
    - `pad_to=(Hp, Wp)`: grid size to pad to (bottom/right; padding cells are terrain 1, blocked).
      `width`/`height` stay the map's own, units keep their coordinates.
    - `max_cycles`: the truncation limit; default Table 6.1's value for the map's file stem,
      else `DEFAULT_MAX_CYCLES` (2000, gym's `max_steps`).

    - `max_units`: the slot table's capacity. `None` (default): one slot per padded cell, which
      can never overflow. `"economic"`: `economic_capacity` (e.g. 118 instead of 256 slots on
      basesWorkers16x16A), exact whenever no player's resources go negative — always with agent
      rows and with cost-checking bots; an int: that many slots. The step is faster with fewer
      slots; if a produce ever finds no free slot, `StepInfo.slot_overflow` is raised and that
      produce creates nothing.

    The map's units fill the first slots in XML order; the other slots are empty (alive False,
    type 0, owner -1, x y hp resources 0).
    """
    spec = parse_map(resolve_map_path(path))
    return params_from_spec(spec, utt_version=utt_version, pad_to=pad_to, max_cycles=max_cycles,
                            max_units=max_units)


def stack_params(params: Sequence[GameParams]) -> GameParams:
    """Stack maps of one padded size along a new leading axis (a batch of maps for `vmap`)."""
    params = list(params)
    if not params:
        raise ValueError("stack_params: no GameParams given")
    shapes = [(tuple(p.terrain.shape), p.num_slots) for p in params]
    structures = [jax.tree.structure(p) for p in params]
    leaf_shapes = [tuple(np.shape(leaf) for leaf in jax.tree.leaves(p)) for p in params]
    if any(s != structures[0] for s in structures) or any(s != leaf_shapes[0] for s in leaf_shapes):
        listing = ", ".join(f"#{i}: terrain {t} with {n} slots" for i, (t, n) in enumerate(shapes))
        raise ValueError(f"stack_params: all maps must have one padded size (use load_map's "
                         f"pad_to); got {listing}")
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *params)

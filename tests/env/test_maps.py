"""Map loading: the benchmark maps against spec §10.1, padding, batching, and malformed input."""

from __future__ import annotations

import hashlib
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from jaxrts.env.maps import (BENCHMARK_MAPS, DEFAULT_MAX_CYCLES, MAP_CYCLES, MAPS_DIR, MapError,
                             load_map, parse_map, resolve_map_path, stack_params)
from jaxrts.env.units import BARRACKS, BASE, RESOURCE, TYPE_NAMES, WORKER

# Spec §10.1: (W, H, walls, start res, units, total map resources, per-player B/W/K counts).
SPEC = {
    "basesWorkers8x8A": (8, 8, 0, 5, 6, 40, (1, 1, 0)),
    "FourBasesWorkers8x8": (8, 8, 0, 5, 30, 280, (4, 4, 0)),
    "NoWhereToRun9x8": (9, 8, 0, 5, 10, 80, (1, 0, 0)),
    "basesWorkers16x16A": (16, 16, 0, 5, 8, 100, (1, 1, 0)),
    "TwoBasesBarracks16x16": (16, 16, 0, 5, 14, 120, (2, 0, 2)),
    "DoubleGame24x24": (24, 24, 44, 5, 44, 284, (2, 4, 0)),
    "BWDistantResources32x32": (32, 32, 40, 20, 16, 230, (1, 1, 0)),
    "(4)BloodBath.scmB": (64, 64, 1016, 5, 6, 160, (1, 0, 0)),
    "itsNotSafe": (15, 14, 10, 5, 18, 120, (1, 1, 1)),
    "basesWorkers24x24A": (24, 24, 0, 5, 8, 100, (1, 1, 0)),
    "basesWorkers32x32A": (32, 32, 0, 5, 8, 100, (1, 1, 0)),
    "chambers32x32": (32, 32, 208, 5, 18, 260, (1, 1, 0)),
}

# Positions from spec §10.1 (type, owner, x, y) that must be present.
SPEC_UNITS = {
    "basesWorkers8x8A": [(RESOURCE, -1, 0, 0), (RESOURCE, -1, 7, 7), (BASE, 0, 2, 1),
                         (WORKER, 0, 1, 1), (BASE, 1, 5, 6), (WORKER, 1, 6, 6)],
    "NoWhereToRun9x8": [(BASE, 0, 1, 1), (BASE, 1, 7, 6)] + [(RESOURCE, -1, 4, y) for y in range(8)],
    "TwoBasesBarracks16x16": [(BASE, 0, 1, 3), (BASE, 0, 3, 1), (BARRACKS, 0, 3, 5),
                              (BARRACKS, 0, 5, 3), (BASE, 1, 12, 14), (BASE, 1, 14, 12),
                              (BARRACKS, 1, 10, 12), (BARRACKS, 1, 12, 10)],
    "DoubleGame24x24": [(BASE, 0, 3, 2), (BASE, 0, 20, 2), (BASE, 1, 20, 21), (BASE, 1, 3, 21),
                        (RESOURCE, -1, 11, 11), (RESOURCE, -1, 12, 12)],
    "BWDistantResources32x32": [(BASE, 0, 6, 14), (WORKER, 0, 6, 12), (BASE, 1, 25, 17),
                                (WORKER, 1, 25, 19)],
    "(4)BloodBath.scmB": [(BASE, 0, 53, 55), (BASE, 1, 2, 6), (RESOURCE, -1, 12, 61),
                          (RESOURCE, -1, 2, 13), (RESOURCE, -1, 61, 53), (RESOURCE, -1, 61, 11)],
    "itsNotSafe": [(BASE, 0, 6, 2), (BARRACKS, 0, 6, 5), (WORKER, 0, 4, 2), (BASE, 1, 8, 2),
                   (BARRACKS, 1, 8, 5), (WORKER, 1, 10, 2)],
    "basesWorkers32x32A": [(RESOURCE, -1, 0, 0), (RESOURCE, -1, 0, 1), (RESOURCE, -1, 31, 31),
                           (RESOURCE, -1, 31, 30), (BASE, 0, 2, 2), (WORKER, 0, 1, 1),
                           (BASE, 1, 29, 29), (WORKER, 1, 30, 30)],
    "chambers32x32": [(BASE, 0, 2, 2), (WORKER, 0, 1, 1), (BASE, 1, 29, 29), (WORKER, 1, 30, 30)],
}


def _name(rel: str) -> str:
    return Path(rel).name[:-4]


def test_constants():
    assert len(BENCHMARK_MAPS) == 12 and set(map(_name, BENCHMARK_MAPS)) == set(MAP_CYCLES)
    assert [MAP_CYCLES[_name(m)] for m in BENCHMARK_MAPS] == [
        3000, 3000, 4000, 4000, 4000, 5000, 6000, 8000, 4000, 5000, 6000, 6000]
    assert DEFAULT_MAX_CYCLES == 2000
    assert isinstance(MapError("x"), ValueError)


@pytest.mark.parametrize("rel", BENCHMARK_MAPS, ids=_name)
def test_benchmark_map_matches_spec(rel):
    spec = parse_map(resolve_map_path(rel))
    W, H, walls, start, n_units, total, (nb, nw, nk) = SPEC[spec.name]
    assert (spec.width, spec.height) == (W, H)
    assert spec.terrain.shape == (H, W) and spec.num_walls == walls
    assert spec.player_resources == (start, start)
    assert len(spec.units) == n_units
    assert sum(u.resources for u in spec.units if u.type == RESOURCE) == total
    kinds = Counter((u.type, u.owner) for u in spec.units)
    for p in (0, 1):
        assert (kinds[(BASE, p)], kinds[(WORKER, p)], kinds[(BARRACKS, p)]) == (nb, nw, nk)
    present = {(u.type, u.owner, u.x, u.y) for u in spec.units}
    assert set(SPEC_UNITS.get(spec.name, [])) <= present
    # No unit with non-default state in these maps (spec §10.1).
    from jaxrts.env.units import unit_type_table
    hp = np.asarray(unit_type_table(1).hp)
    assert all(u.hp == hp[u.type] for u in spec.units)
    assert all(u.resources == 0 for u in spec.units if u.type != RESOURCE)

    params = load_map(rel)
    n = len(spec.units)
    assert int(params.width) == W and int(params.height) == H
    assert params.terrain.shape == (H, W) and params.num_slots == H * W
    assert int(params.max_cycles) == MAP_CYCLES[spec.name]
    assert int(np.asarray(params.init_alive).sum()) == n and bool(params.init_alive[:n].all())
    np.testing.assert_array_equal(params.init_x[:n], [u.x for u in spec.units])
    np.testing.assert_array_equal(params.init_type[:n], [u.type for u in spec.units])


def test_xml_order_kept():
    spec = parse_map(resolve_map_path("maps/8x8/FourBasesWorkers8x8.xml"))
    bases = [(u.owner, u.x, u.y) for u in spec.units if u.type == BASE]
    assert [b for b in bases if b[0] == 0][0] == (0, 0, 2)
    assert [b for b in bases if b[0] == 1][0] == (1, 7, 5)


def test_dtypes_and_empty_slots():
    p = load_map("maps/4x4/base4x4.xml")
    dtypes = dict(width=np.int32, height=np.int32, terrain=np.int8, init_alive=np.bool_,
                  init_type=np.int8, init_owner=np.int8, init_x=np.int16, init_y=np.int16,
                  init_hp=np.int16, init_resources=np.int32, init_player_resources=np.int32,
                  max_cycles=np.int32)
    for field, dtype in dtypes.items():
        assert getattr(p, field).dtype == dtype, field
    assert p.width.shape == () and p.max_cycles.shape == () and p.init_player_resources.shape == (2,)
    assert int(p.max_cycles) == DEFAULT_MAX_CYCLES
    np.testing.assert_array_equal(p.init_type[:4], [RESOURCE, BASE, BASE, WORKER])
    np.testing.assert_array_equal(p.init_owner[:4], [-1, 0, 1, 0])
    np.testing.assert_array_equal(p.init_hp[:4], [1, 10, 10, 1])
    np.testing.assert_array_equal(p.init_resources[:4], [10, 0, 0, 0])
    assert not np.asarray(p.init_alive[4:]).any()
    assert (np.asarray(p.init_owner[4:]) == -1).all() and (np.asarray(p.init_hp[4:]) == 0).all()
    assert int(load_map("maps/4x4/base4x4.xml", max_cycles=123).max_cycles) == 123
    assert int(load_map("maps/4x4/base4x4.xml", utt_version=2).utt.produce_time[BASE]) == 200


def test_path_resolution(monkeypatch, tmp_path):
    a = resolve_map_path("maps/8x8/basesWorkers8x8.xml")
    b = resolve_map_path("8x8/basesWorkers8x8.xml")
    assert a.resolve() == b.resolve() == (MAPS_DIR / "8x8/basesWorkers8x8.xml").resolve()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.xml").write_bytes((MAPS_DIR / "4x4/base4x4.xml").read_bytes())
    assert resolve_map_path("mine.xml") == tmp_path / "mine.xml"
    assert resolve_map_path("maps/4x4/base4x4.xml").resolve() == (MAPS_DIR / "4x4/base4x4.xml")
    with pytest.raises(MapError, match="nope.xml.*file not found"):
        load_map("nope.xml")


def test_padding_keeps_game():
    rel = "maps/itsNotSafe.xml"
    a = load_map(rel)
    b = load_map(rel, pad_to=(16, 16))
    assert int(b.width) == 15 and int(b.height) == 14
    assert b.terrain.shape == (16, 16) and b.num_slots == 256
    t = np.asarray(b.terrain)
    np.testing.assert_array_equal(t[:14, :15], np.asarray(a.terrain))
    assert (t[14:, :] == 1).all() and (t[:, 15:] == 1).all()
    for f in ("init_alive", "init_type", "init_owner", "init_x", "init_y", "init_hp",
              "init_resources"):
        np.testing.assert_array_equal(getattr(b, f)[:a.num_slots], getattr(a, f))
        assert not np.asarray(b.init_alive[a.num_slots:]).any()
    np.testing.assert_array_equal(b.init_player_resources, a.init_player_resources)
    assert int(b.max_cycles) == int(a.max_cycles)
    with pytest.raises(MapError, match=r"itsNotSafe\.xml.*pad_to.*smaller"):
        load_map(rel, pad_to=(14, 14))


def test_stack_params():
    ps = [load_map(m, pad_to=(16, 16)) for m in
          ("maps/8x8/basesWorkers8x8A.xml", "maps/NoWhereToRun9x8.xml",
           "maps/16x16/basesWorkers16x16A.xml")]
    batch = stack_params(ps)
    assert batch.terrain.shape == (3, 16, 16) and batch.init_x.shape == (3, 256)
    assert batch.utt.hp.shape == (3, len(TYPE_NAMES))
    np.testing.assert_array_equal(batch.width, [8, 9, 16])
    np.testing.assert_array_equal(batch.max_cycles, [3000, 4000, 4000])
    with pytest.raises(ValueError, match=r"\(16, 16\).*\(8, 8\)"):
        stack_params([ps[0], load_map("maps/8x8/basesWorkers8x8A.xml")])
    with pytest.raises(ValueError):
        stack_params([])


def test_map_files_byte_identical_to_sdist():
    try:
        from jaxrts.validation.java import sdist_maps_dir
        sdist = sdist_maps_dir()
    except Exception as e:  # no network for the download
        pytest.skip(f"sdist unavailable: {e}")
    copied = [m for m in BENCHMARK_MAPS if "32x32A" not in m]
    copied += [f"maps/4x4/{p.name}" for p in (MAPS_DIR / "4x4").glob("*.xml")]
    copied += ["maps/8x8/basesWorkers8x8.xml", "maps/10x10/basesTwoWorkers10x10.xml"]
    for rel in copied:
        ours = (MAPS_DIR.parent / rel).read_bytes()
        theirs = (sdist / rel[len("maps/"):]).read_bytes()
        assert hashlib.sha256(ours).digest() == hashlib.sha256(theirs).digest(), rel


# ---------------------------------------------------------------------------------------------
# Malformed input

_UNITS = ('<rts.units.Unit type="Resource" ID="1" player="-1" x="0" y="0" resources="10" '
          'hitpoints="1"/>'
          '<rts.units.Unit type="Base" ID="2" player="0" x="1" y="1" resources="0" hitpoints="10"/>'
          '<rts.units.Unit type="Worker" ID="3" player="1" x="3" y="3" resources="0" '
          'hitpoints="1"/>')
_PLAYERS = '<rts.Player ID="0" resources="5"/><rts.Player ID="1" resources="5"/>'


def _xml(root='width="4" height="4"', terrain="0" * 10 + "1" + "0" * 5, players=_PLAYERS,
         units=_UNITS):
    return (f'<rts.PhysicalGameState {root}><terrain>{terrain}</terrain>'
            f'<players>{players}</players><units>{units}</units></rts.PhysicalGameState>')


def _unit(**kw):
    a = dict(type="Worker", ID="9", player="0", x="2", y="0", resources="0", hitpoints="1")
    a.update(kw)
    return "<rts.units.Unit " + " ".join(f'{k}="{v}"' for k, v in a.items() if v is not None) + "/>"


def test_good_xml_loads(tmp_path):
    f = tmp_path / "good.xml"
    f.write_text(_xml())
    spec = parse_map(f)
    assert spec.name == "good" and spec.num_walls == 1 and spec.terrain[2, 2] == 1
    assert spec.units[2].x == 3 and spec.units[2].owner == 1
    p = load_map(f)
    assert int(p.terrain[2, 2]) == 1 and int(p.max_cycles) == DEFAULT_MAX_CYCLES
    f.write_text(_xml(units=_UNITS + _unit(hitpoints="7")))
    assert parse_map(f).units[-1].hp == 7  # XML hitpoints override the type's hp


BAD = {
    "not_xml": ("<rts.PhysicalGameState width='4'", "not well-formed XML"),
    "no_width": (_xml(root='height="4"'), "no 'width' attribute"),
    "width_not_int": (_xml(root='width="4.0" height="4"'), "width='4.0' is not an integer"),
    "height_not_int": (_xml(root='width="4" height="four"'), "height='four' is not an integer"),
    "zero_size": (_xml(root='width="0" height="4"', terrain=""), "must be positive"),
    "too_big": (_xml(root='width="256" height="256"', terrain=""), "int16 occupancy"),
    "no_terrain": ('<a width="4" height="4"><players/><units/></a>', "no <terrain>"),
    "terrain_short": (_xml(terrain="0" * 15), "15 characters, expected width\\*height = 4\\*4 = 16"),
    "terrain_long": (_xml(terrain="0" * 17), "17 characters, expected"),
    "terrain_non_digit": (_xml(terrain="0" * 5 + "x" + "0" * 10), "character 5 \\(x=1, y=1\\) is 'x'"),
    "terrain_space": (_xml(terrain="0" * 15 + " "), "is ' ', not a digit"),
    "no_players": ('<a width="1" height="1"><terrain>0</terrain><units/></a>', "no <players>"),
    "one_player": (_xml(players='<rts.Player ID="0" resources="5"/>'), "1 children, expected exactly 2"),
    "three_players": (_xml(players=_PLAYERS + '<rts.Player ID="2" resources="5"/>'),
                      "3 children, expected exactly 2"),
    "player_order": (_xml(players='<rts.Player ID="1" resources="5"/><rts.Player ID="0" resources="5"/>'),
                     "player 0 .* has ID=1; player IDs must be 0, 1"),
    "player_no_resources": (_xml(players='<rts.Player ID="0"/><rts.Player ID="1" resources="5"/>'),
                            "player 0 .* no 'resources'"),
    "player_negative": (_xml(players='<rts.Player ID="0" resources="5"/><rts.Player ID="1" resources="-1"/>'),
                        "player 1 .* negative resources=-1"),
    "no_units": ('<a width="1" height="1"><terrain>0</terrain><players>' + _PLAYERS + '</players></a>',
                 "no <units>"),
    "unknown_type": (_xml(units=_unit(type="Dragon")),
                     "unknown type 'Dragon'; known types: Resource, Base, Barracks, Worker, Light, Heavy, Ranged"),
    "obsolete_format": (_xml(units='<rts.units.Light ID="1" player="0" x="0" y="0"/>'), "no 'type' attribute"),
    "unit_missing_attr": (_xml(units=_unit(hitpoints=None)), "no 'hitpoints' attribute"),
    "unit_bad_int": (_xml(units=_unit(x="1 ")), "x='1 ' is not an integer"),
    "outside_x": (_xml(units=_unit(x="4")), "at x=4, y=0\\): outside the 4x4 map"),
    "outside_neg": (_xml(units=_unit(y="-1")), "outside the 4x4 map"),
    "on_wall": (_xml(units=_unit(x="2", y="2")), "blocked terrain cell"),
    "same_cell": (_xml(units=_UNITS + _unit(x="1", y="1")), "two units on one cell \\(also unit 1\\)"),
    "repeated_id": (_xml(units=_UNITS + _unit(ID="2")), "repeated unit ID 2"),
    "negative_resources": (_xml(units=_unit(resources="-3")), "negative resources=-3"),
    "zero_hp": (_xml(units=_unit(hitpoints="0")), "hitpoints=0, must be positive"),
    "negative_hp": (_xml(units=_unit(hitpoints="-2")), "hitpoints=-2, must be positive"),
    "hp_int16": (_xml(units=_unit(hitpoints="40000")), "hitpoints=40000 does not fit int16"),
    "owner_range": (_xml(units=_unit(player="2")), "player=2, must be -1 \\(neutral\\), 0 or 1"),
    "owned_resource": (_xml(units=_unit(type="Resource", player="0")), "a Resource must have player=-1"),
    "neutral_worker": (_xml(units=_unit(player="-1")), "a Worker must belong to player 0 or 1"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed(tmp_path, case):
    text, problem = BAD[case]
    f = tmp_path / f"{case}.xml"
    f.write_text(text)
    with pytest.raises(MapError, match=f"map {re.escape(str(f))}: .*{problem}"):
        parse_map(f)
    with pytest.raises(MapError, match=problem):
        load_map(f)


def test_unreadable(tmp_path):
    d = tmp_path / "adir.xml"
    d.mkdir()
    with pytest.raises(MapError, match=f"map {re.escape(str(d))}: cannot read the file"):
        parse_map(d)
    with pytest.raises(MapError, match="missing.xml: cannot read"):
        parse_map(tmp_path / "missing.xml")


# ---------------------------------------------------------------------------------------------
# Against Java's loader


@pytest.mark.java
def test_parse_matches_java_loader():
    try:
        from jaxrts.validation.java import start_jvm
        start_jvm()
    except Exception as e:
        pytest.skip(f"Java oracle unavailable: {e}")
    from rts import PhysicalGameState
    from rts.units import UnitTypeTable

    utt = UnitTypeTable()
    for rel in BENCHMARK_MAPS:
        path = resolve_map_path(rel)
        spec = parse_map(path)
        pgs = PhysicalGameState.load(str(path), utt)
        assert (pgs.getWidth(), pgs.getHeight()) == (spec.width, spec.height)
        terrain = np.array([[pgs.getTerrain(x, y) for x in range(spec.width)]
                            for y in range(spec.height)])
        np.testing.assert_array_equal(terrain, spec.terrain)
        assert tuple(int(pgs.getPlayer(i).getResources()) for i in (0, 1)) == spec.player_resources
        java_units = [(int(u.getID()), str(u.getType().name), int(u.getPlayer()), int(u.getX()),
                       int(u.getY()), int(u.getHitPoints()), int(u.getResources()))
                      for u in pgs.getUnits()]
        ours = [(u.id, u.type_name, u.owner, u.x, u.y, u.hp, u.resources) for u in spec.units]
        assert java_units == ours, rel


def test_unit_type_tables_v1_and_v2_differ_where_java_does():
    """spec §2.3/§2.4: v2 (competition) shortens Base and Barracks production and makes Heavy
    tougher; everything else is v1's. v3 (random damage) is refused."""
    from jaxrts.env.units import BARRACKS, BASE, HEAVY, WORKER, unit_type_table

    v1, v2 = unit_type_table(1), unit_type_table(2)
    assert (int(v1.produce_time[BASE]), int(v2.produce_time[BASE])) == (250, 200)
    assert (int(v1.produce_time[BARRACKS]), int(v2.produce_time[BARRACKS])) == (200, 100)
    assert [int(t.move_time[HEAVY]) for t in (v1, v2)] == [12, 10]
    assert [int(t.hp[HEAVY]) for t in (v1, v2)] == [4, 8]
    assert [int(t.cost[HEAVY]) for t in (v1, v2)] == [2, 3]
    changed = {"produce_time", "move_time", "hp", "cost"}
    for field in v1.__dataclass_fields__:
        a, b = np.asarray(getattr(v1, field)), np.asarray(getattr(v2, field))
        if field not in changed:
            np.testing.assert_array_equal(a, b, err_msg=field)
    assert int(v1.harvest_time[WORKER]) == 20 and int(v1.move_time[BASE]) == 10  # defaults kept
    with pytest.raises(ValueError, match="version"):
        unit_type_table(3)

"""The JAX A* against Java's `ai.abstraction.pathfinding.AStarPathFinding` (gym-microrts 0.6.0).

Random boards (3..16 wide and high, up to 40 % walls), blocking Resource units, random extra
ResourceUsage positions (the `ru` the abstraction layer passes), random start/target cells and
ranges 0..3. Java answers each case with `findPathToPositionInRange` (first-step direction, or
null) and `findDistToPositionInRange`; all JAX cases run in one vmapped, jitted call on a board
padded to 16x16 (so padding is exercised too). Every case must agree on both answers.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.agents.pathfinding import astar_board

PAD = (16, 16)


def _cases(n: int, seed: int):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        w, h = int(rng.integers(3, 17)), int(rng.integers(3, 17))
        walls = rng.random((h, w)) < rng.uniform(0.0, 0.4)
        res = (rng.random((h, w)) < rng.uniform(0.0, 0.15)) & ~walls
        ru = (rng.random((h, w)) < rng.uniform(0.0, 0.1)) & ~walls
        sx, sy = int(rng.integers(w)), int(rng.integers(h))
        walls[sy, sx] = False
        res[sy, sx] = False
        if rng.random() < 0.5:  # targets are usually units (occupied cells)
            tx, ty = int(rng.integers(w)), int(rng.integers(h))
        else:
            tx, ty = sx + int(rng.integers(-4, 5)), sy + int(rng.integers(-4, 5))
            tx, ty = int(np.clip(tx, 0, w - 1)), int(np.clip(ty, 0, h - 1))
        out.append(dict(w=w, h=h, walls=walls, res=res, ru=ru, sx=sx, sy=sy, tx=tx, ty=ty,
                        r=int(rng.integers(0, 4))))
    return out


def _java_answers(J, cases):
    import jpype

    C = jpype.JClass
    PGS, GS, Unit, RU = (C("rts.PhysicalGameState"), C("rts.GameState"), C("rts.units.Unit"),
                         C("rts.ResourceUsage"))
    AStar = C("ai.abstraction.pathfinding.AStarPathFinding")
    Integer = C("java.lang.Integer")
    utt = J.UnitTypeTable()
    worker, resource = utt.getUnitType("Worker"), utt.getUnitType("Resource")
    dirs, dists = [], []
    for c in cases:
        w, h = c["w"], c["h"]
        pgs = PGS(w, h)
        pgs.setTerrain(J.JArray(J.JInt)(c["walls"].astype(np.int32).reshape(-1).tolist()))
        pgs.unitPositionCache = J.JArray(J.JInt)(w * h)
        pgs.addPlayer(J.Player(0, 0))
        pgs.addPlayer(J.Player(1, 0))
        u = Unit(0, worker, c["sx"], c["sy"], 0)
        pgs.addUnit(u)
        for y, x in zip(*np.nonzero(c["res"])):
            pgs.addUnit(Unit(-1, resource, int(x), int(y), 5))
        gs = GS(pgs, utt)
        ru = RU()
        for y, x in zip(*np.nonzero(c["ru"])):
            ru.getPositionsUsed().add(Integer(int(x + y * w)))
        pf = AStar()  # one per board shape: [J] reuses buffers sized by the first map
        ua = pf.findPathToPositionInRange(u, c["tx"] + c["ty"] * w, c["r"], gs, ru)
        dirs.append(-1 if ua is None else int(ua.getDirection()))
        dists.append(int(AStar().findDistToPositionInRange(u, c["tx"] + c["ty"] * w, c["r"],
                                                           gs, ru)))
    return np.array(dirs), np.array(dists)


def _jax_answers(cases):
    hp, wp = PAD
    blocked = np.ones((len(cases), hp, wp), bool)
    for i, c in enumerate(cases):
        blocked[i, :c["h"], :c["w"]] = c["walls"] | c["res"] | c["ru"]
    cols = {k: jnp.asarray(np.array([c[k] for c in cases], np.int32))
            for k in ("w", "h", "sx", "sy", "tx", "ty", "r")}
    fn = jax.jit(jax.vmap(lambda w, h, b, sx, sy, tx, ty, r: astar_board(
        w, h, PAD, b, sx, sy, tx, ty, r)))
    d, dist = fn(cols["w"], cols["h"], jnp.asarray(blocked.reshape(len(cases), -1)),
                 cols["sx"], cols["sy"], cols["tx"], cols["ty"], cols["r"])
    return np.asarray(d), np.asarray(dist)


def _compare(cases, java, jax_):
    (jd, jdist), (xd, xdist) = java, jax_
    bad = np.nonzero((jd != xd) | (jdist != xdist))[0]
    if len(bad):
        i = int(bad[0])
        c = cases[i]
        raise AssertionError(
            f"{len(bad)}/{len(cases)} cases differ; first: case {i} {c['w']}x{c['h']} start="
            f"({c['sx']},{c['sy']}) target=({c['tx']},{c['ty']}) range={c['r']}: java dir="
            f"{jd[i]} dist={jdist[i]}, jax dir={xd[i]} dist={xdist[i]}")


@pytest.mark.java
@pytest.mark.usefixtures("java")
def test_astar_matches_java(java):
    cases = _cases(3000, seed=0)
    java_ans = _java_answers(java, cases)
    _compare(cases, java_ans, _jax_answers(cases))
    # The sample covers every outcome: each first-step direction, "already in range", "no path".
    assert set(np.unique(java_ans[0])) == {-1, 0, 1, 2, 3}
    assert (java_ans[1] == 0).any() and (java_ans[1] == -1).any() and (java_ans[1] > 5).any()


@pytest.mark.slow
@pytest.mark.java
@pytest.mark.usefixtures("java")
def test_astar_matches_java_many(java):
    cases = _cases(20000, seed=1)
    _compare(cases, _java_answers(java, cases), _jax_answers(cases))


def test_astar_tie_break_prefers_last_inserted():
    """Spec §2 example: a worker at (1,1) going next to (0,0) moves LEFT (inserted after UP)."""
    blocked = np.zeros((4, 4), bool)
    blocked[0, 0] = True  # the resource
    blocked[1, 2] = True  # the base
    d, dist = astar_board(4, 4, (4, 4), jnp.asarray(blocked.reshape(-1)), 1, 1, 0, 0, 1)
    assert (int(d), int(dist)) == (3, 1)
    # Already in range: no step, distance 0; walled in: no path.
    d, dist = astar_board(4, 4, (4, 4), jnp.asarray(blocked.reshape(-1)), 1, 0, 0, 0, 1)
    assert (int(d), int(dist)) == (-1, 0)
    walls = np.zeros((4, 4), bool)
    walls[:, 2] = True
    d, dist = astar_board(4, 4, (4, 4), jnp.asarray(walls.reshape(-1)), 0, 0, 3, 3, 0)
    assert (int(d), int(dist)) == (-1, -1)

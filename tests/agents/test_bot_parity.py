"""Trace parity of the deterministic bots: whole games played by the JAX bots in the JAX engine
equal the Java bots in the Java engine (gym-microrts 0.6.0), cycle for cycle.

Each pairing is played once in Java (`tests.Experimenter`'s loop through `JavaGame.step_bots`,
to game over or the Table 6.1 cap) and all pairings of a map are played by JAX in one compiled,
batched call (`runner.play_games` with one `BotSpec` per game, `record=True`). Every cycle is
compared through fingerprints of exactly what the oracle reports: both bots' action lists
(`player_action_entries`: unit position, type, parameter, produced type, target, in list order)
and the complete canonical state after the cycle (`JavaGame.canonical()`: time, resources, units
in list order with hp/resources/pending action, assignment insertion order). Game length and
winner must agree too. When a fingerprint differs, the pairing is replayed cycle by cycle and the
failure names the cycle and the differing entry or state field (`compare.assert_same_game`).

CI: every ordered pair of the ten deterministic bots on basesWorkers8x8A, and a fixed sample of
pairs on basesWorkers16x16A, TwoBasesBarracks16x16 and NoWhereToRun9x8. `-m slow`: every ordered
pair on all four maps.
"""

from __future__ import annotations

import concurrent.futures
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.agents import abstraction, registry, runner
from jaxrts.agents.rush import BotSpec, scripted_policy
from jaxrts.env import game
from jaxrts.env.maps import load_map

try:
    from tests.env.diff_harness import java_map_path
except ModuleNotFoundError as e:  # plain `pytest` without the `tests` package on the path
    if e.name not in ("tests", "tests.env"):
        raise
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "env"))
    from diff_harness import java_map_path  # type: ignore[no-redef]

pytestmark = [pytest.mark.java, pytest.mark.usefixtures("java")]

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
MAP16 = "maps/16x16/basesWorkers16x16A.xml"
BARRACKS16 = "maps/16x16/TwoBasesBarracks16x16.xml"
NOWHERE = "maps/NoWhereToRun9x8.xml"
NAMES = list(registry.DETERMINISTIC)
ALL_PAIRS = [(a, b) for a in NAMES for b in NAMES]
# A fixed sample for the bigger maps: every bot on each side at least once, the rush mirror
# matches and the spec's suggested pairs (LightRush vs WorkerRush, HeavyRush vs RangedRush).
SAMPLE_PAIRS = [
    ("LightRush", "WorkerRush"), ("WorkerRush", "LightRush"), ("HeavyRush", "RangedRush"),
    ("RangedRush", "HeavyRush"), ("WorkerRush", "WorkerRush"), ("LightRush", "LightRush"),
    ("WorkerDefense", "LightDefense"), ("HeavyDefense", "RangedDefense"),
    ("RangedDefense", "WorkerRushPlusPlus"), ("WorkerRushPlusPlus", "HeavyRush"),
    ("PassiveAI", "RangedRush"), ("LightDefense", "PassiveAI"),
]

# ------------------------------------------------------------------------------------------------
# The same fingerprints as `runner.entries_fingerprint` / `runner.state_fingerprint`, from Java.

_M, _Q = np.uint32(runner._M), np.uint32(runner._Q)


def _poly(vals, mult) -> np.uint32:
    vals = np.asarray(vals, np.int64).astype(np.uint32)
    if vals.size == 0:
        return np.uint32(0)
    powers = np.cumprod(np.full(vals.shape[-1], mult, np.uint32), dtype=np.uint32)
    return np.sum(vals * powers, axis=-1, dtype=np.uint32)


_MASK = 0xFFFFFFFF
_POWERS: dict = {}


def _powers(mult: int, k: int) -> list:
    """mult^1 .. mult^k mod 2^32 (cached, grown on demand)."""
    p = _POWERS.setdefault(mult, [])
    while len(p) < k:
        p.append((p[-1] if p else 1) * mult & _MASK)
    return p


def _poly_py(vals, mult: int) -> int:
    """`_poly` of one row in plain Python: the Java side hashes a dozen small rows per cycle,
    where numpy's per-call overhead costs more than the arithmetic (this runs for every cycle
    of every Java game, in the thread that competes with the JAX batch)."""
    return sum((v & _MASK) * p for v, p in zip(vals, _powers(mult, len(vals)))) & _MASK


def java_entries_fp(entries) -> int:
    """`runner.entries_fingerprint` of a Java entry list."""
    return _poly_py([_poly_py(e, int(_M)) + 1 & _MASK for e in entries], int(_Q))


def java_state_fp(c: dict) -> int:
    """`runner.state_fingerprint` of a `JavaGame.canonical()` snapshot."""
    m, q = int(_M), int(_Q)
    rows = []
    for u in c["units"]:
        a = u["action"]
        row = [u["type"], u["owner"], u["x"], u["y"], u["hp"], u["resources"]]
        if a is None:
            row += [0, -1, -1, -1, -1, -1, -1, -1]
        else:
            row += [1, a["type"], a["param"], a["produce_type"], a["target_x"], a["target_y"],
                    a["start"], a["duration"]]
        rows.append(_poly_py(row, m) + 1 & _MASK)
    units_h = _poly_py(rows, q)
    assign_h = _poly_py([o + 1 for o in c["assignment_order"]], q)
    head = _poly_py([c["time"], c["resources"][0], c["resources"][1], len(c["units"])], m)
    return _poly_py([head, units_h, assign_h], q)


def java_bot(name, utt):
    import jpype

    cls = jpype.JClass(registry.get_bot(name).java_class)
    return cls() if name == "PassiveAI" else cls(utt)


def play_java(map_path: str, bot0: str, bot1: str, cap: int):
    """One Java game: `(fingerprints (T, 3), cycles, winner)`."""
    from jaxrts.validation import oracle

    g = oracle.JavaGame(java_map_path(map_path))
    b0, b1 = java_bot(bot0, g.utt), java_bot(bot1, g.utt)
    fps = []
    while not g.gameover() and g.time < cap:
        e0, e1 = g.step_bots(b0, b1)
        fps.append((java_entries_fp(e0), java_entries_fp(e1), java_state_fp(g.canonical())))
    return np.array(fps, np.uint64).astype(np.uint32).reshape(-1, 3), g.time, g.winner()


# ------------------------------------------------------------------------------------------------
# JAX side

@functools.lru_cache(maxsize=None)
def _params(map_path):
    return load_map(map_path)


def _specs(names):
    specs = [registry.get_bot(n).spec for n in names]
    return jax.tree.map(lambda *a: jnp.stack(a), *specs)


@functools.partial(jax.jit, static_argnames=("num_envs", "cap"))
def _play_jax(params, spec0, spec1, num_envs, cap):
    return runner.play_games(params, spec0, spec1, num_envs, max_cycles=cap, record=True)


@jax.jit
def _one_cycle(params, state, bs0, bs1, spec0, spec1):
    a0, bs0 = scripted_policy(spec0, None, params, state, bs0, 0)
    a1, bs1 = scripted_policy(spec1, None, params, state, bs1, 1)
    new, _ = game.step(params, state, a0, a1)
    return a0, a1, new, bs0, bs1


def _entries(actions, state):
    """`player_action_entries` of a JAX list on the pre-step `state`."""
    out = []
    u = np.asarray(actions.unit)
    f = {k: np.asarray(getattr(actions, k)) for k in (
        "action_type", "direction", "produce_type", "target_x", "target_y", "duration")}
    xs, ys = np.asarray(state.x), np.asarray(state.y)
    for i in np.nonzero(u >= 0)[0]:
        t = int(f["action_type"][i])
        param = (int(f["duration"][i]) if t == 0 else -1 if t == 5 else int(f["direction"][i]))
        out.append((int(xs[u[i]]), int(ys[u[i]]), t, param,
                    int(f["produce_type"][i]) if t == 4 else -1,
                    int(f["target_x"][i]) if t == 5 else -1,
                    int(f["target_y"][i]) if t == 5 else -1))
    return out


def explain(map_path: str, bot0: str, bot1: str, cap: int) -> str:
    """Replay one pairing cycle by cycle and describe the first difference."""
    from jaxrts.validation import compare, oracle

    params = _params(map_path)
    g = oracle.JavaGame(java_map_path(map_path))
    b0, b1 = java_bot(bot0, g.utt), java_bot(bot1, g.utt)
    s0, s1 = registry.get_bot(bot0).spec, registry.get_bot(bot1).spec
    state = game.init(params)
    bs0 = bs1 = abstraction.init_bot_state(params)
    while not g.gameover() and g.time < cap:
        t = g.time
        a0, a1, new, bs0, bs1 = _one_cycle(params, state, bs0, bs1, s0, s1)
        e0, e1 = g.step_bots(b0, b1)
        for p, (java, jx) in enumerate(((e0, _entries(a0, state)), (e1, _entries(a1, state)))):
            if java != jx:
                return f"cycle {t}: player {p} action list: java={java} jax={jx}"
        state = new
        try:
            compare.assert_same_game(g, state, params)
        except AssertionError as e:
            return f"state after cycle {t}: {e}"
    return "no difference on replay"


def check_map(map_path: str, pairs):
    """All `pairs` on `map_path`: the JAX batch (compile and run) goes to a worker thread, where
    XLA works without the GIL, while this thread plays the Java games one by one through JPype;
    the two halves take comparable time, so overlapping them nearly halves the test's wall time."""
    params = _params(map_path)
    cap = int(params.max_cycles)
    names0, names1 = [a for a, _ in pairs], [b for _, b in pairs]
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        jax_future = pool.submit(lambda: jax.device_get(
            _play_jax(params, _specs(names0), _specs(names1), len(pairs), cap)))
        java = [play_java(map_path, a, b, cap) for a, b in pairs]
        res = jax_future.result()
    jfp = np.asarray(res.fingerprints)
    cycles, winner = np.asarray(res.cycles), np.asarray(res.winner)
    failures, lengths = [], []
    for i, (a, b) in enumerate(pairs):
        fps, jcycles, jwinner = java[i]
        lengths.append(jcycles)
        t = len(fps)
        diff = np.nonzero(np.any(jfp[i, :t] != fps, axis=1))[0]
        label = f"{a} vs {b} on {map_path}"
        if len(diff):
            failures.append(f"{label}: first differing cycle {int(diff[0])} "
                            f"({['p0 list', 'p1 list', 'state'][int(np.argmax(jfp[i, diff[0]] != fps[diff[0]]))]}); "
                            f"{explain(map_path, a, b, cap)}")
        elif (int(cycles[i]), int(winner[i])) != (jcycles, jwinner):
            failures.append(f"{label}: (length, winner) java=({jcycles}, {jwinner}) "
                            f"jax=({int(cycles[i])}, {int(winner[i])})")
    assert not failures, "\n".join(failures)
    return lengths


def test_python_poly_equals_numpy_poly():
    """The plain-Python row hash the Java side uses equals the numpy definition (`_poly`, the
    same formula as `runner._poly`), negative values and wrap-around included."""
    rng = np.random.default_rng(0)
    for k in (0, 1, 7, 14, 40):
        for _ in range(20):
            vals = rng.integers(-5, 2**31, k)
            for mult in (_M, _Q):
                assert _poly_py([int(v) for v in vals], int(mult)) == int(_poly(vals, mult))


def test_fingerprints_see_every_field():
    """The Java-side fingerprints change with any field of an entry or of the state, and with
    the order of list entries, units and assignments (what the comparison relies on)."""
    e = [(1, 2, 1, 3, -1, -1, -1), (4, 5, 0, 10, -1, -1, -1)]
    base = java_entries_fp(e)
    assert java_entries_fp(e[::-1]) != base
    for k in range(7):
        e2 = [list(x) for x in e]
        e2[1][k] += 1
        assert java_entries_fp([tuple(x) for x in e2]) != base
    act = {"type": 1, "param": 2, "produce_type": -1, "target_x": -1, "target_y": -1,
           "start": 3, "duration": 10}
    c = {"time": 5, "resources": [1, 2], "units": [
        {"type": 3, "owner": 0, "x": 1, "y": 1, "hp": 1, "resources": 0, "action": dict(act)},
        {"type": 1, "owner": 1, "x": 5, "y": 5, "hp": 10, "resources": 0, "action": None}],
        "assignment_order": [0]}
    ref = java_state_fp(c)
    import copy

    for path in (("time",), ("resources", 1), ("units", 0, "hp"), ("units", 1, "x"),
                 ("units", 0, "action", "start"), ("units", 0, "action", "param")):
        c2 = copy.deepcopy(c)
        node = c2
        for p in path[:-1]:
            node = node[p]
        node[path[-1]] += 1
        assert java_state_fp(c2) != ref, path
    c2 = copy.deepcopy(c)
    c2["units"] = c2["units"][::-1]
    assert java_state_fp(c2) != ref


def test_jax_fingerprints_equal_java_on_initial_state():
    """JAX's state fingerprint of a state built from a Java state equals the Java fingerprint
    (the two hash implementations agree), also with pending assignments."""
    from jaxrts.validation import oracle

    params = _params(MAP8)
    g = oracle.JavaGame(java_map_path(MAP8))
    b0, b1 = java_bot("WorkerRush", g.utt), java_bot("LightRush", g.utt)
    for _ in range(7):
        g.step_bots(b0, b1)
    state = g.to_jax_state(params)
    canon = g.canonical()
    assert canon["assignment_order"], "the probe state should hold pending assignments"
    assert int(runner.state_fingerprint(state)) == int(java_state_fp(canon))


def test_all_pairs_basesWorkers8x8A():
    lengths = check_map(MAP8, ALL_PAIRS)
    print("8x8 lengths", lengths)


@pytest.mark.parametrize("map_path", [MAP16, BARRACKS16, NOWHERE])
def test_sample_pairs(map_path):
    lengths = check_map(map_path, SAMPLE_PAIRS)
    print(map_path, "lengths", lengths)


@pytest.mark.slow
@pytest.mark.parametrize("map_path", [MAP16, BARRACKS16, NOWHERE])
def test_all_pairs_slow(map_path):
    check_map(map_path, ALL_PAIRS)

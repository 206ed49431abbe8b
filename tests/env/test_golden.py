"""Golden scenarios of the spec (§13, S1–S18; S10, S12 and S17 are observation/env-layer
scenarios and are left out by design), each played on a tiny hand-made map of `maps/test/` in
BOTH engines.

Every test

- builds the scenario in the Java 0.6.0 engine through the oracle (self-play: `JNIAI.getAction`
  decode + `issueSafe` for player 0, then player 1, then `cycle()`; bot env: the agent's rows plus a
  bot `PlayerAction` built in Java from explicit `UnitAction`s, issued after the agent's as
  `JNIGridnetClient.gameStep` does; S11 drives `tests.JNIGridnetVecClient` itself) and in the JAX
  engine (`game.step`, bot actions as an `ActionList`);
- compares the full canonical state with Java's after every cycle (`compare.assert_same_game`) and
  the `StepInfo` issued actions with the Java `PlayerAction`s after `issueSafe` (what the reward
  trace sees);
- asserts the spec's observed result explicitly on the JAX state and `StepInfo`, so a broken engine
  fails even if the oracle changed.

`game.step` is jitted once (one map shape, 7x7, for every scenario; one trace per action kind).
"""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

pytest.importorskip("jpype", reason="the Java oracle needs jpype1")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from jaxrts.env import game, rules  # noqa: E402
from jaxrts.env.maps import MAPS_DIR, load_map  # noqa: E402
from jaxrts.env.state import (ATTACK, HARVEST, MOVE, NONE, PRODUCE, RETURN,  # noqa: E402
                              ActionList, AgentRows)
from jaxrts.env.units import BASE, HEAVY, LIGHT, RANGED, RESOURCE, WORKER  # noqa: E402
from jaxrts.validation import compare, oracle  # noqa: E402
from jaxrts.validation.java import OracleUnavailable, start_jvm  # noqa: E402

pytestmark = pytest.mark.java

UP, RIGHT, DOWN, LEFT = range(4)
TEST_MAPS = MAPS_DIR / "test"
BOT_CAPACITY = 4  # one ActionList shape for every bot scenario: one trace of the jitted step
# Java mask layout (79 per cell, `JavaGame.masks`): source bit, then gym's 78.
M_SOURCE, M_TYPE, M_MOVE, M_PRODUCE_DIR, M_PRODUCE_TYPE, M_ATTACK = 0, 1, 7, 19, 23, 30

_STEP = jax.jit(game.step)


@pytest.fixture(scope="module")
def jvm():
    """The oracle's Java classes; skips the module where the oracle cannot run."""
    try:
        start_jvm()
        return oracle.java_classes()
    except OracleUnavailable as e:
        pytest.skip(str(e))


# -------------------------------------------------------------------------------------------------
# GridNet rows and bot entries

def move(d):
    return [MOVE, d, 0, 0, 0, 0, 0]


def harvest(d):
    return [HARVEST, 0, d, 0, 0, 0, 0]


def ret(d):
    return [RETURN, 0, 0, d, 0, 0, 0]


def produce(d, utype):
    return [PRODUCE, 0, 0, 0, d, utype, 0]


def attack(dx, dy):
    return [ATTACK, 0, 0, 0, 0, 0, (3 + dy) * 7 + (3 + dx)]


def noop():
    return [NONE, 0, 0, 0, 0, 0, 0]


def bot_move(x, y, d):
    """A bot entry in `oracle.player_action_entries` form: (x, y, type, parameter, unit type,
    target x, target y)."""
    return (x, y, MOVE, d, -1, -1, -1)


@contextlib.contextmanager
def java_stderr(J):
    """Capture Java's `System.err` (as text in the yielded list) while the block runs."""
    baos = J.jpype.JClass("java.io.ByteArrayOutputStream")()
    old = J.System.err
    J.System.setErr(J.jpype.JClass("java.io.PrintStream")(baos, True))
    out = []
    try:
        yield out
    finally:
        J.System.setErr(old)
        out.append(str(baos.toString()))


# -------------------------------------------------------------------------------------------------

class Scenario:
    """One map played step by step in the Java oracle and the JAX engine, compared every cycle."""

    def __init__(self, name: str, max_cycles: int | None = None):
        self.path = TEST_MAPS / f"{name}.xml"
        self.params = load_map(self.path, max_cycles=max_cycles)
        self.W = int(self.params.width)
        self.H = int(self.params.height)
        self.Wp = self.params.padded_width
        self.state = game.init(self.params)
        self.java = oracle.JavaGame(str(self.path))
        self.info = None
        self.stderr = ""
        self.check()

    # -- inspection (JAX side) --------------------------------------------------------------------
    @property
    def time(self) -> int:
        return int(self.state.time)

    def check(self):
        compare.assert_same_game(self.java, self.state, self.params)

    def slot(self, x, y) -> int:
        s = int(np.asarray(self.state.occupancy)[y * self.Wp + x])
        assert s >= 0, f"no JAX unit at ({x}, {y}) at t={self.time}"
        return s

    def units(self):
        return compare.canonical_from_jax(self.state, self.params)["units"]

    def at(self, x, y):
        """The JAX unit on (x, y) as a canonical dict (`action` None when idle), or None."""
        hits = [u for u in self.units() if (u["x"], u["y"]) == (x, y)]
        assert len(hits) <= 1
        return hits[0] if hits else None

    def action(self, x, y):
        return self.at(x, y)["action"]

    def wait(self, x, y):
        """(type, duration) of the pending action of the unit on (x, y)."""
        a = self.action(x, y)
        return None if a is None else (a["type"], a["duration"])

    def issued(self, s) -> int:
        return int(np.asarray(self.info.issued_type)[s])

    def flag(self, name, s) -> bool:
        return bool(np.asarray(getattr(self.info, name))[s])

    def cell(self, x, y) -> int:
        return y * self.W + x

    # -- actions ----------------------------------------------------------------------------------
    def rows(self, orders) -> np.ndarray:
        r = np.zeros((self.H * self.W, 7), np.int32)
        for (x, y), row in (orders or {}).items():
            r[self.cell(x, y)] = row
        return r

    def action_list(self, entries) -> ActionList:
        cols = {k: np.zeros(BOT_CAPACITY, np.int32) for k in (
            "action_type", "direction", "produce_type", "target_x", "target_y", "duration")}
        unit = np.full(BOT_CAPACITY, -1, np.int32)
        for i, (x, y, t, param, ptype, tx, ty) in enumerate(entries):
            unit[i] = self.slot(x, y)
            cols["action_type"][i] = t
            if t == NONE:
                cols["duration"][i] = param
            elif t == ATTACK:
                cols["target_x"][i], cols["target_y"][i] = tx, ty
            else:
                cols["direction"][i] = param
                if t == PRODUCE:
                    cols["produce_type"][i] = ptype
        return ActionList(unit=jnp.asarray(unit), **{k: jnp.asarray(v) for k, v in cols.items()})

    def java_player_action(self, entries):
        """The bot's `rts.PlayerAction`, built from `UnitAction`s on the pre-issue board."""
        J = self.java.J
        types = list(self.java.utt.getUnitTypes())
        pa = J.PlayerAction()
        for x, y, t, param, ptype, tx, ty in entries:
            u = self.java.pgs.getUnitAt(x, y)
            assert u is not None, f"no Java unit at ({x}, {y})"
            if t == PRODUCE:
                ua = J.UnitAction(t, param, types[ptype])
            elif t == ATTACK:
                ua = J.UnitAction(t, tx, ty)
            else:
                ua = J.UnitAction(t, param)
            pa.addUnitAction(u, ua)
        return pa

    # -- one env step -----------------------------------------------------------------------------
    def step(self, p0=None, p1=None, bot=None):
        """One env step. `p0`/`p1`: {(x, y): row} for the agents (missing cells send a zero row,
        i.e. NONE); `bot`: a list of bot entries for player 1 instead of `p1` (bot env)."""
        j = self.java
        rows0 = self.rows(p0)
        occ = np.asarray(self.state.occupancy)
        with java_stderr(j.J) as err:
            pa0 = j.agent_action(0, rows0)
            if bot is None:
                rows1 = self.rows(p1)
                j.issue(pa0)
                pa1 = j.agent_action(1, rows1)  # decoded after player 0 was issued
                j.issue(pa1)
                a1 = AgentRows(jnp.asarray(rows1))
            else:
                assert p1 is None
                pa1 = self.java_player_action(bot)  # chosen on the pre-issue board
                a1 = self.action_list(bot)
                j.issue(pa0)
                j.issue(pa1)
            traced = oracle.player_action_entries(pa0) + oracle.player_action_entries(pa1)
            j.cycle()
        self.stderr = err[0]
        self.state, self.info = _STEP(self.params, self.state, AgentRows(jnp.asarray(rows0)), a1)
        self._check_trace(traced, occ)
        self.check()
        return self.info

    def _check_trace(self, traced, occ):
        """`StepInfo.issued_*` against Java's `PlayerAction`s after `issueSafe` (the reward
        trace's view: invalid rows as NONE, CANCEL_BOTH victims as issued)."""
        n = self.params.num_slots
        want = {k: np.full(n, -1) for k in ("type", "ptype", "tx", "ty")}
        for x, y, t, param, ptype, tx, ty in traced:
            s = int(occ[y * self.Wp + x])
            assert s >= 0
            want["type"][s] = t
            want["ptype"][s] = ptype if t == PRODUCE else -1
            if t == ATTACK:
                want["tx"][s], want["ty"][s] = tx, ty
        got = {"type": self.info.issued_type, "ptype": self.info.issued_produce_type,
               "tx": self.info.issued_target_x, "ty": self.info.issued_target_y}
        for k in want:
            np.testing.assert_array_equal(np.asarray(got[k]), want[k],
                                          err_msg=f"t={self.time}: StepInfo issued {k}")

    def run_until(self, time, p0=None, p1=None, bot=None):
        """Step with the same orders (default: none) until the game time reaches `time`."""
        while self.time < time:
            self.step(p0, p1, bot)


# -------------------------------------------------------------------------------------------------
# S1: harvest, return, produce timing

def test_s1_harvest_return_produce_timing(jvm):
    sc = Scenario("s1_harvest")
    worker, base, enemy = sc.slot(1, 0), sc.slot(1, 1), sc.slot(5, 5)
    gather, produced_workers = {}, {}

    def record(t):
        own = np.asarray(sc.state.owner) == 0
        typ = np.asarray(sc.info.issued_type)
        gather[t] = int(np.sum(own & ((typ == HARVEST) | (typ == RETURN))))
        produced_workers[t] = int(np.sum(own & (typ == PRODUCE) & (
            np.asarray(sc.info.issued_produce_type) == WORKER)))

    # Step 0: harvest (20), Base produces a Worker (50), the enemy Worker moves (10).
    sc.step({(1, 0): harvest(LEFT), (1, 1): produce(RIGHT, WORKER)}, {(5, 5): move(UP)})
    record(0)
    assert sc.issued(worker) == HARVEST and sc.issued(base) == PRODUCE
    assert int(sc.info.issued_produce_type[base]) == WORKER and sc.issued(enemy) == MOVE
    assert sc.wait(1, 0) == (HARVEST, 20) and sc.wait(1, 1) == (PRODUCE, 50)
    while sc.time < 80:
        t = sc.time
        if t == 20:
            sc.step({(1, 0): ret(DOWN)})
        elif t == 30:
            sc.step({(1, 0): harvest(LEFT)})
        elif t == 50:
            sc.step({(1, 0): ret(DOWN)})
        elif t == 60:
            sc.step({(1, 0): harvest(LEFT)})  # the resource is gone: NONE(harvestTime 20)
            assert sc.issued(worker) == NONE and sc.flag("invalid", worker)
            assert sc.wait(1, 0) == (NONE, 20)
        else:
            sc.step()
        record(t)
        # The enemy move is visible after step 9 (t=10), not before.
        if sc.time == 9:
            assert sc.at(5, 5) is not None and sc.at(5, 4) is None
        if sc.time == 10:
            assert sc.at(5, 5) is None and sc.at(5, 4)["action"] is None
        if sc.time == 19:
            assert sc.at(1, 0)["resources"] == 0
        if sc.time == 20:  # load 1 after step 19
            assert sc.at(1, 0)["resources"] == 1 and sc.at(0, 0)["resources"] == 1
            assert sc.at(1, 0)["action"] is None
        if sc.time == 29:
            assert sc.state.player_resources.tolist() == [5, 5]
        if sc.time == 30:  # +1 after step 29
            assert sc.state.player_resources.tolist() == [6, 5] and sc.at(1, 0)["resources"] == 0
        if sc.time == 49:
            assert sc.at(2, 1) is None and sc.at(0, 0) is not None
        if sc.time == 50:  # new Worker, cost paid; the second harvest emptied the resource
            new = sc.at(2, 1)
            assert (new["type"], new["owner"], new["hp"], new["resources"]) == (WORKER, 0, 1, 0)
            assert sc.units()[-1] == new  # appended to the unit list
            assert sc.state.player_resources.tolist() == [5, 5]
            assert sc.at(0, 0) is None and sc.at(1, 0)["resources"] == 1
        if sc.time == 60:
            assert sc.state.player_resources.tolist() == [6, 5] and sc.at(1, 0)["resources"] == 0
        if sc.time == 79:
            assert sc.wait(1, 0) == (NONE, 20)
    assert sc.at(1, 0)["action"] is None  # the NONE(20) of step 60 ended at t=80
    assert {t: c for t, c in gather.items() if c} == {0: 1, 20: 1, 30: 1, 50: 1}
    assert {t: c for t, c in produced_workers.items() if c} == {0: 1}


# -------------------------------------------------------------------------------------------------
# S2: self-play, player 0 wins a same-cycle move conflict

def test_s2_selfplay_player0_wins_conflict(jvm):
    sc = Scenario("s2_selfplay_conflict")
    a, b = sc.slot(2, 3), sc.slot(4, 3)
    sc.step({(2, 3): move(RIGHT)}, {(4, 3): move(LEFT)})
    assert sc.wait(2, 3) == (MOVE, 10)
    assert sc.action(4, 3) is None  # p1 idles: no assignment after the step
    assert sc.flag("dropped", b) and sc.issued(b) == NONE and not sc.flag("cancelled", b)
    assert sc.issued(a) == MOVE and not sc.flag("dropped", a)
    sc.run_until(10)
    assert sc.at(3, 3)["owner"] == 0 and sc.at(2, 3) is None and sc.at(4, 3)["owner"] == 1


# -------------------------------------------------------------------------------------------------
# S3: harvest race on a resource with 1 left

def test_s3_harvest_race_lower_cell_wins(jvm):
    sc = Scenario("s3_harvest_race")
    a, b = sc.slot(3, 2), sc.slot(3, 4)
    sc.step({(3, 2): harvest(DOWN), (3, 4): harvest(UP)})
    assert sc.issued(a) == HARVEST and sc.issued(b) == HARVEST  # ResourceGather = 2
    assert sc.wait(3, 2) == sc.wait(3, 4) == (HARVEST, 20)
    sc.run_until(19)
    assert sc.at(3, 3)["resources"] == 1
    sc.step()
    assert sc.at(3, 3) is None  # removed
    assert sc.at(3, 2)["resources"] == 1 and sc.at(3, 4)["resources"] == 0
    assert sc.action(3, 2) is None and sc.action(3, 4) is None


# -------------------------------------------------------------------------------------------------
# S4: mutual attack, both die at t=5

def test_s4_mutual_attack_both_removed(jvm):
    sc = Scenario("s4_mutual_attack")
    a, b = sc.slot(2, 3), sc.slot(3, 3)
    sc.step({(2, 3): attack(1, 0)}, {(3, 3): attack(-1, 0)})
    assert sc.issued(a) == sc.issued(b) == ATTACK
    assert (int(sc.info.issued_target_x[a]), int(sc.info.issued_target_y[a])) == (3, 3)
    assert (int(sc.info.issued_target_x[b]), int(sc.info.issued_target_y[b])) == (2, 3)
    assert sc.wait(2, 3) == sc.wait(3, 3) == (ATTACK, 5)
    sc.run_until(4)
    assert sc.at(2, 3)["hp"] == 1 and sc.at(3, 3)["hp"] == 1
    sc.step()
    assert sc.time == 5 and sc.at(2, 3) is None and sc.at(3, 3) is None
    assert not bool(sc.info.game_over)  # both Bases remain
    assert [u["type"] for u in sc.units()] == [BASE, BASE]


# -------------------------------------------------------------------------------------------------
# S5: bot env, CANCEL_BOTH and the third claimant

def test_s5_bot_cancel_both_third_wins(jvm):
    sc = Scenario("s5_cancel_both")
    agent, light, bw = sc.slot(2, 3), sc.slot(4, 3), sc.slot(3, 4)
    sc.step({(2, 3): move(RIGHT)}, bot=[bot_move(4, 3, LEFT), bot_move(3, 4, UP)])
    assert sc.wait(2, 3) == (NONE, 8) and sc.action(2, 3)["param"] == 8  # wait(8)
    assert sc.wait(4, 3) == (NONE, 8)
    assert sc.wait(3, 4) == (MOVE, 10)  # the bot Worker's move succeeds
    assert sc.flag("cancelled", agent) and sc.flag("cancelled", light)
    assert not sc.flag("cancelled", bw)
    # The trace keeps the cancelled actions as issued.
    assert sc.issued(agent) == sc.issued(light) == sc.issued(bw) == MOVE
    sc.run_until(7, bot=[])
    assert sc.wait(2, 3) == (NONE, 8) and sc.wait(4, 3) == (NONE, 8)
    sc.step(bot=[])
    assert sc.action(2, 3) is None and sc.action(4, 3) is None  # idle from t=8
    sc.run_until(10, bot=[])
    assert sc.at(3, 3)["type"] == WORKER and sc.at(3, 3)["owner"] == 1 and sc.at(3, 4) is None
    assert sc.at(2, 3)["owner"] == 0 and sc.at(4, 3)["type"] == LIGHT


# -------------------------------------------------------------------------------------------------
# S6: bot move into a cell reserved by an older agent move

def test_s6_bot_conflict_with_older_assignment(jvm):
    sc = Scenario("s6_older_conflict")
    light = sc.slot(4, 3)
    sc.step({(2, 3): move(RIGHT)}, bot=[])
    assert "Inconsistent actions" not in sc.stderr
    sc.step(bot=[bot_move(4, 3, LEFT)])
    assert "Inconsistent actions" in sc.stderr  # Java's message for the NONE(-1) branch
    assert sc.action(4, 3) is None  # the bot unit idles
    assert sc.flag("cancelled", light) and sc.issued(light) == NONE
    assert sc.wait(2, 3) == (MOVE, 10)
    sc.run_until(10, bot=[])
    assert sc.at(3, 3)["owner"] == 0 and sc.at(4, 3)["type"] == LIGHT


# -------------------------------------------------------------------------------------------------
# S7: the harvest that kills (0.6.0, C5)

def test_s7_harvest_removes_enemy_light(jvm):
    sc = Scenario("s7_harvest_kills")
    light = sc.slot(4, 3)
    sc.step({(3, 2): harvest(DOWN)})  # worker A empties the resource at t=20
    sc.run_until(10)
    sc.step({(3, 4): harvest(UP)})  # worker B, issued earlier, completes at t=30
    sc.run_until(20)
    assert sc.at(3, 3) is None and sc.at(3, 2)["resources"] == 1
    sc.step(p1={(4, 3): move(LEFT)})  # the enemy Light moves in (8 cycles, done at t=28)
    assert sc.wait(4, 3) == (MOVE, 8)
    sc.run_until(28)
    assert sc.at(3, 3)["type"] == LIGHT and sc.at(3, 3)["hp"] == 4
    assert sc.wait(3, 4) == (HARVEST, 20)
    sc.run_until(30)
    assert sc.at(3, 3) is None  # the Light is removed
    assert not bool(np.asarray(sc.state.alive)[light])
    assert sc.at(3, 4)["resources"] == 1  # B carries 1
    assert not bool(sc.info.game_over)  # the p1 Base remains


# -------------------------------------------------------------------------------------------------
# S8: invalid actions' NONE durations, explicit NONE, a produce dropped for cost (twice)

def test_s8_invalid_nones_and_dropped_produce(jvm):
    sc = Scenario("s8_invalid_and_drop")
    bm, bp1, bp2, wa, wb = (sc.slot(0, 0), sc.slot(2, 2), sc.slot(4, 2), sc.slot(0, 4),
                            sc.slot(4, 4))
    m = sc.java.masks(0)[sc.cell(4, 2)]
    assert m[M_SOURCE] == 1 and m[M_TYPE + PRODUCE] == 1 and m[M_PRODUCE_TYPE + WORKER] == 1
    sc.step({(0, 0): move(RIGHT), (2, 2): produce(UP, WORKER), (4, 2): produce(UP, WORKER),
             (0, 4): attack(1, 0), (4, 4): noop()})
    assert sc.wait(0, 0) == (NONE, 10) and sc.flag("invalid", bm)  # Base move: wait(10)
    assert sc.wait(0, 4) == (NONE, 5) and sc.flag("invalid", wa)  # attack on empty: wait(5)
    assert sc.action(4, 4) is None and sc.issued(wb) == NONE  # explicit NONE: no assignment
    assert not sc.flag("dropped", wb) and not sc.flag("invalid", wb)
    assert sc.wait(2, 2) == (PRODUCE, 50) and sc.issued(bp1) == PRODUCE  # first produce kept
    assert sc.action(4, 2) is None and sc.flag("dropped", bp2) and sc.issued(bp2) == NONE
    # Next step: the mask still offers the second Base a produce (it ignores the pending cost)...
    m = sc.java.masks(0)[sc.cell(4, 2)]
    assert m[M_SOURCE] == 1 and m[M_TYPE + PRODUCE] == 1
    assert m[M_PRODUCE_DIR + UP] == 1 and m[M_PRODUCE_TYPE + WORKER] == 1
    act = rules.Act(*(jnp.asarray(v) for v in (PRODUCE, UP, WORKER, 0, 0, -1)))
    assert bool(rules.is_legal(sc.params, sc.state, bp2, act))  # JAX legality agrees
    # ...and it is dropped again.
    sc.step({(4, 2): produce(UP, WORKER)})
    assert sc.action(4, 2) is None and sc.flag("dropped", bp2) and sc.issued(bp2) == NONE
    sc.run_until(5)
    assert sc.action(0, 4) is None and sc.wait(0, 0) == (NONE, 10)
    sc.run_until(10)
    assert sc.action(0, 0) is None and sc.wait(2, 2) == (PRODUCE, 50)
    assert sc.state.player_resources.tolist() == [1, 5]


# -------------------------------------------------------------------------------------------------
# S9: an invalid produce's phantom cost drops a later produce

def test_s9_phantom_cost_drops_later_produce(jvm):
    sc = Scenario("s9_cost_poison")
    w1, w2 = sc.slot(1, 1), sc.slot(3, 3)
    sc.step({(1, 1): produce(RIGHT, HEAVY), (3, 3): produce(RIGHT, BASE)})
    assert sc.wait(1, 1) == (NONE, 120) and sc.flag("invalid", w1)  # wait(120)
    assert sc.action(3, 3) is None and sc.flag("dropped", w2)  # 10 + 2 > 3: dropped
    assert not sc.flag("invalid", w2)
    # With no produce pending, the same unaffordable Base passes the decoder: NONE(250).
    sc.step({(3, 3): produce(RIGHT, BASE)})
    assert sc.wait(3, 3) == (NONE, 250) and sc.flag("invalid", w2)
    assert not sc.flag("dropped", w2)
    assert sc.state.player_resources.tolist() == [3, 5]


# -------------------------------------------------------------------------------------------------
# S11: draw by mutual kill of the last units, and a timeout, through the Java vec client

REWARD_FUNCTIONS = ("WinLossRewardFunction", "ResourceGatherRewardFunction",
                    "ProduceWorkerRewardFunction", "ProduceBuildingRewardFunction",
                    "AttackRewardFunction", "ProduceCombatUnitRewardFunction")


def test_s11_draw_and_timeout_in_vec_env(jvm):
    J = jvm
    path = str(TEST_MAPS / "s11_last_units.xml")
    max_steps = 6
    # Java: 2 self-play envs (one pair) + 1 bot env (PassiveAI), gym's reward function list.
    # (JNIGridnetClientSelfPlay.reset needs at least 2 reward functions: it loops over
    # `rewards.length`, the number of players.)
    rfs = J.JArray(J.RewardFunctionInterface)(
        [J.jpype.JClass(f"ai.rewardfunction.{n}")() for n in REWARD_FUNCTIONS])
    bot = oracle.make_bot("PassiveAI", J.UnitTypeTable())
    AI = J.jpype.JClass("ai.core.AI")
    vec = J.jpype.JClass("tests.JNIGridnetVecClient")(
        2, 1, max_steps, rfs, "", J.JArray(J.jpype.JString)([path] * 3), J.JArray(AI)([bot]),
        J.UnitTypeTable(), False)
    vec.reset(J.JArray(J.JInt)([0, 0, 0]))
    probe_bot = oracle.make_bot("PassiveAI", J.UnitTypeTable())  # stateless: same choices

    params = load_map(path, max_cycles=max_steps)
    init = game.init(params)
    sp, bt = init, init  # JAX self-play game and bot-env game
    Wp = params.padded_width

    def java_game(gs):
        return oracle.JavaGame(None, _gs=gs)

    def java_rows(state, player, orders):
        """gym's step_async rows: the idle units of `player`, cell index prepended."""
        occ, busy, owner = (np.asarray(a) for a in (state.occupancy, state.busy, state.owner))
        out = []
        for c in range(occ.shape[0]):
            s = occ[c]
            if s >= 0 and owner[s] == player and not busy[s]:
                out.append([c] + list(orders.get(c, noop())))
        if not out:
            return J.JArray(J.JArray(J.JInt))(0)
        return J.JArray.of(np.asarray(out, np.int32))

    a, b = (3 * Wp + 2), (3 * Wp + 3)  # p0 Worker (2,3), p1 Worker (3,3)
    for t in range(max_steps):
        o0 = {a: attack(1, 0)} if t == 0 else {}
        o1 = {b: attack(-1, 0)} if t == 0 else {}
        rows0, rows1 = np.zeros((49, 7), np.int32), np.zeros((49, 7), np.int32)
        for c, r in o0.items():
            rows0[c] = r
        for c, r in o1.items():
            rows1[c] = r
        entries = oracle.player_action_entries(probe_bot.getAction(1, vec.clients[0].gs))
        actions = J.JArray(J.JArray(J.JArray(J.JInt)))(
            [java_rows(sp, 0, o0), java_rows(sp, 1, o1), java_rows(bt, 0, {})])
        resp = vec.gameStep(actions, J.JArray(J.JInt)([0, 0, 0]))
        reward = np.asarray(resp.reward)
        done = np.asarray(resp.done)[:, 0]

        # JAX: game.step + the game-level reset of step_and_reset.
        sp, sp_info = _STEP(params, sp, AgentRows(jnp.asarray(rows0)), AgentRows(
            jnp.asarray(rows1)))
        sp = game.reset_where(params, sp, sp_info.terminated | sp_info.truncated)
        occ = np.asarray(bt.occupancy)
        al = np.full(BOT_CAPACITY, -1, np.int32)
        dur = np.zeros(BOT_CAPACITY, np.int32)
        for i, (x, y, at, param, *_rest) in enumerate(entries):
            assert at == NONE
            al[i], dur[i] = occ[y * Wp + x], param
        z = jnp.zeros(BOT_CAPACITY, jnp.int32)
        bot_list = ActionList(unit=jnp.asarray(al), action_type=z, direction=z, produce_type=z,
                              target_x=z, target_y=z, duration=jnp.asarray(dur))
        bt, bt_info = _STEP(params, bt, AgentRows(jnp.zeros((49, 7), jnp.int32)), bot_list)
        bt = game.reset_where(params, bt, bt_info.terminated | bt_info.truncated)

        compare.assert_same_game(java_game(vec.selfPlayClients[0].gs), sp, params, cycle=t)
        compare.assert_same_game(java_game(vec.clients[0].gs), bt, params, cycle=t)
        if t < 4:
            assert not done.any()
            assert not bool(sp_info.terminated) and not bool(sp_info.truncated)
        if t == 4:  # both self-play envs: WinLoss -1 (a draw), done, reset observation
            assert done.tolist() == [True, True, False]
            assert reward[0, 0] == reward[1, 0] == -1.0
            assert bool(sp_info.terminated) and bool(sp_info.game_over)
            assert int(sp_info.winner) == -1 and not bool(sp_info.truncated)
            assert compare.first_difference(compare.canonical_from_jax(init),
                                            compare.canonical_from_jax(sp)) is None
        if t < 5:
            assert not bool(bt_info.truncated) and not bool(bt_info.terminated)
        if t == 5:  # the bot env times out: done with reward 0, reset
            assert done.tolist() == [False, False, True] and reward[2, 0] == 0.0
            assert bool(bt_info.truncated) and not bool(bt_info.terminated)
            assert int(bt.time) == 0 and int(vec.clients[0].gs.getTime()) == 0
    vec.close()


# -------------------------------------------------------------------------------------------------
# S13: attack mask geometry

DISK = {(dx, dy) for dx in range(-3, 4) for dy in range(-3, 4)
        if (dx, dy) != (0, 0) and dx * dx + dy * dy <= 9}
ORTHO = {(1, 0), (-1, 0), (0, 1), (0, -1)}


@pytest.mark.parametrize("name,utype,expected,shot", [
    # Ranged: the 28-cell disk, less the Resource at (0,-3) and the own Worker at (2,2).
    ("s13_ranged_mask", RANGED, DISK - {(0, -3), (2, 2)}, (3, 0)),
    # Light: the 4 orthogonal neighbours only (every diagonal holds an enemy too).
    ("s13_light_mask", LIGHT, ORTHO, (0, 1)),
])
def test_s13_attack_mask_geometry(jvm, name, utype, expected, shot):
    assert len(DISK) == 28
    sc = Scenario(name)
    centre = sc.slot(3, 3)
    assert sc.at(3, 3)["type"] == utype
    bits = sc.java.masks(0)[sc.cell(3, 3), M_ATTACK:M_ATTACK + 49]
    java_offsets = {(k % 7 - 3, k // 7 - 3) for k in np.nonzero(bits)[0]}
    assert java_offsets == expected
    # JAX legality of each of the 49 offsets equals the Java mask bit.
    k = np.arange(49)
    tx, ty = 3 + k % 7 - 3, 3 + k // 7 - 3
    act = rules.Act(action_type=jnp.full(49, ATTACK), direction=jnp.zeros(49, jnp.int32),
                    produce_type=jnp.zeros(49, jnp.int32), target_x=jnp.asarray(tx),
                    target_y=jnp.asarray(ty), duration=jnp.full(49, -1))
    legal = np.asarray(rules.is_legal(sc.params, sc.state, jnp.full(49, centre), act))
    np.testing.assert_array_equal(legal.astype(np.int32), bits)
    # And the attack itself plays out the same (one hit after attackTime 5).
    dx, dy = shot
    victim = sc.at(3 + dx, 3 + dy)
    sc.step({(3, 3): attack(dx, dy)})
    assert sc.wait(3, 3) == (ATTACK, 5)
    sc.run_until(5)
    damage = 1 if utype == RANGED else 2
    after = sc.at(3 + dx, 3 + dy)
    if victim["hp"] > damage:
        assert after["hp"] == victim["hp"] - damage
    else:
        assert after is None


# -------------------------------------------------------------------------------------------------
# S14: phantom reservations of invalid moves

def test_s14_phantom_reservations_drop_valid_moves(jvm):
    sc = Scenario("s14_phantom")
    w2, w3, base, w1 = sc.slot(0, 2), sc.slot(6, 2), sc.slot(1, 5), sc.slot(3, 5)
    m = sc.java.masks(0)
    assert m[sc.cell(3, 5), M_MOVE + LEFT] == 1 and m[sc.cell(6, 2), M_MOVE + UP] == 1
    # Base (1,5) "move right" reserves (2,5); Worker (0,2) "move left" reserves index 13 = (6,1).
    sc.step({(0, 2): move(LEFT), (6, 2): move(UP), (1, 5): move(RIGHT), (3, 5): move(LEFT)})
    assert sc.wait(1, 5) == (NONE, 10) and sc.flag("invalid", base)
    assert sc.wait(0, 2) == (NONE, 10) and sc.flag("invalid", w2)
    assert sc.action(3, 5) is None and sc.flag("dropped", w1)  # into (2,5): dropped
    assert sc.action(6, 2) is None and sc.flag("dropped", w3)  # into (6,1): dropped
    # The phantoms live only inside that decode: the same moves succeed on the next step.
    sc.step({(6, 2): move(UP), (3, 5): move(LEFT)})
    assert sc.wait(3, 5) == (MOVE, 10) and sc.wait(6, 2) == (MOVE, 10)
    sc.run_until(11)
    assert sc.at(2, 5)["type"] == WORKER and sc.at(6, 1)["type"] == WORKER


# -------------------------------------------------------------------------------------------------
# S15: an unaffordable produce first poisons the two later moves

def test_s15_unaffordable_produce_poisons_later_rows(jvm):
    sc = Scenario("s15_unaffordable")
    w1, w2, w3 = sc.slot(1, 1), sc.slot(3, 3), sc.slot(5, 5)
    sc.step({(1, 1): produce(RIGHT, BASE), (3, 3): move(RIGHT), (5, 5): move(UP)})
    assert sc.wait(1, 1) == (NONE, 250) and sc.flag("invalid", w1)
    assert sc.action(3, 3) is None and sc.flag("dropped", w2) and sc.issued(w2) == NONE
    assert sc.action(5, 5) is None and sc.flag("dropped", w3) and sc.issued(w3) == NONE
    sc.step({(3, 3): move(RIGHT), (5, 5): move(UP)})  # no produce pending now: accepted
    assert sc.wait(3, 3) == (MOVE, 10) and sc.wait(5, 5) == (MOVE, 10)


# -------------------------------------------------------------------------------------------------
# S16: bot env, agent produce vs bot move into one cell

def test_s16_produce_cancelled_by_bot_move(jvm):
    sc = Scenario("s16_produce_vs_move")
    base, bw = sc.slot(1, 3), sc.slot(3, 3)
    sc.step({(1, 3): produce(RIGHT, WORKER)}, bot=[bot_move(3, 3, LEFT)])
    assert sc.wait(1, 3) == (NONE, 10) and sc.wait(3, 3) == (NONE, 10)  # both wait(10)
    # The agent's produce is in the trace although cancelled (ProduceWorker +1).
    assert sc.issued(base) == PRODUCE and int(sc.info.issued_produce_type[base]) == WORKER
    assert sc.flag("cancelled", base) and sc.flag("cancelled", bw)
    assert sc.issued(bw) == MOVE
    sc.run_until(10, bot=[])
    assert sc.action(1, 3) is None and sc.action(3, 3) is None
    assert sc.at(2, 3) is None and sc.state.player_resources.tolist() == [5, 5]


# -------------------------------------------------------------------------------------------------
# S18: two bot moves into one cell; "produce Resource"; harvest while carrying

def test_s18_bot_pair_cancel_and_invalid_durations(jvm):
    sc = Scenario("s18_bot_cancel_invalid")
    wa, wb, b1, b2 = sc.slot(1, 1), sc.slot(1, 5), sc.slot(4, 3), sc.slot(6, 3)
    sc.step({(1, 1): produce(DOWN, RESOURCE), (1, 5): harvest(LEFT)},
            bot=[bot_move(4, 3, RIGHT), bot_move(6, 3, LEFT)])
    assert sc.wait(4, 3) == (NONE, 10) and sc.wait(6, 3) == (NONE, 10)  # both bot workers
    assert sc.flag("cancelled", b1) and sc.flag("cancelled", b2)
    assert sc.wait(1, 1) == (NONE, 10) and sc.flag("invalid", wa)  # Resource produceTime 10
    assert sc.wait(1, 5) == (NONE, 20) and sc.flag("invalid", wb)  # carrying: harvestTime 20
    assert sc.issued(wa) == NONE and sc.issued(wb) == NONE
    assert sc.at(1, 5)["resources"] == 1
    sc.run_until(10, bot=[])
    assert all(sc.action(x, y) is None for x, y in ((4, 3), (6, 3), (1, 1)))
    assert sc.wait(1, 5) == (NONE, 20)
    sc.run_until(20, bot=[])
    assert sc.action(1, 5) is None and sc.at(5, 3) is None

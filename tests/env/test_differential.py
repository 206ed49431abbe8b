"""Differential tests: the JAX engine against the Java gym-microrts 0.6.0 engine, cycle by cycle.

Every game is played in lockstep on both engines and the complete canonical state (time, player
resources, every unit's type/owner/position/hp/resources and pending action, unit-list order,
assignment insertion order, game over, winner) is compared after every cycle, plus the step's
`StepInfo.game_over/winner`. A failure names the game and the first differing cycle and field,
e.g. `selfplay map=basesWorkers8x8A seed=0 p0=masked p1=masked: cycle 57: unit #3 (...): hp
java=1 jax=2`. The helpers are in `diff_harness.py`.

Default set: masked self-play on all twelve benchmark maps, unmasked (uniformly random) rows on
the small maps, padded maps, bot-env games against seven Java bots, and bot-vs-bot games.
`-m slow` adds 2000-cycle games on every map for every pair of row policies, bot-env games and
bot-vs-bot games in both orders.
"""

from __future__ import annotations

import pytest

try:
    from tests.env import diff_harness as H
except ModuleNotFoundError as e:  # plain `pytest`: no `tests` package, but tests/env is on the path
    if e.name not in ("tests", "tests.env"):
        raise
    import diff_harness as H  # type: ignore[no-redef]

BENCHMARK_MAPS, POLICIES, SMALL_MAPS = H.BENCHMARK_MAPS, H.POLICIES, H.SMALL_MAPS
map_id, play_bots = H.map_id, H.play_bots
play_selfplay, play_vs_bot = H.play_selfplay, H.play_vs_bot

pytestmark = [pytest.mark.java, pytest.mark.usefixtures("java")]

CYCLES = 300
MAP8 = "maps/8x8/basesWorkers8x8A.xml"
MAP16 = "maps/16x16/basesWorkers16x16A.xml"
BARRACKS16 = "maps/16x16/TwoBasesBarracks16x16.xml"
NOWHERE = "maps/NoWhereToRun9x8.xml"
SECOND_SEED_MAPS = SMALL_MAPS + (MAP16,)


def _maps(paths):
    return [pytest.param(p, id=map_id(p)) for p in paths]


def test_harness_reports_first_differing_cycle(monkeypatch):
    """The harness itself: a JAX step that goes wrong at cycle 5 fails with that cycle and
    field (the failure message format every test below relies on)."""
    import re

    good = H.STEP

    def bad_step(params, state, a0, a1):
        state, info = good(params, state, a0, a1)
        wrong = (state.time == 5).astype(state.player_resources.dtype)
        return state.replace(player_resources=state.player_resources.at[0].add(wrong)), info

    monkeypatch.setattr(H, "STEP", bad_step)
    with pytest.raises(AssertionError) as e:
        play_selfplay(MAP8, 0, 20)
    assert re.fullmatch(r"selfplay map=basesWorkers8x8A seed=0 p0=masked p1=masked: cycle 5: "
                        r"player 0 resources: java=(\d+) jax=(\d+)", str(e.value)), str(e.value)


# 1. Masked self-play on every benchmark map (seed = the map's index), and a second seed on the
#    small maps.
@pytest.mark.parametrize("seed,map_path", [
    pytest.param(i, p, id=f"{map_id(p)}-seed{i}") for i, p in enumerate(BENCHMARK_MAPS)
] + [
    pytest.param(100 + i, p, id=f"{map_id(p)}-seed{100 + i}")
    for i, p in enumerate(SECOND_SEED_MAPS)
])
def test_selfplay_masked(map_path, seed):
    r = play_selfplay(map_path, seed, CYCLES, "masked", "masked")
    print(r)
    assert r.cycles == CYCLES or r.gameover


# 2. Rows uniformly random in every component, no mask: invalid, conflicting, unaffordable rows.
@pytest.mark.parametrize("map_path", _maps(SMALL_MAPS))
def test_selfplay_unmasked(map_path):
    r = play_selfplay(map_path, 7, CYCLES, "random", "random")
    print(r)
    assert r.cycles == CYCLES or r.gameover


# One player masked, the other unmasked (both orders), on the smallest map.
@pytest.mark.parametrize("policy0,policy1", [("masked", "random"), ("random", "masked")])
def test_selfplay_mixed(policy0, policy1):
    r = play_selfplay(MAP8, 11, CYCLES, policy0, policy1)
    print(r)
    assert r.cycles == CYCLES or r.gameover


# 3. The JAX grid padded beyond the map (rows laid out as y*Wp + x), Java on the true size.
@pytest.mark.parametrize("map_path,pad,policy", [
    pytest.param(MAP8, (12, 10), "masked", id="basesWorkers8x8A-12x10-masked"),
    pytest.param(MAP8, (12, 10), "random", id="basesWorkers8x8A-12x10-random"),
    pytest.param(MAP16, (20, 18), "masked", id="basesWorkers16x16A-20x18-masked"),
])
def test_selfplay_padded(map_path, pad, policy):
    r = play_selfplay(map_path, 3, CYCLES, policy, policy, pad=pad)
    print(r)
    assert r.cycles == CYCLES or r.gameover


# 4. Bot env: player 0 masked-random rows, player 1 a Java bot whose PlayerAction (recorded
#    before issueSafe) is fed to JAX as an ActionList.
BOT_GAMES = (
    [(MAP8, bot) for bot in ("WorkerRush", "LightRush", "HeavyRush", "RangedRush",
                             "WorkerDefense", "RandomBiasedAI", "PassiveAI")]
    + [(MAP16, bot) for bot in ("WorkerRush", "LightRush", "HeavyRush", "RangedRush",
                                "RandomBiasedAI")]
    + [(BARRACKS16, bot) for bot in ("LightRush", "WorkerDefense", "RandomBiasedAI")]
    + [(NOWHERE, bot) for bot in ("WorkerRush", "RangedRush", "PassiveAI")]
)


def test_selfplay_utt_v2():
    """The competition table (UTT v2: faster Base/Barracks production, tougher Heavy)."""
    res = play_selfplay("maps/16x16/TwoBasesBarracks16x16.xml", 21, 300, "masked", "random",
                          utt_version=2)
    assert res.cycles > 0


def test_selfplay_economic_capacity():
    """The reduced slot table of `max_units="economic"` plays Java's game too."""
    play_selfplay("maps/8x8/FourBasesWorkers8x8.xml", 22, 300, "masked", "masked",
                    max_units="economic")


@pytest.mark.parametrize("seed,map_path,bot", [
    pytest.param(20 + i, m, b, id=f"{map_id(m)}-{b}") for i, (m, b) in enumerate(BOT_GAMES)])
def test_vs_bot(map_path, bot, seed):
    r = play_vs_bot(map_path, bot, seed=seed, cycles=CYCLES, policy0="masked")
    print(r)
    assert r.cycles == CYCLES or r.gameover


@pytest.mark.parametrize("map_path,bot", [(MAP8, "workerRushAI"), (BARRACKS16, "lightRushAI")],
                         ids=["8x8-workerRush", "barracks16-lightRush"])
def test_learner_on_p1_vs_bot_on_p0(map_path, bot):
    """The RL env's learner seat 1 against a bot on seat 0: the bot's list issued first, the
    learner's rows decoded after it, both chosen on the pre-issue state (FIDELITY.md)."""
    r = H.play_learner_p1_vs_bot(map_path, bot, 7, CYCLES)
    print(r)
    assert r.cycles == CYCLES or r.gameover


def test_vs_bot_cancel_both():
    """A bot-env game in which agent and bot claim one cell in the same cycle (CANCEL_BOTH,
    spec C10): this seed is kept because its game contains such conflicts."""
    r = play_vs_bot(MAP8, "WorkerRush", seed=5, cycles=CYCLES, policy0="masked")
    print(r)
    assert r.cancelled > 0, f"the game no longer exercises CANCEL_BOTH: {r}"


def test_vs_bot_unmasked_agent():
    r = play_vs_bot(MAP8, "WorkerRush", seed=6, cycles=CYCLES, policy0="random")
    print(r)
    assert r.cycles == CYCLES or r.gameover


def test_vs_bot_padded():
    r = play_vs_bot(MAP8, "LightRush", seed=8, cycles=CYCLES, policy0="masked", pad=(12, 10))
    print(r)
    assert r.cycles == CYCLES or r.gameover


# Both players Java bots, both fed to JAX as ActionLists, to the end of the game.
@pytest.mark.parametrize("map_path,bot0,bot1", [
    pytest.param(MAP8, "WorkerRush", "LightRush", id="basesWorkers8x8A-WorkerRush-LightRush"),
    pytest.param(MAP8, "LightRush", "WorkerRush", id="basesWorkers8x8A-LightRush-WorkerRush"),
    pytest.param(MAP8, "RandomBiasedAI", "HeavyRush",
                 id="basesWorkers8x8A-RandomBiasedAI-HeavyRush"),
])
def test_bot_vs_bot(map_path, bot0, bot1):
    r = play_bots(map_path, bot0, bot1, cycles=2000, seed=9)
    print(r)
    assert r.gameover or r.cycles == 2000


# 5. Slow variants (`-m slow`): 2000 cycles or to the end.
SLOW_CYCLES = 2000
POLICY_PAIRS = [(a, b) for a in POLICIES for b in POLICIES]


@pytest.mark.slow
@pytest.mark.parametrize("policy0,policy1", [pytest.param(a, b, id=f"{a}-{b}")
                                             for a, b in POLICY_PAIRS])
@pytest.mark.parametrize("map_path", _maps(BENCHMARK_MAPS))
def test_slow_selfplay(map_path, policy0, policy1):
    seed = 1000 + BENCHMARK_MAPS.index(map_path) * 10 + POLICY_PAIRS.index((policy0, policy1))
    r = play_selfplay(map_path, seed, SLOW_CYCLES, policy0, policy1)
    print(r)
    assert r.cycles == SLOW_CYCLES or r.gameover


@pytest.mark.slow
@pytest.mark.parametrize("bot", ["WorkerRush", "LightRush", "RandomBiasedAI"])
@pytest.mark.parametrize("policy0", POLICIES)
@pytest.mark.parametrize("map_path", _maps(BENCHMARK_MAPS))
def test_slow_vs_bot(map_path, policy0, bot):
    r = play_vs_bot(map_path, bot, seed=2000 + BENCHMARK_MAPS.index(map_path),
                    cycles=SLOW_CYCLES, policy0=policy0)
    print(r)
    assert r.cycles == SLOW_CYCLES or r.gameover


@pytest.mark.slow
@pytest.mark.parametrize("bot0,bot1", [("WorkerRush", "LightRush"), ("LightRush", "WorkerRush"),
                                       ("HeavyRush", "RangedRush"), ("RangedRush", "HeavyRush")])
@pytest.mark.parametrize("map_path", _maps(BENCHMARK_MAPS))
def test_slow_bot_vs_bot(map_path, bot0, bot1):
    r = play_bots(map_path, bot0, bot1, cycles=SLOW_CYCLES, seed=3000)
    print(r)
    assert r.gameover or r.cycles == SLOW_CYCLES

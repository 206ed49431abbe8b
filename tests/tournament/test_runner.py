"""The runner: the schedule (every pair, sides alternating), vmapped play with both action kinds,
the CSV, resuming without replaying, trace saving and the reports."""

from __future__ import annotations

import csv
import io
import shutil

import numpy as np
import pytest

from jaxrts.tournament.agents import JaxAgent
from jaxrts.tournament.config import config_from_dict
from jaxrts.tournament.report import write_reports
from jaxrts.tournament.runner import (RESULTS_FILE, Tournament, game_key_data, read_results,
                                      schedule)

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
CYCLES = 120


def _rows_agent():
    """A "rows" entrant (what a trained network is): uniformly random GridNet rows."""
    from jaxrts.env.sampling import uniform_rows

    def policy(key, params, state, bot_state, player):
        return uniform_rows(key, params.padded_height * params.padded_width), bot_state

    return JaxAgent(name="rows", kind="rows", policy=policy, init_state=lambda p, pl: ())


def _agents():
    from jaxrts.agents import random_bots as rb

    none = lambda p, pl: ()  # noqa: E731
    return {"biased": JaxAgent("biased", "list", rb.random_biased_ai, none),
            "uniform": JaxAgent("uniform", "list", rb.random_ai, none),
            "rows": _rows_agent()}


def _config(out, **kw):
    raw = {"maps": [MAP8], "agents": ["biased", "uniform", "rows"], "games_per_matchup": 2,
           "max_cycles": {"basesWorkers8x8A": CYCLES}, "chunk_steps": 50, "seed": 3,
           "output_dir": str(out), "save_traces": True, "alpha_sweep": [0.1, 1.0],
           "xla_fast_compile": True}
    raw.update(kw)
    return config_from_dict(raw, known_jax=["biased", "uniform", "rows"], known_java=[])


def test_schedule_every_pair_sides_alternate():
    cfg = _config("unused", games_per_matchup=4)
    s = schedule(cfg)
    assert len(s) == 3 * 4
    pairs = {(a, b) for _, a, b, *_ in s}
    assert pairs == {("biased", "uniform"), ("biased", "rows"), ("uniform", "rows")}
    for _, a, b, g, p0, p1 in s:
        assert (p0, p1) == ((a, b) if g % 2 == 0 else (b, a))
    # A game's key depends only on its identity.
    assert np.array_equal(game_key_data(3, "m", "a", "b", 1), game_key_data(3, "m", "a", "b", 1))
    assert not np.array_equal(game_key_data(3, "m", "a", "b", 1),
                              game_key_data(3, "m", "b", "a", 1))


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    cfg = _config(out)
    stream = io.StringIO()
    recs = Tournament(cfg, jax_agents=_agents()).run(stream=stream)
    return cfg, out, recs, stream.getvalue()


def test_full_run_writes_every_game_and_traces(full_run):
    cfg, out, recs, log = full_run
    assert len(recs) == len(schedule(cfg)) == 6
    assert "6/6 games" in log
    rows = list(csv.DictReader((out / RESULTS_FILE).open()))
    assert len(rows) == 6
    for r in recs:
        assert r.backend == "jax"
        assert r.cycles <= CYCLES
        assert r.winner in (-1, 0, 1)
        assert (r.winner_agent == "draw") == (r.winner == -1)
        if not r.terminated:  # reached the cycle limit: a draw
            assert r.cycles == CYCLES and r.winner == -1
        t = np.load(out / "traces" / "basesWorkers8x8A" / f"{r.agent_a}_vs_{r.agent_b}_g{r.game}.npz")
        # Version 2 (jaxrts.replay.trace): frames from cycle 0, one input per step and seat.
        assert int(t["version"]) == 2
        assert t["frame_time"].shape == (r.cycles + 1,) and t["frame_alive"].shape[0] == r.cycles + 1
        assert list(t["frame_time"][:3]) == [0, 1, 2]
        assert str(t["agent_p0"]) == r.agent_p0
        for seat, name in enumerate((r.agent_p0, r.agent_p1)):
            key = f"input{seat}_rows" if name == "rows" else f"input{seat}_unit"
            assert t[key].shape[0] == r.cycles


def test_trace_is_the_engine_game(full_run):
    """A saved trace replays: stepping the engine with the same policies and keys from the
    map's initial state reproduces the recorded units (here: the list-vs-list game)."""
    import jax

    from jaxrts.env import game
    from jaxrts.env.maps import load_map

    cfg, out, recs, _ = full_run
    r = next(r for r in recs if {r.agent_p0, r.agent_p1} == {"biased", "uniform"})
    agents = _agents()
    params = load_map(MAP8, max_cycles=CYCLES)
    state = game.init(params)
    key = jax.random.wrap_key_data(game_key_data(cfg.seed, "basesWorkers8x8A", r.agent_p0,
                                                 r.agent_p1, r.game))
    from jaxrts.replay.trace import load_trace

    t = load_trace(out / "traces" / "basesWorkers8x8A" / f"{r.agent_a}_vs_{r.agent_b}_g{r.game}.npz")
    p0, p1 = agents[r.agent_p0].policy, agents[r.agent_p1].policy
    step = jax.jit(lambda k, s: _one(params, k, s, p0, p1))
    for c in range(10):
        key, state = step(key, state)
        np.testing.assert_array_equal(np.asarray(state.hp), t.frames["hp"][c + 1])
        np.testing.assert_array_equal(np.asarray(state.x), t.frames["x"][c + 1])


def _one(params, key, state, p0, p1):
    import jax

    from jaxrts.env import game

    key, k0, k1 = jax.random.split(key, 3)
    a0, _ = p0(k0, params, state, (), 0)
    a1, _ = p1(k1, params, state, (), 1)
    state, _ = game.step(params, state, a0, a1)
    return key, state


def test_version2_traces_restep_to_every_recorded_cycle(full_run):
    """Round trip: each saved game (list vs list, list vs rows, rows vs list), re-stepped
    through `game.step` from the map's initial state and its recorded inputs alone (no agent,
    no key), reproduces every recorded cycle, pending actions included."""
    from jaxrts.replay.trace import FRAME_FIELDS, load_trace, restep

    cfg, out, recs, _ = full_run
    kinds, moved = set(), set()
    for r in recs:
        t = load_trace(out / "traces" / "basesWorkers8x8A" / f"{r.agent_a}_vs_{r.agent_b}_g{r.game}.npz")
        kinds.add((t.input_kind(0), t.input_kind(1)))
        assert t.version == 2 and t.cycles == r.cycles and t.winner == r.winner
        again = restep(t, fast_compile=True)
        for k in FRAME_FIELDS:
            np.testing.assert_array_equal(again[k], t.frames[k], err_msg=f"{r.key} {k}")
        # Not trivially equal: the games' units were assigned actions, moved and were produced.
        changed = {k for k in ("busy", "x", "alive") if (t.frames[k] != t.frames[k][0]).any()}
        moved |= changed
    assert moved == {"busy", "x", "alive"}
    assert kinds == {("list", "list"), ("list", "rows"), ("rows", "list")}


def test_resume_plays_only_the_missing_games(full_run, tmp_path):
    cfg, out, recs, _ = full_run
    lines = (out / RESULTS_FILE).read_text().splitlines()
    kept = lines[:1] + lines[1:4]  # header + 3 games; the other 3 are "lost"
    (tmp_path / RESULTS_FILE).write_text("\n".join(kept) + "\n" + lines[4][:10])  # cut line
    shutil.copy(out / "tournament_config.json", tmp_path / "tournament_config.json")
    stream = io.StringIO()
    again = Tournament(_config(tmp_path), jax_agents=_agents()).run(stream=stream)
    log = stream.getvalue()
    assert "4/6 games" in log and "6/6 games" in log and "1/6" not in log  # 3 were played
    assert {r.key: r for r in again} == {r.key: r for r in recs}
    assert len(read_results(tmp_path / RESULTS_FILE)) == 6
    # The replayed games are the same games, cycle for cycle.
    for r in again:
        name = f"{r.agent_a}_vs_{r.agent_b}_g{r.game}.npz"
        p = tmp_path / "traces" / "basesWorkers8x8A" / name
        if p.exists():
            a, b = np.load(p), np.load(out / "traces" / "basesWorkers8x8A" / name)
            for k in ("alive", "x", "y", "hp", "player_resources"):
                np.testing.assert_array_equal(a[f"frame_{k}"], b[f"frame_{k}"])
    # Nothing left to play: a second resume plays nothing.
    stream = io.StringIO()
    Tournament(_config(tmp_path), jax_agents=_agents()).run(stream=stream)
    assert "games" not in stream.getvalue().replace("6/6 games", "")


def test_resume_refuses_results_of_another_seed(full_run, tmp_path):
    from jaxrts.tournament.config import ConfigError

    cfg, out, _, _ = full_run
    shutil.copy(out / "tournament_config.json", tmp_path / "tournament_config.json")
    with pytest.raises(ConfigError, match="^seed:"):
        Tournament(_config(tmp_path, seed=4), jax_agents=_agents())


def test_reports_json_and_plots(full_run, tmp_path):
    import json

    cfg, out, recs, _ = full_run
    files = write_reports(cfg, recs, tmp_path)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["games_played"] == 6
    assert set(rep["per_map"]) == {"basesWorkers8x8A"}
    ov = rep["overall"]
    assert ov["agents"] == ["biased", "uniform", "rows"]
    assert len(ov["alpharank_sweep"]["pi"]) == 2
    assert sum(rep["agents"]["rows"][k] for k in ("wins", "draws", "losses")) == 4
    for name in ("standings", "head_to_head", "alpha_sweep", "per_map"):
        for p in files[name]:
            data = open(p, "rb").read(8)
            assert data.startswith(b"\x89PNG") or data.startswith(b"%PDF")


def test_index_html_standings_matrix_and_replays(full_run, tmp_path):
    """index.html: the standings, the head-to-head matrix and a replay page per saved game —
    by default the first game of each matchup and seat order, every one with all_replays."""
    import dataclasses

    from jaxrts.tournament.runner import trace_path

    cfg, out, recs, _ = full_run
    shutil.copytree(out / "traces", tmp_path / "traces")
    shutil.copy(out / "tournament_config.json", tmp_path)
    # A second game of every matchup and seat order (its trace a copy of the first's).
    more = [dataclasses.replace(r, game=r.game + 2) for r in recs]
    for r, m in zip(recs, more):
        shutil.copy(trace_path(tmp_path, r), trace_path(tmp_path, m))
    files = write_reports(cfg, recs + more, tmp_path)
    page = (tmp_path / "index.html").read_text()
    assert len(files["replays"]) == 6  # 3 matchups x 2 seat orders
    for r in recs:
        link = f"replays/basesWorkers8x8A/{r.agent_a}_vs_{r.agent_b}_g{r.game}.html"
        assert f"href='{link}'" in page and (tmp_path / link).stat().st_size > 0
        assert f"_g{r.game + 2}.html" not in page
    assert page.count("<tr><td>") >= 3 and "Head-to-head" in page
    for a in ("biased", "uniform", "rows"):
        assert f"<th>{a}</th>" in page
    files = write_reports(cfg, recs + more, tmp_path, all_replays=True)
    assert len(files["replays"]) == 12
    assert "_g2.html" in (tmp_path / "index.html").read_text()


def test_report_of_an_incomplete_tournament_says_why(tmp_path):
    import json

    cfg = _config(tmp_path)
    from jaxrts.tournament.runner import make_record

    recs = [make_record("basesWorkers8x8A", "biased", "uniform", 0, "biased", "uniform", 0, 50,
                        True, "jax")]
    files = write_reports(cfg, recs, tmp_path)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert "every pair of agents needs at least one game" in rep["overall"]["incomplete"]
    assert "plots_skipped" in files
    assert "Metrics incomplete" in (tmp_path / "index.html").read_text()


def test_deterministic_pairs_play_one_game_per_seat_order(tmp_path):
    import dataclasses

    agents = {k: dataclasses.replace(v, deterministic=True) for k, v in _agents().items()
              if k != "rows"}
    cfg = _config(tmp_path, agents=["biased", "uniform"], games_per_matchup=4,
                  save_traces=False)
    stream = io.StringIO()
    recs = Tournament(cfg, jax_agents=agents).run(stream=stream)
    log = stream.getvalue()
    # Two batches (one per seat order, each its own pair of branches) of one game each, each
    # recorded twice.
    assert len(recs) == 4 and "2/4 games" in log and "4/4 games" in log
    assert "(1 games in the batch)" in log and "(2 games" not in log
    by_seat = {}
    for r in recs:
        by_seat.setdefault(r.agent_p0, set()).add((r.winner, r.cycles, r.terminated))
    assert all(len(v) == 1 for v in by_seat.values())


def test_a_lane_that_takes_the_next_game_plays_the_same_game():
    """A batch is a queue played on `lanes` lanes, a lane taking the next game when its game
    ends. On one lane, every game but the first starts on a lane another game left, at another
    cycle (fresh state, memories and key needed): the same games in two queue orders give the
    same results (WorkerRush against RandomBiasedAI: games of different lengths, ended and cut
    at the limit). One compile: both orders are one program."""
    from jaxrts.env.maps import load_map
    from jaxrts.tournament.agents import build_jax_agent
    from jaxrts.tournament.config import AgentSpec
    from jaxrts.tournament.runner import _Program

    agents = [_agents()["biased"], build_jax_agent(AgentSpec("WorkerRush", "jax", "WorkerRush"))]
    prog = _Program(load_map(MAP8, max_cycles=330), agents, agents, 100, False, lanes=1)
    games = [0, 2, 4, 6]
    results = []
    for order in (games, games[::-1]):
        got = {}

        def finished(idx, winner, cycles, terminated, traces, order=order, got=got):
            for j, i in enumerate(idx):
                got[order[i]] = (int(winner[j]), int(cycles[j]), bool(terminated[j]))

        kd = np.stack([game_key_data(3, "basesWorkers8x8A", "biased", "WorkerRush", g)
                       for g in order])
        prog.play(kd, (0, np.zeros(4)), (1, np.zeros(4)), finished)
        results.append(got)
    assert sorted(results[0]) == games and results[0] == results[1]
    assert len({v[1] for v in results[0].values()}) > 2
    assert {v[2] for v in results[0].values()} == {True, False}


def test_member_data_axis():
    """A shared program's small data (the bots' `BotSpec`) is gathered per game, so one batch
    holds games of several of its agents; large data (a network's weights) is indexed once per
    batch, and batches are split by agent."""
    import jax.numpy as jnp

    from jaxrts.env.maps import load_map
    from jaxrts.tournament.runner import PER_GAME_DATA_LIMIT, _groups, _Program

    def program(w, key, params, state, bot_state, player):
        from jaxrts.agents import random_bots as rb

        return rb.random_ai(key, params, state, bot_state, player)

    none = lambda p, pl: ()  # noqa: E731
    small = [JaxAgent(f"s{i}", "list", None, none, program=program,
                      data=(jnp.full(4, i),)) for i in range(2)]
    big = [JaxAgent(f"b{i}", "list", None, none, program=program,
                    data=(jnp.full(PER_GAME_DATA_LIMIT + 1, i),)) for i in range(2)]
    groups, where = _groups(small + big[:1])  # other data shapes: another group
    assert [g.member_axis for g in groups] == ["game", None]
    assert where == [(0, 0), (0, 1), (1, 0)]
    groups, where = _groups(big)
    assert [g.member_axis for g in groups] == ["batch"] and where == [(0, 0), (0, 1)]
    groups, _ = _groups(big[:1])
    assert [g.member_axis for g in groups] == [None]

    agents = small[:1] + big
    prog = _Program(load_map(MAP8, max_cycles=CYCLES), agents, agents, 10, False, lanes=2)
    assert prog.batch_key(0, "b1") == (1, 1) and prog.batch_key(1, "s0") == (0, None)
    with pytest.raises(ValueError, match="must share group 1's member"):
        prog.play(np.zeros((2, 2), np.uint32), (1, np.array([0, 1])), (0, np.array([0, 0])),
                  lambda *a: None)

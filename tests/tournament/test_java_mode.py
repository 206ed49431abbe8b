"""The Java mode: JAX agents played step by step in the Java engine against Java bots.

The JAX mirror is compared with the Java game every cycle here (`java_check_every=1`), so these
games also check that a JAX bot's list and a network's rows reach Java as the JAX engine issues
them. A deterministic JAX bot in the Java engine must give exactly the Java bot's game."""

from __future__ import annotations

import json

import pytest

from jaxrts.tournament.agents import JaxAgent
from jaxrts.tournament.config import config_from_dict
from jaxrts.tournament.java_mode import play_game
from jaxrts.tournament.runner import Tournament, read_results
from tests.tournament.java_reference import java_game

pytestmark = pytest.mark.java

MAP8 = "maps/8x8/basesWorkers8x8A.xml"


def _cfg(agents, tmp_path, **kw):
    from jaxrts.tournament.agents import jax_bot_names, java_bot_names

    raw = {"maps": [MAP8], "agents": agents, "games_per_matchup": 2,
           "output_dir": str(tmp_path), "java_check_every": 1, "alpha_sweep": [0.1, 1.0]}
    raw.update(kw)
    return config_from_dict(raw, known_jax=jax_bot_names() + ["rows"],
                            known_java=java_bot_names())


def _agent(cfg, name):
    from jaxrts.tournament.agents import build_jax_agent

    spec = next(a for a in cfg.agents if a.name == name)
    return spec if spec.type == "java" else build_jax_agent(spec)


@pytest.mark.parametrize("jax_seat", [0, 1])
def test_jax_workerrush_in_java_engine_is_the_java_bot(java, tmp_path, jax_seat):
    cfg = _cfg(["WorkerRush", {"name": "JLight", "type": "java", "bot": "LightRush"}], tmp_path,
               java_check_every=20)
    jw, jl = _agent(cfg, "WorkerRush"), _agent(cfg, "JLight")
    seats = (jw, jl) if jax_seat == 0 else (jl, jw)
    rec = play_game(cfg, MAP8, *seats, "WorkerRush", "JLight", jax_seat)
    bots = ("WorkerRush", "LightRush") if jax_seat == 0 else ("LightRush", "WorkerRush")
    winner, cycles = java_game(MAP8, *bots, cfg.cycles_for(MAP8))
    assert (rec.winner, rec.cycles, rec.backend) == (winner, cycles, "java")
    assert rec.terminated and rec.winner_agent == ("WorkerRush" if winner == jax_seat
                                                   else "JLight")


def test_network_rows_in_java_engine_keep_the_mirror(java, tmp_path):
    """A "rows" agent (random GridNet rows, decoded by Java's JNIAI) on both seats against a
    Java bot: the JAX mirror matches Java every cycle (else MirrorDiverged is raised)."""
    from jaxrts.env.sampling import uniform_rows

    def policy(key, params, state, bs, player):
        return uniform_rows(key, params.padded_height * params.padded_width), bs

    rows = JaxAgent("rows", "rows", policy, lambda p, pl: ())
    cfg = _cfg(["rows", "java:WorkerRush"], tmp_path, max_cycles={"basesWorkers8x8A": 60})
    bot = _agent(cfg, "WorkerRush")
    for seats in ((rows, bot), (bot, rows)):
        rec = play_game(cfg, MAP8, *seats, "rows", "WorkerRush", 0)
        assert rec.cycles <= 60


def test_tournament_against_coacai_and_mayari_writes_the_reports(java, tmp_path):
    """The command's path: a JAX agent against Java CoacAI and Mayari (and those two against
    each other, in Java), appended to the CSV and reported like any tournament (short games)."""
    cfg = _cfg(["LightRush", "java:CoacAI", "java:Mayari"], tmp_path,
               max_cycles={"basesWorkers8x8A": 100}, java_check_every=50)
    t = Tournament(cfg)
    recs = t.run(progress=False)
    assert len(recs) == 6 and {r.backend for r in recs} == {"java"}
    assert len(read_results(tmp_path / "results.csv")) == 6
    from jaxrts.tournament.report import write_reports

    files = write_reports(cfg, recs, tmp_path)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["overall"]["agents"] == ["LightRush", "CoacAI", "Mayari"]
    assert "standings" in files

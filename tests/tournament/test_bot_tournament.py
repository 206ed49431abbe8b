"""The CPU tournament of the issue: six JAX bots on basesWorkers8x8A and basesWorkers16x16A, ten
games per matchup, Table 6.1 cycle limits, against the same bots played bot-vs-bot in the Java
engine. Deterministic pairs must give Java's game exactly (winner and length, in each seat
order, in every one of the matchup's games); pairs with the randomised RandomBiasedAI (whose Java
draws cannot be replayed) must agree with Java on the matchup's winner."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from jaxrts.tournament import metrics as M
from jaxrts.tournament.config import config_from_dict
from jaxrts.tournament.runner import run_tournament
from tests.tournament.java_reference import java_game

pytestmark = pytest.mark.java

BOTS = ["PassiveAI", "WorkerRush", "LightRush", "HeavyRush", "RangedRush", "RandomBiasedAI"]
MAPS = ["maps/8x8/basesWorkers8x8A.xml", "maps/16x16/basesWorkers16x16A.xml"]
GAMES = 10


def test_six_bot_tournament_reproduces_java(java, tmp_path):
    from jaxrts.agents.registry import get_bot

    cfg = config_from_dict({"maps": MAPS, "agents": BOTS, "games_per_matchup": GAMES,
                            "output_dir": str(tmp_path), "chunk_steps": 1000,
                            "alpha_sweep": [0.1, 1.0, 10.0]})
    recs = run_tournament(cfg, progress=False)
    assert len(recs) == len(MAPS) * 15 * GAMES
    assert (tmp_path / "report.json").exists() and (tmp_path / "standings.pdf").exists()
    for m in MAPS:
        stem = m.split("/")[-1][:-4]
        limit = cfg.cycles_for(m)
        for a, b in itertools.combinations(BOTS, 2):
            games = [r for r in recs if r.map == stem and {r.agent_a, r.agent_b} == {a, b}]
            assert len(games) == GAMES
            if get_bot(a).deterministic and get_bot(b).deterministic:
                for p0, p1 in ((a, b), (b, a)):
                    ref = java_game(m, get_bot(p0).java_class.split(".")[-1],
                                    get_bot(p1).java_class.split(".")[-1], limit)
                    got = {(r.winner, r.cycles) for r in games if r.agent_p0 == p0}
                    assert got == {ref}, f"{stem} {p0} vs {p1}: JAX {got}, Java {ref}"
            else:
                W, _ = M.win_rate_matrix(games, [a, b])
                java_score = 0.0
                for g in range(GAMES):
                    p0, p1 = (a, b) if g % 2 == 0 else (b, a)
                    w, _ = java_game(m, _java(p0), _java(p1), limit, seed=g)
                    java_score += 0.5 if w < 0 else float((w == 0) == (p0 == a))
                Wj = java_score / GAMES
                assert np.sign(round(W[0, 1] - 0.5, 9)) == np.sign(round(Wj - 0.5, 9)), (
                    f"{stem} {a} vs {b}: JAX win rate {W[0, 1]}, Java {Wj}")


def _java(name):
    from jaxrts.agents.registry import get_bot

    return get_bot(name).java_class.split(".")[-1]

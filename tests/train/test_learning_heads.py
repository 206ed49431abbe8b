"""Learning check for the value side (issue 20): triple value heads + PopArt still learn.

At the scale and compiled shape of the existing learning test (`test_learning.LEARN`: a small
U-Net on basesWorkers8x8A with a 1,000-cycle cap, 16 PassiveAI envs, 40,000 steps), the run with
`--triple-value-heads --popart` is evaluated against RandomBiasedAI over 40 games (20 per seat,
every game played out, stochastic sampling): it must win at least 70% of them. The same run with
the flags off must then be within 15 points (6 games) of it (`slow`: a second training run).

Each run is a subprocess with XLA's multi-threaded Eigen pool off, as the existing learning test
(float results, and so the games, can depend on the threading). The evaluation plays RandomBiasedAI
and PassiveAI in one batch (40 games each); the PassiveAI games are reported, not asserted.

Measured on the shared 2-core CPU (2026-12-21, load ~11, so the times are not CI's): with the
flags on, RandomBiasedAI 30/40 won (8 draws, 2 losses), PassiveAI 38/40, after 39,936 steps
(1,720 s of compile and training at that load, 169 s of evaluation); with the flags off,
RandomBiasedAI 31/40 (7 draws, 2 losses), PassiveAI 40/40 (473 s of compile and training, the
load had dropped; 251 s of evaluation): 1 game, 2.5 points apart.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.train.test_learning import REPO_ROOT

EVAL_GAMES = 40
EVAL_BOT = "randomBiasedAI"

SCRIPT = r"""
import json, sys, time
import jax
from tests.conftest import configure_jax_cache
configure_jax_cache()
from jaxrts.train import ppo, trainer as T
from jaxrts.train.rollout import registry_bots
from tests.train.test_learning import LEARN
from tests.train.test_learning_heads import EVAL_GAMES, EVAL_BOT
flags = sys.argv[1] == "on"
cfg = LEARN.replace(triple_value_heads=True, popart=True) if flags else LEARN
t0 = time.time()
bots = registry_bots()
tr = ppo.make_trainer(cfg, bots=bots)
runner, metrics = jax.jit(tr.train)(jax.random.PRNGKey(cfg.seed))
jax.block_until_ready(runner)
t1 = time.time()
res = T.make_evaluator(tr, bots, (EVAL_BOT, "passiveAI"), EVAL_GAMES)(runner.params, jax.random.PRNGKey(101))
print(json.dumps({"flags": flags, "result": res[EVAL_BOT], "passive": res["passiveAI"],
                  "train_s": t1 - t0, "total_s": time.time() - t0}))
"""


def _train_and_evaluate(flags: str) -> dict:
    env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip())
    proc = subprocess.run([sys.executable, "-c", SCRIPT, flags], cwd=REPO_ROOT, env=env, capture_output=True,
                          text=True, timeout=3000)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def flags_on():
    return _train_and_evaluate("on")


def test_triple_heads_and_popart_beat_random_biased_ai(flags_on):
    res = flags_on["result"]
    print(flags_on)
    assert res["games"] == EVAL_GAMES
    assert res["wins"] >= 0.7 * EVAL_GAMES, flags_on


@pytest.mark.slow
def test_triple_heads_and_popart_within_15_points_of_flags_off(flags_on):
    off = _train_and_evaluate("off")
    print(flags_on, off)
    assert off["result"]["games"] == EVAL_GAMES
    # Both played the same number of games: 15 points of 40 games is 6 games.
    assert abs(flags_on["result"]["wins"] - off["result"]["wins"]) <= round(0.15 * EVAL_GAMES), (flags_on, off)

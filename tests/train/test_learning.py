"""Learning test (issue 6): on basesWorkers8x8A with a 1,000-cycle cap, a small network trained
by the compiled PPO loop for a fixed step budget beats PassiveAI in at least 80% of games and by
at least 30 points more than the untrained (random) policy, both measured with the thesis's
evaluation protocol (half the games on each seat, stochastic sampling, every game played out).

Measured on the 2-core CPU (2026-12-15, quiet): the untrained network wins 27/40, the trained
one 39/40 after 79,872 steps (188 s of training, 221 s for the whole test), exactly the 30
points the issue asks for. The points are compared as game counts (both sides play the same
number of games), so "at least 30 points" is not lost to float rounding. It stays under `slow`:
at the boundary a CPU whose XLA code rounds differently could fall one game short, and its
3-4 minutes do not fit beside the other training tests in the issue's CI budget.

It runs in a subprocess with XLA's multi-threaded Eigen pool off, the setting it was calibrated
with (float results, and so the games, can depend on the threading).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]

LEARN_SCRIPT = r"""
import json, sys, time
import jax
from tests.conftest import configure_jax_cache
configure_jax_cache()
from jaxrts.train import ppo, trainer as T
from jaxrts.train.rollout import registry_bots
from tests.train.test_learning import LEARN, EVAL_GAMES
bots = registry_bots()
tr = ppo.make_trainer(LEARN, bots=bots)
evaluate = T.make_evaluator(tr, bots, ("passiveAI",), EVAL_GAMES)
key = jax.random.PRNGKey(LEARN.seed)
runner = jax.jit(tr.init)(key)
t0 = time.time()
random_res = evaluate(runner.params, jax.random.PRNGKey(100))["passiveAI"]
t1 = time.time()
runner, metrics = jax.jit(tr.train)(key)
jax.block_until_ready(runner)
t2 = time.time()
trained_res = evaluate(runner.params, jax.random.PRNGKey(101))["passiveAI"]
print(json.dumps({"random": random_res, "trained": trained_res, "eval_s": t1 - t0, "train_s": t2 - t1,
                  "steps": LEARN.num_updates * LEARN.batch_size}))
"""

from jaxrts.train.config import TrainConfig  # noqa: E402

LEARN = TrainConfig(exp_name="learning-test", map="maps/8x8/basesWorkers8x8A.xml", architecture="unet",
                    arch_channels=8, opponents="passiveAI:16", max_steps=1000, num_steps=64,
                    num_minibatches=4, update_epochs=4, learning_rate=5e-3, total_timesteps=80_000)
EVAL_GAMES = 40


@pytest.mark.slow
def test_trained_policy_beats_passive_ai():
    env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip())
    proc = subprocess.run([sys.executable, "-c", LEARN_SCRIPT], cwd=REPO_ROOT, env=env, capture_output=True,
                          text=True, timeout=3000)
    assert proc.returncode == 0, proc.stderr[-4000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    random_wr = res["random"]["wins"] / res["random"]["games"]
    trained_wr = res["trained"]["wins"] / res["trained"]["games"]
    print(f"random {random_wr:.2f}, trained {trained_wr:.2f} after {res['steps']} steps "
          f"({res['train_s']:.0f} s training)")
    assert res["trained"]["games"] == EVAL_GAMES
    assert trained_wr >= 0.8, res
    assert res["trained"]["wins"] - res["random"]["wins"] >= round(0.3 * EVAL_GAMES), res

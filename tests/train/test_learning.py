"""Learning test (issue 6): on basesWorkers8x8A with a 1,000-cycle cap, a random policy's win
rate against PassiveAI is measured, then a small network trained by the compiled PPO loop for a
fixed step budget must win at least 80% of its games and at least 30 points more than random,
all with the thesis's evaluation protocol (half the games on each seat, every game played out,
stochastic sampling).

The random policy is MicroRTS's own, `RandomAI`: each free unit picks uniformly among its legal
unit-actions. The untrained network is measured too and must be beaten, but it is not the
30-point baseline: its factored policy samples the action *type* first, near-uniformly among the
valid ones, so a unit beside an enemy attacks with probability about 1/2 to 1/6 each time it is
free (RandomAI: one in its dozen-odd unit-actions), and it already beats the passive opponent in
two games of three, which would leave the 30 points to a coin flip.

Measured on the 2-core CPU (2026-12-15, load ~6): RandomAI wins 8/40, the untrained network
27/40, the trained one 39/40 after 39,936 steps. Points are compared as game counts (both sides
play the same number of games), so nothing is lost to float rounding.

It runs in a subprocess with XLA's multi-threaded Eigen pool off, the setting it was calibrated
with (float results, and so the games, can depend on the threading).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax

REPO_ROOT = Path(__file__).resolve().parents[2]

LEARN_SCRIPT = r"""
import json, sys, time
import jax
from tests.conftest import configure_jax_cache
configure_jax_cache()
from jaxrts.train import ppo, trainer as T
from jaxrts.train.rollout import registry_bots
from tests.train.test_learning import LEARN, EVAL_GAMES, random_ai_wins
t0 = time.time()
random_ai = random_ai_wins(LEARN.map, LEARN.max_steps, EVAL_GAMES)
bots = registry_bots()
tr = ppo.make_trainer(LEARN, bots=bots)
evaluate = T.make_evaluator(tr, bots, ("passiveAI",), EVAL_GAMES)
key = jax.random.PRNGKey(LEARN.seed)
runner = jax.jit(tr.init)(key)
t1 = time.time()
untrained = evaluate(runner.params, jax.random.PRNGKey(100))["passiveAI"]
runner, metrics = jax.jit(tr.train)(key)
jax.block_until_ready(runner)
t2 = time.time()
trained = evaluate(runner.params, jax.random.PRNGKey(101))["passiveAI"]
print(json.dumps({"random_ai": random_ai, "untrained": untrained, "trained": trained,
                  "random_ai_s": t1 - t0, "train_s": t2 - t1, "total_s": time.time() - t0,
                  "steps": LEARN.num_updates * LEARN.batch_size}))
"""

from jaxrts.train.config import TrainConfig  # noqa: E402

LEARN = TrainConfig(exp_name="learning-test", map="maps/8x8/basesWorkers8x8A.xml", architecture="unet",
                    arch_channels=8, opponents="passiveAI:16", max_steps=1000, num_steps=64,
                    num_minibatches=4, update_epochs=4, learning_rate=5e-3, total_timesteps=40_000)
EVAL_GAMES = 40


def random_ai_wins(map_path: str, cap: int, games: int) -> dict:
    """MicroRTS's random policy, `RandomAI` (each free unit picks uniformly among its legal
    unit-actions), against PassiveAI: `games` games, half on each seat, to the win or the cap."""
    from jaxrts.agents.passive import PASSIVE
    from jaxrts.agents.random_bots import random_ai
    from jaxrts.agents.runner import play_games
    from jaxrts.compile_options import jit
    from jaxrts.env.maps import load_map

    params = load_map(map_path)
    half = games // 2

    def play(key):
        k0, k1 = jax.random.split(key)
        as_p0 = play_games(params, random_ai, PASSIVE, half, key=k0, max_cycles=cap)
        as_p1 = play_games(params, PASSIVE, random_ai, half, key=k1, max_cycles=cap)
        return as_p0.winner, as_p1.winner

    w0, w1 = jax.device_get(jit(play, fast=True)(jax.random.PRNGKey(7)))
    wins = int((w0 == 0).sum() + (w1 == 1).sum())
    draws = int((w0 < 0).sum() + (w1 < 0).sum())
    return {"wins": wins, "draws": draws, "losses": games - wins - draws, "games": games}


def test_trained_policy_beats_passive_ai():
    env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip())
    proc = subprocess.run([sys.executable, "-c", LEARN_SCRIPT], cwd=REPO_ROOT, env=env, capture_output=True,
                          text=True, timeout=3000)
    assert proc.returncode == 0, proc.stderr[-4000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    print({k: res[k] for k in ("random_ai", "untrained", "trained", "steps", "train_s", "total_s")})
    trained, random_ai, untrained = res["trained"], res["random_ai"], res["untrained"]
    assert trained["games"] == random_ai["games"] == untrained["games"] == EVAL_GAMES
    # Both sides play the same number of games, so the points are compared as game counts.
    assert trained["wins"] >= 0.8 * EVAL_GAMES, res
    assert trained["wins"] - random_ai["wins"] >= round(0.3 * EVAL_GAMES), res
    assert trained["wins"] > untrained["wins"], res

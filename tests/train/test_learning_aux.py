"""Learning check (slow) for the auxiliary losses and symmetry augmentation: test_learning.py's
run (basesWorkers8x8A, 1,000-cycle cap, 16 PassiveAI envs, the same step budget and protocol)
with `--aux-spatial --aux-unit-count --aux-contrastive --aux-opponent-modeling
--augment-symmetry` must pass the same bar: at least 80% of 40 games won (20 per seat), 30 points
more than RandomAI, and more than the untrained network. Evaluation plays unflipped.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.train.test_learning import EVAL_GAMES, LEARN_SCRIPT, REPO_ROOT

FLAGS = dict(aux_spatial=True, aux_unit_count=True, aux_contrastive=True,
             aux_opponent_modeling=True, augment_symmetry=True)

SCRIPT = LEARN_SCRIPT.replace(
    "from tests.train.test_learning import LEARN, EVAL_GAMES, random_ai_wins",
    "from tests.train.test_learning import LEARN, EVAL_GAMES, random_ai_wins\n"
    "LEARN = LEARN.replace(**json.loads(sys.argv[1]))")


@pytest.mark.slow
def test_aux_losses_and_augmentation_learn():
    assert SCRIPT != LEARN_SCRIPT
    env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip())
    proc = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(FLAGS)], cwd=REPO_ROOT, env=env,
                          capture_output=True, text=True, timeout=3000)
    assert proc.returncode == 0, proc.stderr[-4000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    print({k: res[k] for k in ("random_ai", "untrained", "trained", "steps", "train_s", "total_s")})
    trained, random_ai, untrained = res["trained"], res["random_ai"], res["untrained"]
    assert trained["games"] == random_ai["games"] == untrained["games"] == EVAL_GAMES
    assert trained["wins"] >= 0.8 * EVAL_GAMES, res
    assert trained["wins"] - random_ai["wins"] >= round(0.3 * EVAL_GAMES), res
    assert trained["wins"] > untrained["wins"], res

"""The host loop: an interrupted-and-resumed run is bit-identical to an uninterrupted one; each run
writes config.json, TensorBoard events and its history; a run directory with checkpoints is not
overwritten; evaluation plays every game to its end, half on each seat."""

from __future__ import annotations

import io
import json

import jax
import numpy as np
import pytest

from jaxrts.train import checkpoint as ck
from jaxrts.train import trainer as T
from jaxrts.train.config import ConfigError, load_config
from tests.train.test_ppo import BOTS, SMALL

RUN = SMALL.replace(opponents="passiveAI:4", num_selfplay_envs=0, total_timesteps=3 * 4 * 8,
                    updates_per_chunk=1, eval_interval=2, eval_games=2, final_eval_games=2,
                    eval_bots=("passiveAI",))


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def test_resumed_run_is_bit_identical(tmp_path):
    cfg = RUN.replace(run_dir=str(tmp_path))
    out = io.StringIO()
    gif = tmp_path / "replay.gif"
    full = T.run(cfg.replace(exp_name="full", replay_gif=str(gif)), bots=BOTS, stream=out)
    assert int(full.runner.update) == 3 and len(full.history) == 3
    # The cut and resumed runs reuse the full run's trainer (its traced programs): the same
    # computation, as the config check below and the equal results show.
    again = dict(bots=BOTS, stream=None, trainer=full.trainer)
    cut = T.run(cfg.replace(exp_name="cut"), max_chunks=1, **again)
    assert int(cut.runner.update) == 1 and cut.final_eval is None
    with pytest.raises(ConfigError, match="--resume"):
        T.run(cfg.replace(exp_name="cut"), **again)
    resumed = T.run(cfg.replace(exp_name="cut", resume=True), **again)
    for a, b in zip(_leaves(full.runner), _leaves(resumed.runner)):
        np.testing.assert_array_equal(a, b)
    assert [h["update"] for h in resumed.history] == [1, 2, 3]
    assert resumed.history[-1]["losses/loss"] == full.history[-1]["losses/loss"]
    assert resumed.final_eval == full.final_eval
    # A resumed run with a changed hyperparameter is refused, naming it.
    with pytest.raises(ck.CheckpointError, match="learning_rate"):
        T.run(cfg.replace(exp_name="cut", resume=True, learning_rate=1e-3), bots=BOTS, stream=None)
    # A trainer is only reused for the same computation.
    with pytest.raises(ConfigError, match="another computation: learning_rate"):
        T.run(cfg.replace(exp_name="cut", resume=True, learning_rate=1e-3), **again)

    run_dir = tmp_path / "full"
    assert load_config(run_dir) == cfg.replace(exp_name="full", replay_gif=str(gif))
    assert gif.stat().st_size > 0 and "replay:" in out.getvalue()
    # The replay game is also a version-2 trace that re-steps to every recorded cycle.
    from jaxrts.replay.trace import load_trace, restep
    trace = load_trace(run_dir / "replays" / "final_vs_passiveAI.npz")
    assert (trace.agent_p0, trace.input_kind(0), trace.input_kind(1)) == ("learner", "rows", "list")
    again = restep(trace, fast_compile=True)
    assert all(np.array_equal(again[k], v) for k, v in trace.frames.items())
    assert list((run_dir / "tb").glob("events.out.tfevents.*"))
    hist = json.loads((run_dir / T.HISTORY_FILE).read_text())
    assert [h["update"] for h in hist] == [1, 2, 3] and "eval/passiveAI" in hist[1]
    final = json.loads((run_dir / "final_eval.json").read_text())
    assert final["passiveAI"]["games"] == 2
    assert sum(final["passiveAI"][k] for k in ("wins", "draws", "losses")) == 2
    line = out.getvalue()
    assert "SPS" in line and "ETA" in line and "final evaluation" in line

"""The divergence guard and the trainer's door: a run that diverges stops at its last finite state
(rc != 0, the update, step and term named); `skip` drops the update; a non-finite checkpoint is
refused by the loader and the tournament, naming the leaf; a corrupt newest checkpoint is set
aside and the run resumes from the previous one, bit-identical to an uninterrupted run; the
command line prints one `error:` line with rc 2."""

from __future__ import annotations

import io
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.train import checkpoint as ck
from jaxrts.train import guard as guard_lib
from jaxrts.train import trainer as T
from jaxrts.train.config import ConfigError
from tests.train.test_ppo import BOTS, SMALL

# Four updates of one chunk each; learning rate 10 makes the tiny U-Net's loss non-finite
# within them (from the second update here, as in the README job).
DIVERGE = SMALL.replace(opponents="passiveAI:4", num_selfplay_envs=0, total_timesteps=4 * 4 * 8,
                        updates_per_chunk=2, eval_interval=0, final_eval_games=0, learning_rate=10.0,
                        anneal_lr=False)


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


@pytest.fixture(scope="module")
def diverged(tmp_path_factory):
    """The learning-rate-10 run with the default guard (`stop`): the error and the run dir."""
    cfg = DIVERGE.replace(run_dir=str(tmp_path_factory.mktemp("div")), exp_name="lr10")
    with pytest.raises(T.DivergenceError) as err:
        T.run(cfg, bots=BOTS, stream=None, tensorboard=False)
    return cfg, str(err.value)


def test_divergent_run_stops_at_the_last_finite_update(diverged):
    cfg, message = diverged
    run_dir = Path(cfg.run_dir) / cfg.exp_name
    newest = ck.latest(run_dir)
    meta = ck.read_meta(newest)
    last = meta["update"]
    assert f"update {last + 1} " in message and "non-finite" in message and str(newest) in message
    assert f"steps {last * cfg.batch_size}-{(last + 1) * cfg.batch_size}" in message
    assert any(t in message for t in guard_lib.CHECKED)
    # The newest checkpoint is the last finite state and restores (the loader refuses NaNs).
    from jaxrts.train import ppo  # noqa: PLC0415

    trainer = ppo.make_trainer(cfg, bots=BOTS)
    state, _ = ck.restore(newest, jax.eval_shape(trainer.init, jax.random.PRNGKey(cfg.seed)), cfg)
    assert int(state.update) == last and not ck.nonfinite_leaves(state.params)
    assert int(state.guard.diverged_at) == last + 1


def test_cli_exits_nonzero_with_one_line(diverged, tmp_path, capsys):
    cfg, _ = diverged
    args = ["--exp-name", "cli", "--run-dir", str(tmp_path), "--map", cfg.map, "--architecture", "unet",
            "--arch-channels", "8", "--opponents", "passiveAI:4", "--num-steps", "8", "--num-minibatches", "2",
            "--total-timesteps", str(cfg.total_timesteps), "--max-steps", "6", "--learning-rate", "10",
            "--no-anneal-lr", "--updates-per-chunk", "2", "--final-eval-games", "0", "--xla-fast-compile"]
    rc = T.main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == T.EXIT_DIVERGED
    assert len(err) == 1 and err[0].startswith("error: update ") and "non-finite" in err[0]
    # A config error: one line, rc 2, no traceback; --debug shows the traceback instead.
    assert T.main(args[:-1] + ["--gamma", "1.5"]) == T.EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: gamma must be in [0, 1]")
    with pytest.raises(ConfigError):
        T.main(args[:-1] + ["--gamma", "1.5", "--debug"])


def test_skip_drops_nonfinite_updates_and_off_keeps_them():
    from jaxrts.train import ppo  # noqa: PLC0415

    key = jax.random.PRNGKey(DIVERGE.seed)
    skip = ppo.make_trainer(DIVERGE.replace(on_nonfinite="skip"), bots=BOTS)
    update = jax.jit(skip.update)
    runner = jax.jit(skip.init)(key)
    dropped = 0
    for _ in range(4):
        before = runner
        runner, metrics = update(before)
        assert int(runner.update) == int(before.update) + 1  # the run moves on either way
        if float(metrics["nonfinite"]):
            dropped += 1
            # A skipped update leaves the parameters and optimiser state as they were.
            for a, b in zip(_leaves((before.params, before.opt_state)), _leaves((runner.params, runner.opt_state))):
                np.testing.assert_array_equal(a, b)
        assert not ck.nonfinite_leaves(runner.params) and int(runner.guard.diverged_at) == 0
    assert dropped >= 1 and int(runner.guard.skipped) == dropped
    # Without the guard the same updates end with non-finite parameters.
    off = ppo.make_trainer(DIVERGE.replace(on_nonfinite="off"), bots=BOTS)
    update_off = jax.jit(off.update)
    runner = jax.jit(off.init)(key)
    for _ in range(4):
        runner, metrics = update_off(runner)
        assert "nonfinite" not in metrics
    assert ck.nonfinite_leaves(runner.params)


def test_nonfinite_checkpoint_is_refused_by_loader_and_tournament(diverged, tmp_path):
    from jaxrts.tournament.agents import AgentError, build_jax_agent  # noqa: PLC0415
    from jaxrts.tournament.config import AgentSpec  # noqa: PLC0415
    from jaxrts.train import policy as policy_lib  # noqa: PLC0415
    from jaxrts.train import ppo  # noqa: PLC0415

    cfg, _ = diverged
    cfg = cfg.replace(run_dir=str(tmp_path), exp_name="nan")
    trainer = ppo.make_trainer(cfg, bots=BOTS)
    runner = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    leaves, treedef = jax.tree.flatten(runner.params)
    leaves[0] = jnp.full_like(leaves[0], jnp.nan)
    runner = runner.replace(params=jax.tree.unflatten(treedef, leaves))
    from jaxrts.train.config import save_config  # noqa: PLC0415

    run_dir = tmp_path / "nan"
    save_config(cfg, run_dir)
    path = ck.save(run_dir, 1, runner, cfg)
    leaf = ck.nonfinite_leaves(runner.params)[0]
    with pytest.raises(ck.CheckpointError, match="non-finite.*" + leaf.replace("[", r"\[").replace("]", r"\]")):
        policy_lib.load_policy(run_dir)
    with pytest.raises(ck.CheckpointError, match="non-finite"):
        ck.restore(path, jax.eval_shape(trainer.init, jax.random.PRNGKey(0)), cfg)
    with pytest.raises(AgentError, match="non-finite network parameters"):
        build_jax_agent(AgentSpec(name="nan", type="checkpoint", path=str(run_dir)))


def test_corrupt_newest_checkpoint_is_set_aside_and_resume_is_bit_identical(tmp_path):
    cfg = DIVERGE.replace(learning_rate=1e-3, total_timesteps=3 * 4 * 8, updates_per_chunk=1,
                          run_dir=str(tmp_path))
    full = T.run(cfg.replace(exp_name="full"), bots=BOTS, stream=None, tensorboard=False)
    again = dict(bots=BOTS, stream=None, tensorboard=False, trainer=full.trainer)
    T.run(cfg.replace(exp_name="cut"), max_chunks=2, **again)
    run_dir = tmp_path / "cut"
    newest = ck.latest(run_dir)
    assert newest.name.endswith("2")
    victim = max((p for p in (newest / ck.STATE_DIR).rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 2])
    out = io.StringIO()
    resumed = T.run(cfg.replace(exp_name="cut", resume=True), **dict(again, stream=out))
    assert (newest.parent / (newest.name + ".corrupt-1")).is_dir()
    text = out.getvalue()
    assert "corrupt" in text and "renamed it " + newest.name + ".corrupt-1" in text
    assert "resuming from the newest intact checkpoint" in text and "update 1" in text
    for a, b in zip(_leaves(full.runner), _leaves(resumed.runner)):
        np.testing.assert_array_equal(a, b)
    assert [h["update"] for h in resumed.history] == [1, 2, 3]
    # With no intact checkpoint left, resume says so and what to do.
    for p in ck.list_checkpoints(run_dir):
        (p / ck.META_FILE).write_text("{not json")
    with pytest.raises(ck.CheckpointError, match="no intact checkpoint.*without --resume"):
        T.run(cfg.replace(exp_name="cut", resume=True), **again)
    assert not ck.list_checkpoints(run_dir, all_dirs=True)


def test_map_without_units_and_uneven_timesteps(tmp_path, capsys):
    from jaxrts.train.config import validate  # noqa: PLC0415

    src = (Path(__file__).resolve().parents[2] / "maps/8x8/basesWorkers8x8A.xml").read_text()
    start, end = src.index("<units>"), src.index("</units>")
    empty = tmp_path / "empty.xml"
    empty.write_text(src[: start] + "<units>" + src[end:])
    with pytest.raises(ConfigError, match="own no unit"):
        validate(SMALL.replace(map=str(empty)), ported=frozenset(BOTS))
    # The corrupt-resume test's program (3 updates, one per chunk), with 5 steps too many.
    cfg = DIVERGE.replace(learning_rate=1e-3, total_timesteps=3 * 4 * 8 + 5, updates_per_chunk=1,
                          run_dir=str(tmp_path), exp_name="uneven")
    T.run(cfg, bots=BOTS, stream=io.StringIO(), tensorboard=False, max_chunks=1)
    err = capsys.readouterr().err
    assert err.count("warning:") == 1 and "3 updates = 96 steps will run" in err
    doc = json.loads((tmp_path / "uneven" / "config.json").read_text())
    assert doc["config"]["total_timesteps"] == 3 * 4 * 8 + 5
    # config.json records the map file the run resolved and its SHA-256.
    import hashlib  # noqa: PLC0415

    [rec] = doc["derived"]["maps"]
    assert rec["map"] == cfg.map and Path(rec["path"]).is_file()
    assert rec["sha256"] == hashlib.sha256(Path(rec["path"]).read_bytes()).hexdigest()


def test_a_diverged_seed_freezes_while_the_other_seeds_go_on():
    """Under the seeds' vmap each seed carries its own guard: a seed whose parameters are
    non-finite is frozen at its state (the update counter does not move) while the other trains."""
    from jaxrts.train import ppo  # noqa: PLC0415

    trainer = ppo.make_trainer(DIVERGE.replace(learning_rate=1e-3), bots=BOTS)
    runners = jax.lax.map(trainer.init, jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(2)]))
    leaves, treedef = jax.tree.flatten(runners.params)
    leaves[0] = leaves[0].at[0].set(jnp.nan)  # seed 0's first parameter leaf
    runners = runners.replace(params=jax.tree.unflatten(treedef, leaves))
    chunk = jax.jit(jax.vmap(lambda r: trainer.update_chunk(r, 2)))
    out, _ = chunk(runners)
    assert np.asarray(out.update).tolist() == [0, 2]
    assert np.asarray(out.guard.diverged_at).tolist() == [1, 0]
    assert guard_lib.CHECKED[int(out.guard.term[0])] == "loss"
    frozen = lambda r: jax.tree.map(lambda x: x[0], (r.params, r.opt_state, r.env_states, r.key, r.update))  # noqa: E731
    for a, b in zip(_leaves(frozen(runners)), _leaves(frozen(out))):
        np.testing.assert_array_equal(a, b)
    assert not ck.nonfinite_leaves(jax.tree.map(lambda x: x[1], out.params))

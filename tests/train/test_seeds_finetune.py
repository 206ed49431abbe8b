"""`--num-seeds N` through the host loop and `--init-from` (issue 20, items 6-7).

One 3-seed run of the host loop's small configuration (test_trainer's) is shared by the tests:
each seed writes its own run directory `seed_<value>/` (config, TensorBoard, history,
checkpoints, final evaluation) and equals its single-seed run to float rounding; a multi-seed
run cut after one chunk and resumed is bit-identical to the uncut one; a seed's checkpoint then
seeds a fine-tuning run, which starts from exactly that network with a fresh optimiser at update
0, and a fine-tuning config whose network has other shapes is refused naming the field.
"""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

from jaxrts.compile_options import jit
from jaxrts.train import checkpoint as ck
from jaxrts.train import ppo
from jaxrts.train import trainer as T
from jaxrts.train.config import ConfigError, load_config, parse_cli
from tests.train.test_ppo import BOTS, SMALL
from tests.train.test_trainer import RUN

MULTI = RUN.replace(total_timesteps=2 * 4 * 8, num_seeds=3, seed=4, exp_name="multi")


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


@pytest.fixture(scope="module")
def multi(tmp_path_factory):
    root = tmp_path_factory.mktemp("seeds")
    cfg = MULTI.replace(run_dir=str(root))
    return cfg, T.run(cfg, bots=BOTS, stream=None)


def test_each_seed_writes_its_own_run(multi):
    cfg, res = multi
    assert [r.run_dir.name for r in res.seeds] == ["seed_4", "seed_5", "seed_6"]
    assert load_config(res.run_dir) == cfg
    for i, r in enumerate(res.seeds):
        assert r.run_dir.parent == res.run_dir
        assert load_config(r.run_dir) == T.seed_config(cfg, i)
        assert list((r.run_dir / "tb").glob("events.out.tfevents.*"))
        assert [h["update"] for h in json.loads((r.run_dir / T.HISTORY_FILE).read_text())] == [1, 2]
        assert "eval/passiveAI" in r.history[-1]
        assert json.loads((r.run_dir / T.FINAL_EVAL_FILE).read_text())["passiveAI"]["games"] == 2
        assert [p.name for p in ck.list_checkpoints(r.run_dir)] == ["update_000000001", "update_000000002"]
        assert int(r.runner.update) == 2
    # The seeds differ.
    a, b = (np.concatenate([x.ravel() for x in _leaves(r.runner.params)]) for r in res.seeds[:2])
    assert not np.array_equal(a, b)


def test_each_seed_equals_its_single_seed_run(multi):
    cfg, res = multi
    for i, seeded in enumerate(res.seeds):
        single = T.run(T.seed_config(cfg, i).replace(exp_name=f"single_{i}"), bots=BOTS, stream=None,
                       final_eval=False, trainer=res.trainer)
        for a, b in zip(_leaves(single.runner), _leaves(seeded.runner)):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
        assert [h["update"] for h in single.history] == [1, 2]


def test_multi_seed_run_resumes_bit_identically(multi):
    cfg, res = multi
    cut = cfg.replace(exp_name="cut")
    first = T.run(cut, bots=BOTS, stream=None, max_chunks=1, trainer=res.trainer)
    assert np.asarray(first.runner.update).tolist() == [1, 1, 1]
    with pytest.raises(ConfigError, match="--resume"):
        T.run(cut, bots=BOTS, stream=None, trainer=res.trainer)
    resumed = T.run(cut.replace(resume=True), bots=BOTS, stream=None, trainer=res.trainer)
    for a, b in zip(_leaves(res.runner), _leaves(resumed.runner)):
        np.testing.assert_array_equal(a, b)
    assert [r.final_eval for r in resumed.seeds] == [r.final_eval for r in res.seeds]


def test_num_seeds_on_the_command_line():
    c = parse_cli(["--num-seeds", "3", "--map", "maps/8x8/basesWorkers8x8A.xml", "--architecture", "unet",
                   "--opponents", "passiveAI:2", "--num-steps", "8", "--num-minibatches", "2",
                   "--total-timesteps", "16"],
                  ported=frozenset(BOTS))
    assert c.num_seeds == 3
    with pytest.raises(ConfigError, match="num_seeds"):
        parse_cli(["--num-seeds", "0"], ported=frozenset(BOTS))
    with pytest.raises(ConfigError, match="replay_gif"):
        T.run(MULTI.replace(replay_gif="x.gif"), bots=BOTS, stream=None)


def test_init_from_reproduces_the_source_network(multi):
    cfg, res = multi
    source = res.seeds[1]
    ckpt_dir = ck.list_checkpoints(source.run_dir)[-1]
    tune = RUN.replace(run_dir=cfg.run_dir, exp_name="tune", seed=11, learning_rate=1e-3)
    for where in (str(source.run_dir), str(ckpt_dir)):
        tr = ppo.make_trainer(tune.replace(init_from=where), bots=BOTS)
        r0 = jax.device_get(jit(tr.init, fast=True)(jax.random.PRNGKey(tune.seed)))
        for a, b in zip(_leaves(r0.params), _leaves(source.runner.params)):
            np.testing.assert_array_equal(a, b)
        assert int(r0.update) == 0
        # A fresh optimiser: Adam's moments start at zero, its count at 0.
        assert all(not np.any(x) for x in _leaves(r0.opt_state))


@pytest.mark.parametrize("changes, field", [
    (dict(arch_channels=16), "arch_channels"),
    (dict(triple_value_heads=True), "triple_value_heads"),
    (dict(architecture="unet_entity"), "architecture"),
])
def test_init_from_refuses_other_shapes(multi, changes, field):
    _, res = multi
    with pytest.raises(ConfigError, match=f"init_from.*{field}"):
        ppo.make_trainer(RUN.replace(init_from=str(res.seeds[0].run_dir), **changes), bots=BOTS)


def test_init_from_refuses_what_is_not_a_run(tmp_path):
    with pytest.raises(ck.CheckpointError, match="does not exist"):
        ppo.make_trainer(RUN.replace(init_from=str(tmp_path / "nowhere")), bots=BOTS)
    with pytest.raises(ck.CheckpointError, match="neither a run directory"):
        ppo.make_trainer(RUN.replace(init_from=str(tmp_path)), bots=BOTS)


@pytest.mark.slow
def test_seeds_under_map_equal_single_runs_bit_for_bit():
    """`ppo.train_seeds(mode="map")`: each seed's whole run inside one program is the single-seed
    run bit for bit."""
    trainer = ppo.make_trainer(SMALL, bots=BOTS)
    keys = ppo.seed_keys(SMALL.replace(num_seeds=3))
    mapped = jax.device_get(jit(lambda k: ppo.train_seeds(trainer, k, mode="map"), fast=True)(keys))
    train = jit(trainer.train, fast=True)
    for s in range(3):
        single = jax.device_get(train(keys[s]))
        for a, b in zip(_leaves(single), _leaves(jax.tree.map(lambda x: x[s], mapped))):
            np.testing.assert_array_equal(a, b)

"""Checkpoints: exact round trip; incompatible configs, layouts and corrupt files are refused
with a message naming the problem, and nothing is half-loaded."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from jaxrts.train import checkpoint as ck
from jaxrts.train.config import TrainConfig


@struct.dataclass
class Toy:
    params: dict
    key: jnp.ndarray
    bot: tuple
    update: jnp.ndarray


def toy(seed=0, width=3):
    k = jax.random.PRNGKey(seed)
    return Toy(params={"w": jax.random.normal(k, (width, 2)), "b": jnp.arange(2, dtype=jnp.int16)},
               key=jax.random.split(k)[0], bot=((), jnp.array([True, False])), update=jnp.int32(7))


CFG = TrainConfig(exp_name="a", learning_rate=1e-4)


def _equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert jax.tree.structure(a) == jax.tree.structure(b) and len(la) == len(lb)
    for x, y in zip(la, lb):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_round_trip_and_latest(tmp_path):
    s = toy(1)
    path = ck.save(tmp_path, 7, s, CFG, host={"global_step": 123})
    assert ck.latest(tmp_path) == path
    back, meta = ck.restore(path, toy(2), CFG.replace(exp_name="renamed", eval_interval=5))
    _equal(back, s)
    assert meta["host"] == {"global_step": 123} and meta["update"] == 7
    for u in (8, 9, 10):
        ck.save(tmp_path, u, toy(u), CFG, keep=3)
    assert [p.name for p in ck.list_checkpoints(tmp_path)] == [f"update_{u:09d}" for u in (8, 9, 10)]


def test_incompatible_config_is_refused(tmp_path):
    path = ck.save(tmp_path, 1, toy(), CFG)
    with pytest.raises(ck.CheckpointError, match="learning_rate.*0.0001.*0.0002"):
        ck.restore(path, toy(), CFG.replace(learning_rate=2e-4))
    with pytest.raises(ck.CheckpointError, match="num_steps"):
        ck.restore(path, toy(), CFG.replace(num_steps=256))


def test_layout_mismatch_is_refused(tmp_path):
    path = ck.save(tmp_path, 1, toy(width=3), CFG)
    with pytest.raises(ck.CheckpointError, match=r"layout differs.*\['w'\]"):
        ck.restore(path, toy(width=4), CFG)
    with pytest.raises(ck.CheckpointError, match="leaves saved"):
        ck.restore(path, {"only": jnp.zeros(2)}, CFG)


def _state_files(path):
    return sorted(p for p in (path / ck.STATE_DIR).rglob("*") if p.is_file() and p.stat().st_size > 0)


def test_corrupt_files_are_refused(tmp_path):
    path = ck.save(tmp_path, 1, toy(), CFG)
    victim = max(_state_files(path), key=lambda p: p.stat().st_size)
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    with pytest.raises(ck.CheckpointError, match="corrupt or incomplete"):
        ck.restore(path, toy(), CFG)
    path2 = ck.save(tmp_path / "b", 1, toy(), CFG)
    _state_files(path2)[0].unlink()
    with pytest.raises(ck.CheckpointError, match="corrupt or incomplete"):
        ck.restore(path2, toy(), CFG)


def test_bad_or_missing_meta_is_refused(tmp_path):
    path = ck.save(tmp_path, 1, toy(), CFG)
    meta = path / ck.META_FILE
    text = meta.read_text()
    meta.write_text(text[: len(text) // 2])
    with pytest.raises(ck.CheckpointError, match="corrupt"):
        ck.restore(path, toy(), CFG)
    doc = json.loads(text)
    doc["format"] = "something-else"
    meta.write_text(json.dumps(doc))
    with pytest.raises(ck.CheckpointError, match="format"):
        ck.restore(path, toy(), CFG)
    doc["format"] = ck.FORMAT
    doc["config"]["no_such_field"] = 1
    meta.write_text(json.dumps(doc))
    with pytest.raises(ck.CheckpointError, match="no_such_field"):
        ck.restore(path, toy(), CFG)
    meta.unlink()
    with pytest.raises(ck.CheckpointError, match="unfinished"):
        ck.restore(path, toy(), CFG)
    assert ck.latest(tmp_path) is None  # an unfinished checkpoint is never "latest"

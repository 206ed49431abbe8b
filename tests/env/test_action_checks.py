"""Actions are checked at the engine's door: a wrong shape or a non-integer dtype given to
`game.step` and its variants, `env.step` or the gym bridge is a ValueError naming the expected and
the given (at trace time, so under `jit` too), never actions that land on the wrong cells; and a
map path that exists as given wins over the shipped maps, which are the fallback (with a warning)."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.env import env as env_lib
from jaxrts.env import game
from jaxrts.env.maps import MAPS_DIR, MapFallbackWarning, load_map, resolve_map_path
from jaxrts.env.state import ActionList, AgentRows

MAP = "maps/8x8/basesWorkers8x8A.xml"


@pytest.fixture(scope="module")
def params():
    return load_map(MAP)


def _rows(params, cells_delta=0, dtype=jnp.int32):
    cells = params.padded_height * params.padded_width
    return AgentRows(jnp.zeros((cells + cells_delta, 7), dtype))


def test_game_step_refuses_wrong_shapes_and_dtypes(params):
    state = game.init(params)
    good = _rows(params)
    step = jax.jit(game.step)
    for bad, what in ((_rows(params, -1), r"have shape \(64, 7\).*got \(63, 7\)"),
                      (AgentRows(jnp.zeros((64 * 7,), jnp.int32)), r"have shape \(64, 7\).*got \(448,\)"),
                      (AgentRows(jnp.zeros((64, 6), jnp.int32)), r"have shape \(64, 7\).*got \(64, 6\)"),
                      (_rows(params, dtype=jnp.float32), "be integers, got dtype float32")):
        with pytest.raises(ValueError, match="action_p0: AgentRows.rows must " + what):
            game.step(params, state, bad, good)
        with pytest.raises(ValueError, match="action_p1: AgentRows.rows must " + what):
            step(params, state, good, bad)
    with pytest.raises(ValueError, match=r"rows: AgentRows.rows must have shape \(2, 64, 7\)"):
        game.step_self_play(params, state, jnp.zeros((64, 7), jnp.int32))
    with pytest.raises(ValueError, match="learner: AgentRows.rows must be integers"):
        game.step_seated(params, state, _rows(params, dtype=jnp.float32), good, 0)
    with pytest.raises(TypeError, match="AgentRows.rows must be an array, got AgentRows"):
        game.step(params, state, AgentRows(good), good)
    with pytest.raises(TypeError, match="expected AgentRows or ActionList, got ndarray"):
        game.step(params, state, np.zeros((64, 7), np.int32), good)
    lst = ActionList.empty(4)
    with pytest.raises(ValueError, match="ActionList fields must all have shape"):
        game.step(params, state, good, lst.replace(duration=jnp.zeros((3,), jnp.int32)))
    with pytest.raises(ValueError, match="ActionList.target_x must be integers"):
        game.step(params, state, good, lst.replace(target_x=jnp.zeros((4,), jnp.float32)))
    # Right shapes pass, under vmap too (each game sees its own action).
    game.step(params, state, good, lst)
    batched = jax.vmap(game.step, in_axes=(None, None, 0, 0))
    jax.eval_shape(batched, params, state, AgentRows(jnp.zeros((3, 64, 7), jnp.int8)),
                   AgentRows(jnp.zeros((3, 64, 7), jnp.int8)))


def test_env_step_refuses_floats_and_takes_rows_and_lists(params):
    env = env_lib.SelfPlayEnv(env_lib.EnvConfig())
    ep = env_lib.make_params(params)
    key = jax.random.PRNGKey(0)
    _, state = env.reset(key, ep)
    zeros = np.zeros((2, 64, 7), np.int32)
    for bad, what in ((zeros.astype(np.float32), "must be integers, got dtype float32"),
                      (np.full((2, 64, 7), np.nan), "must be integers, got dtype float"),
                      (zeros[:, :-1], r"must have shape \(2, 64, 7\).*got \(2, 63, 7\)")):
        with pytest.raises(ValueError, match="action: AgentRows.rows " + what):
            env.step(key, state, bad, ep)
    with pytest.raises(TypeError, match="expected GridNet rows"):
        env.step(key, state, object(), ep)
    ref = env.step(key, state, jnp.asarray(zeros), ep)
    for other in (AgentRows(jnp.asarray(zeros)), zeros.tolist()):
        out = env.step(key, state, other, ep)
        for a, b in zip(jax.tree.leaves(ref), jax.tree.leaves(out)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_gym_bridge_refuses_float_actions():
    from jaxrts.env.gym_bridge import MicroRTSGridModeVecEnv  # noqa: PLC0415

    env = MicroRTSGridModeVecEnv(num_selfplay_envs=2, map_paths=[MAP], max_steps=10)
    env.reset()
    with pytest.raises(ValueError, match="expected an integer dtype.*got float64"):
        env.step(np.zeros((2, 64 * 7)))
    with pytest.raises(ValueError, match="expected 2 x 448"):
        env.step(np.zeros((2, 63 * 7), np.int64))
    env.close()


def test_existing_map_path_wins_over_the_shipped_maps(tmp_path, monkeypatch):
    local = tmp_path / "8x8" / "basesWorkers8x8A.xml"
    local.parent.mkdir()
    local.write_bytes((MAPS_DIR / "4x4/base4x4.xml").read_bytes())  # another map, of another size
    monkeypatch.chdir(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the local file loads without a fallback warning
        assert resolve_map_path("./8x8/basesWorkers8x8A.xml") == local
        ours = load_map("./8x8/basesWorkers8x8A.xml")
        # A bare name is a request for a shipped map: no warning either.
        assert resolve_map_path("basesWorkers16x16A") == MAPS_DIR / "16x16/basesWorkers16x16A.xml"
    assert int(ours.width) == 4 and int(load_map(MAPS_DIR / "8x8/basesWorkers8x8A.xml").width) == 8
    # A path that does not exist as given falls back to the shipped map, with one warning
    # naming the file loaded.
    with pytest.warns(MapFallbackWarning, match="loaded the shipped map .*16x16/basesWorkers16x16A.xml"):
        load_map("maps/16x16/basesWorkers16x16A.xml")


def test_check_rows_option_reports_out_of_range_components_inside_the_jit(params):
    """Out of range values keep Java's semantics (an unknown type decodes as NONE); the debug
    option reports them from inside the jit, naming the cell and component."""
    ep = env_lib.make_params(params)
    key = jax.random.PRNGKey(0)
    rows = np.zeros((2, 64, 7), np.int32)
    rows[0, 9, 0] = 9  # type 9 on cell 9
    plain = env_lib.SelfPlayEnv(env_lib.EnvConfig())
    debug = env_lib.SelfPlayEnv(env_lib.EnvConfig(check_rows=True))
    _, state = plain.reset(key, ep)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ref = jax.jit(plain.step)(key, state, rows, ep)
        jax.effects_barrier()
    with pytest.warns(env_lib.RowRangeWarning, match="cell 9.*type = 9 is out of range"):
        out = jax.jit(debug.step)(key, state, rows, ep)
        jax.effects_barrier()
    for a, b in zip(jax.tree.leaves(ref), jax.tree.leaves(out)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))

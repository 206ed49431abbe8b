"""Entity tokens: which cells make tokens, slot filling, and the scatter back to the grid.

Computations run in `fast_jit` programs (eager ops compile one by one at the default
optimisation level; see `tests.nets.netutil`)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.nets import entity, layout
from tests.nets.netutil import fast_jit, fill


def test_scatter_sums_units_that_fall_in_one_cell():
    # three units at (0,0), (1,1), (0,1): with stride 2 all land in grid cell (0,0);
    # a fourth at (2,3) lands in (1,1). Token 4 is padding and must add nothing.
    toks = entity.Tokens(x=jnp.zeros((1, 5, 1)), valid=jnp.array([[1, 1, 1, 1, 0]], bool),
                         row=jnp.array([[0, 1, 0, 2, 0]]), col=jnp.array([[0, 1, 1, 3, 0]]))
    deltas = jnp.array([[[1.0, 10.0], [2.0, 20.0], [4.0, 40.0], [8.0, 80.0], [100.0, 100.0]]])
    scatter = fast_jit(entity.scatter_add, static_argnames="stride")
    grid = jnp.ones((1, 2, 2, 2))
    out = np.asarray(scatter(grid, deltas, toks, stride=2))
    np.testing.assert_allclose(out[0, 0, 0], [1 + 1 + 2 + 4, 1 + 10 + 20 + 40])
    np.testing.assert_allclose(out[0, 1, 1], [1 + 8, 1 + 80])
    np.testing.assert_allclose(out[0, 0, 1], [1, 1])
    np.testing.assert_allclose(out[0, 1, 0], [1, 1])
    # stride 1: every unit in its own cell
    grid4 = jnp.zeros((1, 4, 4, 2))
    out1 = np.asarray(scatter(grid4, deltas, toks, stride=1))
    assert out1.sum() == pytest.approx(sum(1 + 10 + 2 + 20 + 4 + 40 + 8 + 80 for _ in [0]))
    np.testing.assert_allclose(out1[0, 1, 1], [2, 20])


def test_slots_fill_in_row_major_order_up_to_max_tokens():
    units = jnp.zeros((2, 12), bool).at[0, jnp.array([1, 4, 5, 11])].set(True).at[1, 3].set(True)
    cells, valid = fast_jit(entity.select_slots, static_argnames="max_tokens")(units, max_tokens=3)
    np.testing.assert_array_equal(cells[0], [1, 4, 5])  # cell 11 is beyond max_tokens
    np.testing.assert_array_equal(valid[0], [True, True, True])
    np.testing.assert_array_equal(valid[1], [True, False, False])
    assert int(cells[1, 0]) == 3


def test_unit_cells_come_from_the_unit_type_planes():
    obs = np.zeros((1, 2, 3, 27), np.uint8)
    obs[0, 0, 0, 14] = 1  # Resource: neutral, no token
    obs[0, 0, 1, 17] = 1  # Worker
    obs[0, 1, 2, 15] = 1  # Base
    obs[0, 1, 0, 11] = 1  # an owner plane alone is not a unit (0.6.0's owner-plane bug)
    obs[0, :, :, 13] = 1 - obs[0, :, :, 14:21].max(-1)  # "empty" plane
    got = entity.unit_cells(jnp.asarray(obs), layout.STANDARD_UNIT_CHANNELS)
    np.testing.assert_array_equal(got[0], [[False, True, False], [False, False, True]])
    with pytest.raises(ValueError, match="out of range"):
        entity.unit_cells(jnp.zeros((1, 2, 2, 10)), layout.STANDARD_UNIT_CHANNELS)


def test_unit_planes_are_the_env_layouts_player_unit_types():
    from jaxrts.env import observation as obs

    std = [obs.STANDARD_GYM_CHANNELS[c] for c in layout.STANDARD_UNIT_CHANNELS]
    ext = [obs.EXTENDED_CHANNELS[c] for c in layout.EXTENDED_UNIT_CHANNELS]
    want = ["type_base", "type_barracks", "type_worker", "type_light", "type_heavy",
            "type_ranged"]
    assert std == want and ext == want


def test_layout_guess_from_channel_count():
    assert layout.default_unit_channels(27) == layout.STANDARD_UNIT_CHANNELS
    assert layout.default_unit_channels(29) == layout.STANDARD_UNIT_CHANNELS
    assert layout.default_unit_channels(4 * 27) == layout.STANDARD_UNIT_CHANNELS
    # FrameStack(4) of the standard encoding with its terrain pair, then the reserved channel.
    assert layout.default_unit_channels(4 * 29) == layout.STANDARD_UNIT_CHANNELS
    assert layout.default_unit_channels(4 * 29 + 1) == layout.STANDARD_UNIT_CHANNELS
    assert layout.default_unit_channels(73) == layout.EXTENDED_UNIT_CHANNELS
    assert layout.default_unit_channels(4 * 73 + 1) == layout.EXTENDED_UNIT_CHANNELS
    with pytest.raises(ValueError, match="50 channels"):
        layout.default_unit_channels(50)


def test_transformer_tokens_see_their_cell_and_padding_is_inert():
    """Token features = raw planes + CNN features + normalised coordinates; a padded slot
    does not change the valid tokens' outputs (it is masked as a key)."""
    et, et8 = entity.EntityTransformer(max_tokens=4), entity.EntityTransformer(max_tokens=8)

    raw = np.zeros((1, 4, 4, 27), np.float32)
    raw[0, 1, 2, 17] = raw[0, 3, 0, 18] = 1.0
    init = lambda key, raw, feats: et.init(key, raw, feats,
                                           entity.unit_cells(raw, layout.STANDARD_UNIT_CHANNELS))
    p = fill(jax.eval_shape(init, jax.random.PRNGKey(1), raw,
                            jax.ShapeDtypeStruct((1, 4, 4, 8), jnp.float32)))

    @fast_jit
    def run(key, p, raw):
        feats = jax.random.normal(key, (1, 4, 4, 8))
        units = entity.unit_cells(raw, layout.STANDARD_UNIT_CHANNELS)
        # more slots (more padding) must leave the valid tokens unchanged
        return et.apply(p, raw, feats, units), et8.apply(p, raw, feats, units)

    toks, toks8 = run(jax.random.PRNGKey(0), p, raw)
    np.testing.assert_array_equal(toks.valid[0], [True, True, False, False])
    np.testing.assert_array_equal(toks.row[0, :2], [1, 3])
    np.testing.assert_array_equal(toks.col[0, :2], [2, 0])
    np.testing.assert_array_equal(toks8.valid[0], [True, True] + [False] * 6)
    np.testing.assert_allclose(toks8.x[0, :2], toks.x[0, :2], rtol=1e-5, atol=1e-5)
    assert p["params"]["projection"]["kernel"].shape == (27 + 8 + 2, 128)

"""The decoder's packed store (`issue._pack_act` / `_unpack_act`): every act the decoder can store
comes back as the int8/int16 fields the state holds."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.env import issue, rules
from jaxrts.env.maps import load_map

MAP = "maps/16x16/basesWorkers16x16A.xml"


def _stored_fields(act):
    """The fields as `GameState` stores them (the dtypes of `action_type` ... `action_target_y`)."""
    return tuple(np.asarray(jnp.asarray(v).astype(d)) for v, d in zip(
        (act.action_type, act.direction, act.produce_type, act.target_x, act.target_y),
        (jnp.int8, jnp.int8, jnp.int8, jnp.int16, jnp.int16)))


@pytest.mark.parametrize("pad_to", [None, (24, 40)])
def test_packed_store_keeps_every_field_of_any_decoded_row(pad_to):
    # Rows with every component anywhere in int8 (out-of-range types, directions, produce types
    # and attack offsets included: the engine takes them and decodes them to illegal acts), at
    # units anywhere on the padded grid, the edges included, legal or not (an illegal one is
    # stored as NONE(ETA)).
    params = load_map(MAP, pad_to=pad_to)
    rng = np.random.default_rng(0)
    n = 20_000
    rows = rng.integers(-128, 128, (n, 7)).astype(np.int8)
    # Half the rows in range, so legal-looking acts (real targets and directions) are common.
    rows[: n // 2] = rng.integers(0, rules.ROW_HIGH, (n // 2, 7)).astype(np.int8)
    ux = jnp.asarray(rng.integers(0, params.padded_width, n))
    uy = jnp.asarray(rng.integers(0, params.padded_height, n))
    act = rules.decode_row(jnp.asarray(rows), ux, uy)
    final = rules.select_act(jnp.asarray(rng.random(n) < 0.7), act, rules.none_act(7, act))
    # A legal MOVE/HARVEST/RETURN/PRODUCE has one of the four directions (is_legal_units'
    # dir_ok): an out-of-range direction is only ever stored as a NONE.
    dir_ok = (final.direction >= 0) & (final.direction < 4)
    final = rules.select_act(dir_ok, final, rules.none_act(7, final))
    assert int(jnp.sum(final.target_x.astype(jnp.int16) < 0)) > 0  # targets off the grid too
    back = issue._unpack_act(jax.jit(issue._pack_act)(final, ux, uy), ux, uy)
    for name, want, got in zip(("type", "direction", "produce_type", "target_x", "target_y"),
                               _stored_fields(final), _stored_fields(back)):
        np.testing.assert_array_equal(got, want, err_msg=name)

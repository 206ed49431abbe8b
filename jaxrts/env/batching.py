"""Running many games at once without paying for JAX's batched-loop selects.

Under `jax.vmap`, a `while_loop` whose trip count differs between games becomes a loop to the
largest count in which every iteration selects, leaf by leaf, between the new and the old carry:
a copy of the whole game state per iteration, which made a batched step several times slower.
The engine's loops therefore take their trip count from `batch_max` and mask their own effects
(scatters to a dropped index) once a game has run out of work. `batch_max` reduces over the named
vmap axis `GAMES_AXIS` when the step runs inside `vmap_games` (or any `jax.vmap(...,
axis_name=GAMES_AXIS)`), making the count the same for every game of the batch; outside such a
vmap it is the identity and the loops are still correct, just slower when batched.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

GAMES_AXIS = "jaxrts_games"


def batch_max(x):
    """`x` maximised over the games axis when it is bound, else `x`."""
    try:
        return jax.lax.pmax(x, GAMES_AXIS)
    except NameError:
        return x


def batch_any(flag):
    """`flag` or-ed over the games axis when it is bound, else `flag`: a predicate every game of
    the batch agrees on, so a `lax.cond` on it really skips work instead of selecting."""
    return batch_max(jnp.asarray(flag).astype(jnp.int32)) > 0


def vmap_games(fn, in_axes=0, out_axes=0):
    """`jax.vmap(fn)` over a batch of games with the engine's fast loops (see module doc)."""
    return jax.vmap(fn, in_axes=in_axes, out_axes=out_axes, axis_name=GAMES_AXIS)

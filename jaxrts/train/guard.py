"""The divergence guard: a PPO update whose loss, gradients or new parameters are not finite is
never kept (`--on-nonfinite`, part of the run's config because it changes the computation).

A diverging run (say `--learning-rate 10`) used to train on with NaN parameters to its end, exit 0
and overwrite its last good checkpoints with non-finite arrays. Inside the compiled update the
guard checks, once per update, the minibatches' losses and gradient norms (scalars the update
computes anyway: a non-finite gradient makes its global norm non-finite) and the new parameters
(one `isfinite` reduction over the parameter leaves), then:

- `stop` (default): the update's result is dropped and the runner keeps the last finite state,
  with `diverged_at` set to the failing update's number; every later update of the chunk is a
  no-op (`lax.cond`, so nothing is computed). The host saves that state under its own update
  number and exits non-zero, naming the update, the step and the first non-finite term.
- `skip`: what the update learns (the parameters, the optimiser state, PopArt's statistics) keeps
  its pre-update values, everything else (the
  env states the rollout advanced, the key, the update counter) moves on, and the update is
  counted in `skipped`; the next update draws new data.
- `off`: no check (the pre-guard program; for measuring the guard's cost).

Under `train_seeds`' vmap each seed carries its own `GuardState`, so a diverged seed freezes
while the others go on.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct

MODES = ("stop", "skip", "off")

# What the guard checks, in the order it names the first non-finite one.
CHECKED = ("loss", "gradients", "parameters")


@struct.dataclass
class GuardState:
    diverged_at: jnp.ndarray  # () int32: 0, or the 1-based number of the first non-finite update
    term: jnp.ndarray  # () int32: index into CHECKED of the first non-finite term (-1: none)
    skipped: jnp.ndarray  # () int32: updates dropped in `skip` mode

    @staticmethod
    def initial() -> "GuardState":
        return GuardState(diverged_at=jnp.zeros((), jnp.int32), term=jnp.full((), -1, jnp.int32),
                          skipped=jnp.zeros((), jnp.int32))


def finite_flags(loss_terms: dict, grad_norms, params) -> jnp.ndarray:
    """`(3,)` bool: every loss term finite, every gradient norm finite, every parameter finite."""
    loss_ok = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in loss_terms.values()]))
    grads_ok = jnp.all(jnp.isfinite(grad_norms))
    params_ok = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(params)
                                   if jnp.issubdtype(x.dtype, jnp.inexact)]))
    return jnp.stack([loss_ok, grads_ok, params_ok])


def _select(ok, new, old):
    return jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, old)


def guarded(update: Callable, mode: str, learned: tuple[str, ...] = ("params", "opt_state")) -> Callable:
    """Wrap `update(runner) -> (runner, metrics, flags)` (flags from `finite_flags`) into
    `update(runner) -> (runner, metrics)` with the guard of `mode`. The runner must have a
    `guard: GuardState` field and `update` (the update counter); `learned` names the fields that
    `skip` keeps at their pre-update values."""
    if mode not in MODES:
        raise ValueError(f"on_nonfinite must be one of {MODES}, got {mode!r}")

    def checked(runner):
        new, metrics, flags = update(runner)
        ok = jnp.all(flags)
        first = jnp.where(ok, -1, jnp.argmin(flags)).astype(jnp.int32)
        g = runner.guard
        if mode == "stop":
            guard = GuardState(diverged_at=jnp.where(ok, 0, runner.update + 1).astype(jnp.int32),
                               term=first, skipped=g.skipped)
            out = _select(ok, new, runner).replace(guard=guard)
        else:  # skip
            kept = new.replace(**{f: _select(ok, getattr(new, f), getattr(runner, f)) for f in learned})
            out = kept.replace(guard=g.replace(skipped=g.skipped + (~ok).astype(jnp.int32),
                                               term=jnp.where(ok, g.term, first)))
        metrics = dict(metrics, nonfinite=(~ok).astype(jnp.float32))
        return out, metrics

    if mode == "off":
        def plain(runner, _=None):
            new, metrics, _flags = update(runner)
            return new, metrics
        return plain
    if mode == "skip":
        return lambda runner, _=None: checked(runner)

    def stop(runner, _=None):
        # After a divergence the rest of the chunk does nothing: the no-op branch returns the
        # runner and zero metrics of the update's structure (traced once more, abstractly).
        shapes = jax.eval_shape(checked, runner)[1]

        def noop(r):
            return r, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

        return jax.lax.cond(runner.guard.diverged_at > 0, noop, checked, runner)

    return stop


def describe(guard: GuardState, metrics_at: dict | None = None) -> str:
    """The first non-finite term of a host-side `GuardState`, with the loss terms that were
    non-finite in that update's metrics (`metrics_at`: one update's scalars) when given."""
    term = int(guard.term)
    name = CHECKED[term] if 0 <= term < len(CHECKED) else "unknown"
    if name == "loss" and metrics_at:
        import math  # noqa: PLC0415

        bad = [k for k, v in metrics_at.items() if isinstance(v, float) and not math.isfinite(v)]
        if bad:
            name += f" ({', '.join(sorted(bad))} non-finite)"
    return name

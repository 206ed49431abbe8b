"""`python -m jaxrts`: play one game with uniformly random GridNet rows for both players, render it
and print the outcome. The whole game is one compiled `lax.scan`; frames are kept every few cycles.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from jaxrts.env import game, render
from jaxrts.env.maps import MapError, load_map
from jaxrts.env.sampling import uniform_rows as random_rows


def play(params, key, frame_every: int, num_chunks: int):
    """Play to the end or the map's cycle limit; returns the stacked frames and the last info."""
    num_cells = params.padded_height * params.padded_width

    def one_cycle(carry, key):
        state, done, info = carry
        k0, k1 = jax.random.split(key)
        new_state, new_info = game.step(params, state, random_rows(k0, num_cells),
                                        random_rows(k1, num_cells))
        # Once the game has ended, keep its final state and info.
        state = jax.tree.map(lambda a, b: jnp.where(done, a, b), state, new_state)
        info = jax.tree.map(lambda a, b: jnp.where(done, a, b), info, new_info)
        return (state, done | new_info.terminated | new_info.truncated, info), None

    def chunk(carry, key):
        carry, _ = jax.lax.scan(one_cycle, carry, jax.random.split(key, frame_every))
        return carry, carry[0]

    state = game.init(params)
    _, info0 = game.step(params, state, random_rows(key, num_cells),
                         random_rows(key, num_cells))
    carry = (state, jnp.zeros((), bool), info0)
    (final, _, info), frames = jax.lax.scan(chunk, carry, jax.random.split(key, num_chunks))
    return final, info, frames


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m jaxrts", description=__doc__)
    parser.add_argument("--map", default="maps/8x8/basesWorkers8x8A.xml")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-cycles", type=int, default=None,
                        help="cycle limit (default: the map's Table 6.1 value)")
    parser.add_argument("--gif", default="out/game.gif", help="where to write the GIF ('' for none)")
    parser.add_argument("--png", default="out/final.png", help="final frame as PNG ('' for none)")
    parser.add_argument("--frame-every", type=int, default=10, help="cycles between GIF frames")
    args = parser.parse_args(argv)
    if args.frame_every < 1:
        parser.error(f"--frame-every must be >= 1, got {args.frame_every}")
    try:
        params = load_map(args.map, max_cycles=args.max_cycles)
    except MapError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    start = time.perf_counter()
    num_chunks = -(-int(params.max_cycles) // args.frame_every)
    final, info, frames = jax.jit(play, static_argnums=(2, 3))(
        params, jax.random.PRNGKey(args.seed), args.frame_every, num_chunks)
    jax.block_until_ready(final)
    elapsed = time.perf_counter() - start

    print(render.render_text(final, params))
    t = int(final.time)
    if bool(info.terminated):
        winner = int(info.winner)
        outcome = f"player {winner} wins" if winner >= 0 else "draw (both sides wiped out)"
    else:
        outcome = "draw (cycle limit reached)"
    print(f"\n{Path(args.map).stem}: {outcome} after {t} cycles "
          f"(compile + play {elapsed:.1f}s)")
    if args.gif:
        Path(args.gif).parent.mkdir(parents=True, exist_ok=True)
        n = render.save_gif(frames, params, args.gif)
        print(f"wrote {args.gif} ({n} frames)")
    if args.png:
        Path(args.png).parent.mkdir(parents=True, exist_ok=True)
        render.save_png(final, params, args.png)
        print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Recording a game played through a `SingleAgentEnv` (the trainer's `--replay-gif` game) as a
version-2 trace: the inputs `env.step` hands to `game.step`, in seat order, and the post-step
frame (before the env's auto-reset)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxrts.replay.trace import initial_frame, input_record, save_trace, snapshot

__all__ = ["env_step_record", "save_env_game"]


def env_step_record(env, key, state, action, env_params, seat: int):
    """`(inputs, frame)` of the step `env.step(key, state, action, env_params)` takes: the
    learner's rows and the opponent's action (the env's own call, same key, same memory: a
    pure policy gives the action the step issues), as `(seat 0, seat 1)` `input_record`s.
    Pair with the step's `info["final_state"]`: `snapshot` of it is the recorded frame."""
    from jaxrts.env.state import AgentRows

    opp, _ = env.opponent(key, env_params.game, state.game, state.opponent_state, 1 - seat)
    learner = input_record(AgentRows(action))
    other = input_record(opp)
    return (learner, other) if seat == 0 else (other, learner)


def save_env_game(path, params, inputs, final_states, length: int, agents, winner: int,
                  meta: dict | None = None) -> Path:
    """Write the first `length` steps of a scanned env game: `inputs` the stacked
    `env_step_record` inputs, `final_states` the stacked post-step `GameState`s."""
    import jax

    inputs, post = jax.device_get((inputs, snapshot(final_states)))
    frame0 = initial_frame(params)
    frames = {k: np.concatenate([np.asarray(frame0[k])[None], np.asarray(v)[:length]])
              for k, v in post.items()}
    inputs = tuple({k: np.asarray(v)[:length] for k, v in rec.items()} for rec in inputs)
    return save_trace(path, params=params, frames=frames, inputs=inputs, agent_p0=agents[0],
                      agent_p1=agents[1], winner=winner, map_name=str(meta.get("map", ""))
                      if meta else "", meta=meta)

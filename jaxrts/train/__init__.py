"""The training core (issue 6).

- `config`: `TrainConfig` (thesis Table 9.1/10.1 defaults, Table 9.2 flags), validation, opponent
  groups and presets, config.json, the tyro command line;
- `schedule`, `gae`, `losses`, `optim`: the PPO math (linear / multi-phase schedules, GAE with
  terminations and truncations, PAE, clipped policy and value losses, MCW, the optax chain);
- `rollout`: the learner's env batch as opponent groups (bot groups, self-play pairs);
- `ppo`: `make_train(config) -> train(key)`, the whole PPO iteration as one compiled function;
- `checkpoint`: orbax checkpoints that are refused rather than half-loaded;
- `logging`, `trainer`: the chunked host loop (TensorBoard, console, evaluation, resume, replay GIF).
"""

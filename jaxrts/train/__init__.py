"""The training core (issue 6): config, schedules, GAE, PPO losses, optimiser, and (once the env,
networks and bots exist) the compiled rollout + update and the chunked host loop."""

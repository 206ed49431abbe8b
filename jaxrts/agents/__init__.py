"""Scripted MicroRTS bots as pure JAX policies (issue 4).

Every bot is `policy(key, params, state, bot_state, player) -> (ActionList, bot_state)`: it reads
the game state, updates its explicit memory (`bot_state`, the abstraction layer's per-unit
abstract-action table) and returns its `PlayerAction` in Java's order. See `registry.BOTS`.
"""

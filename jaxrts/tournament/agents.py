"""Tournament agents: registered JAX bots, trained checkpoints and Java bots behind one interface.

A JAX-side entrant is a `JaxAgent`: a pure `policy(key, params, state, bot_state, player) ->
(action, bot_state)` plus `init_state(params, player) -> bot_state`, and its action `kind`:
`"list"` (a bot's ordered `ActionList`) or `"rows"` (GridNet `AgentRows`, what a trained network
emits). The runner compiles one game loop per map and per pair of kinds and picks the agents of
a matchup inside it with `lax.switch`, so adding agents of a kind adds no compile.

- JAX bots come from `jaxrts.agents.registry` (any of the table names the training config also
  reads: `BOTS`, `REGISTRY`, `POLICIES`; an entry is a policy function or an object with a
  `policy` and an `init`/`init_state`/`init_bot_state`).
- Checkpoints are directories with the training run's `config.json` (architecture, observation);
  the training layer turns one into a `JaxAgent` through `register_checkpoint_loader` (a loader
  is `fn(path, config_dict, deterministic) -> JaxAgent | None`). Config validation already
  refuses a missing directory or `config.json`; building one without a loader is refused with
  the reason before any game runs.
- Java bots are any bot of the gym-microrts 0.6.0 sdist (`java_bot_names`), played in the Java
  engine by `java_mode`.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import json
from pathlib import Path
from typing import Any, Callable

__all__ = ["AgentError", "JaxAgent", "JAVA_EXTRA_BOTS", "build_jax_agent", "jax_bot_names",
           "java_bot_names", "make_java_bot", "register_checkpoint_loader"]


class AgentError(ValueError):
    """An agent that cannot be built (unknown bot, checkpoint without a loader, ...)."""


@dataclasses.dataclass(frozen=True)
class JaxAgent:
    """A JAX policy with its memory. `kind`: "list" (ActionList) or "rows" (AgentRows).

    `program` / `data` (optional): the policy is `program(*data, key, params, state, bot_state,
    player)` with `data` a tuple of array pytrees. Agents with the same `program` (and the same
    `init_state` and data shapes) are compiled once and told apart by their data at run time;
    the abstraction-layer bots are one such program (`jaxrts.agents.rush.scripted_policy` with a
    `BotSpec`), so six of them cost one compile, not six. `build_jax_agent` fills these in from a
    `functools.partial` policy."""

    name: str
    kind: str
    policy: Callable
    init_state: Callable[[Any, int], Any]
    program: Callable | None = None
    data: tuple | None = None
    # The policy ignores its key (the registry's scripted bots; a greedy network): two games
    # of a deterministic pair with the same seats are the same game.
    deterministic: bool = False

    def __post_init__(self):
        if self.kind not in ("list", "rows"):
            raise AgentError(f"agent {self.name!r}: kind must be 'list' or 'rows', got "
                             f"{self.kind!r}")


# ------------------------------------------------------------------------------------------------
# Registered JAX bots

def _registry_table() -> dict | None:
    try:
        registry = importlib.import_module("jaxrts.agents.registry")
    except ImportError:
        return None
    for attr in ("BOTS", "REGISTRY", "POLICIES"):
        table = getattr(registry, attr, None)
        if isinstance(table, dict):
            return table
    return None


def _fallback_table() -> dict:
    """Before the registry exists: the bots already on main (the randomised ones)."""
    from jaxrts.agents import random_bots

    return {"RandomAI": random_bots.random_ai, "RandomBiasedAI": random_bots.random_biased_ai,
            "RandomBiasedSingleUnitAI": random_bots.random_biased_single_unit_ai}


def _jax_table() -> dict:
    table = _registry_table()
    return dict(table) if table is not None else _fallback_table()


def jax_bot_names() -> list[str]:
    """The names of the JAX bots the tournament can field."""
    return list(_jax_table())


def _no_state(params, player):
    return ()


_INIT_WRAPPERS: dict = {}


def _init_fn(entry) -> Callable:
    """The entry's `init_state(params, player)`; one wrapper object per underlying function, so
    that agents sharing a program also share (`is`) their init."""
    for attr in ("init_state", "init", "init_bot_state", "initial_state"):
        fn = getattr(entry, attr, None)
        if callable(fn):
            try:
                n = len(inspect.signature(fn).parameters)
            except (TypeError, ValueError):
                n = 2
            if n >= 2:
                return fn
            if fn not in _INIT_WRAPPERS:
                _INIT_WRAPPERS[fn] = lambda params, player, fn=fn: fn(params)
            return _INIT_WRAPPERS[fn]
    return _no_state


def _shared_program(policy):
    """`(func, args)` of a `functools.partial(func, *args)` whose args are all array pytrees
    (data, not configuration), else `(None, None)`."""
    import functools

    import jax
    import numpy as np

    if not isinstance(policy, functools.partial) or policy.keywords or not policy.args:
        return None, None
    leaves = jax.tree.leaves(policy.args)
    if not leaves or not all(hasattr(x, "dtype") and hasattr(x, "shape") for x in leaves):
        return None, None
    del np
    return policy.func, tuple(policy.args)


def build_jax_agent(spec, sampling: str = "deterministic") -> JaxAgent:
    """The `JaxAgent` of a config `AgentSpec` of type jax or checkpoint."""
    if spec.type == "jax":
        table = _jax_table()
        lower = {k.lower(): k for k in table}
        key = spec.bot if spec.bot in table else lower.get(str(spec.bot).lower())
        if key is None:
            raise AgentError(f"agent {spec.name!r}: unknown JAX bot {spec.bot!r}; known: "
                             f"{', '.join(table)}")
        entry = table[key]
        policy = entry if callable(entry) and not hasattr(entry, "policy") else entry.policy
        program, data = _shared_program(policy)
        return JaxAgent(name=spec.name, kind="list", policy=policy, init_state=_init_fn(entry),
                        program=program, data=data,
                        deterministic=bool(getattr(entry, "deterministic", False)))
    if spec.type == "checkpoint":
        return _load_checkpoint(spec, deterministic=(sampling == "deterministic"))
    raise AgentError(f"agent {spec.name!r}: a {spec.type} agent is not a JAX agent")


# ------------------------------------------------------------------------------------------------
# Checkpoints

_CHECKPOINT_LOADERS: list[Callable] = []
# Modules that register a loader when imported (the training layer's checkpoint code).
CHECKPOINT_LOADER_MODULES = ("jaxrts.train.checkpoint", "jaxrts.train.policy")


def register_checkpoint_loader(fn: Callable) -> Callable:
    """Register `fn(path, config_dict, deterministic) -> JaxAgent | None` (None: not mine)."""
    if fn not in _CHECKPOINT_LOADERS:
        _CHECKPOINT_LOADERS.append(fn)
    return fn


def _load_checkpoint(spec, deterministic: bool) -> JaxAgent:
    from jaxrts.train.checkpoint import run_config_file

    path = Path(spec.path)
    cfg_file = run_config_file(path)
    if cfg_file is None:
        raise AgentError(f"agent {spec.name!r}: checkpoint {path} has no config.json")
    try:
        cfg = json.loads(cfg_file.read_text())
    except json.JSONDecodeError as e:
        raise AgentError(f"agent {spec.name!r}: {cfg_file} is not valid JSON ({e})") from None
    for mod in CHECKPOINT_LOADER_MODULES:
        try:
            importlib.import_module(mod)
        except ImportError:
            pass
    for loader in _CHECKPOINT_LOADERS:
        try:
            agent = loader(path, cfg, deterministic)
        except (ValueError, RuntimeError, OSError) as e:  # a loader's refusal, with its reason
            raise AgentError(f"agent {spec.name!r}: checkpoint {path} refused: {e}") from e
        if agent is not None:
            return dataclasses.replace(agent, name=spec.name)
    fields = ", ".join(sorted(map(str, cfg))[:6]) if isinstance(cfg, dict) else type(cfg).__name__
    raise AgentError(f"agent {spec.name!r}: no checkpoint loader accepts {path} (its "
                     f"{cfg_file.name} has the top-level fields: {fields or 'none'}; a trainer "
                     "run's has 'config'; loaders register with jaxrts.tournament.agents."
                     "register_checkpoint_loader)")


# ------------------------------------------------------------------------------------------------
# Java bots

# The sdist's competition bots that `jaxrts.validation.oracle.BOTS` does not list, as gym's
# `microrts_ai.py` builds them (each constructed with the unit-type table).
JAVA_EXTRA_BOTS = {
    "Mayari": "mayariBot.mayari",
    "Droplet": "GNS.Droplet",
    "MixedBot": "ai.JZ.MixedBot",
    "Tiamat": "ai.competition.tiamat.Tiamat",
    "Izanagi": "ai.competition.IzanagiBot.Izanagi",
    "Rojo": "ai.competition.rojobot.Rojo",
    "GuidedRojoA3N": "ai.competition.GRojoA3N.GuidedRojoA3N",
}


def java_bot_names() -> list[str]:
    """Every Java bot the Java mode can field (no JVM needed to list them)."""
    from jaxrts.validation.oracle import BOTS

    return list(BOTS) + list(JAVA_EXTRA_BOTS)


def make_java_bot(name: str, utt):
    """A fresh Java bot for a game whose Java unit-type table is `utt`."""
    from jaxrts.validation import oracle

    lower = {k.lower(): k for k in JAVA_EXTRA_BOTS}
    key = lower.get(name.lower())
    if key is None:
        return oracle.make_bot(name, utt=utt)
    J = oracle.java_classes()
    return J.jpype.JClass(JAVA_EXTRA_BOTS[key])(utt)

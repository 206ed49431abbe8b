"""The bots by name: gym-microrts' names (`microrts_ai.py`: `passiveAI`, `workerRushAI`,
`lightRushAI`, `POLightRush`, ..., `randomAI`, `randomBiasedAI`) and the Java class names
(`WorkerRush`, `LightDefense`, ...), case-insensitively.

Every entry is a `Bot`: its policy `policy(key, params, state, bot_state, player) ->
(ActionList, bot_state)`, `init_bot_state(params)`, the Java class it reproduces, whether it is
deterministic (move-for-move with Java), and, for the deterministic abstraction-layer bots, its
`rush.BotSpec` (so the runner can give each game of a batch its own bot in one program). The
PO* bots are aliases: under full observability their extra branch never runs (spec §3.8).
The randomised bots come from `random_bots.RANDOM_BOTS` when that module is present;
SimpleEconomyRush and EconomyRush (`economy.py`, Java's names: gym-microrts has none for them)
are deterministic until their `nextInt(3)` and keep their own memory (`EconState`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from jaxrts.agents import defense, rush
from jaxrts.agents.abstraction import init_bot_state
from jaxrts.agents.rush import BotSpec, make_policy


@dataclass(frozen=True)
class Bot:
    name: str
    policy: Callable
    init_bot_state: Callable
    java_class: str
    deterministic: bool
    spec: BotSpec | None = None


def _scripted(name: str, spec: BotSpec, java_class: str) -> Bot:
    return Bot(name=name, policy=make_policy(spec), init_bot_state=init_bot_state,
               java_class=java_class, deterministic=True, spec=spec)


_A = "ai.abstraction."
_PO = "ai.abstraction.partialobservability."

# The deterministic bots of issue 4, in a fixed order (the trace-parity matrix).
DETERMINISTIC: dict[str, Bot] = {b.name: b for b in (
    _scripted("PassiveAI", rush.PASSIVE, "ai.PassiveAI"),
    _scripted("WorkerRush", rush.WORKER_RUSH, _A + "WorkerRush"),
    _scripted("LightRush", rush.LIGHT_RUSH, _A + "LightRush"),
    _scripted("HeavyRush", rush.HEAVY_RUSH, _A + "HeavyRush"),
    _scripted("RangedRush", rush.RANGED_RUSH, _A + "RangedRush"),
    _scripted("WorkerDefense", defense.WORKER_DEFENSE, _A + "WorkerDefense"),
    _scripted("LightDefense", defense.LIGHT_DEFENSE, _A + "LightDefense"),
    _scripted("HeavyDefense", defense.HEAVY_DEFENSE, _A + "HeavyDefense"),
    _scripted("RangedDefense", defense.RANGED_DEFENSE, _A + "RangedDefense"),
    _scripted("WorkerRushPlusPlus", rush.WORKER_RUSH_PLUS_PLUS, _A + "WorkerRushPlusPlus"),
)}

_ALIASES = {
    # gym-microrts `microrts_ai` names
    "passiveAI": "PassiveAI", "workerRushAI": "WorkerRush", "lightRushAI": "LightRush",
    # partial-observability variants (identical under full observability)
    "POWorkerRush": "WorkerRush", "POLightRush": "LightRush", "POHeavyRush": "HeavyRush",
    "PORangedRush": "RangedRush",
}

BOTS: dict[str, Bot] = dict(DETERMINISTIC)
for alias, target in _ALIASES.items():
    b = DETERMINISTIC[target]
    java = _PO + alias if alias.startswith("PO") else b.java_class
    BOTS[alias] = Bot(name=alias, policy=b.policy, init_bot_state=b.init_bot_state,
                      java_class=java, deterministic=True, spec=b.spec)

try:
    from jaxrts.agents.random_bots import RANDOM_BOTS
except ImportError:  # the randomised bots are another module's; absent, the registry has none
    RANDOM_BOTS = {}

_RANDOM_JAVA = {"randomAI": "ai.RandomBiasedSingleUnitAI", "randomBiasedAI": "ai.RandomBiasedAI",
                "RandomAI": "ai.RandomAI", "RandomBiasedAI": "ai.RandomBiasedAI",
                "RandomBiasedSingleUnitAI": "ai.RandomBiasedSingleUnitAI"}
for _name, _policy in RANDOM_BOTS.items():
    BOTS[_name] = Bot(name=_name, policy=_policy, init_bot_state=init_bot_state,
                      java_class=_RANDOM_JAVA.get(_name, "ai." + _name), deterministic=False)

# CoacAI (spec §5.1): deterministic but for `CoacAttack`'s random fallback (agents/coac.py).
from jaxrts.agents import coac as _coac  # noqa: E402

COAC = Bot(name="CoacAI", policy=_coac.policy, init_bot_state=_coac.init_bot_state,
           java_class="ai.coac.CoacAI", deterministic=False)
for _name in ("CoacAI", "coacAI", "ai.coac.CoacAI"):
    BOTS[_name] = Bot(name=_name, policy=COAC.policy, init_bot_state=COAC.init_bot_state,
                      java_class=COAC.java_class, deterministic=False)

# The bots with a memory of their own (`policy.init_bot_state`) and a random branch.
from jaxrts.agents import economy  # noqa: E402

for _name, _policy in (("SimpleEconomyRush", economy.simple_economy_rush),
                       ("EconomyRush", economy.economy_rush)):
    BOTS[_name] = Bot(name=_name, policy=_policy, init_bot_state=_policy.init_bot_state,
                      java_class=_A + _name, deterministic=False)

from jaxrts.agents import mayari as _mayari  # noqa: E402

# gym-microrts' `microrts_ai.mayari` and the jar's class `mayariBot.mayari`.
for _name in ("mayari", "mayariBot.mayari"):
    BOTS[_name] = Bot(name=_name, policy=_mayari.mayari_policy,
                      init_bot_state=_mayari.init_mayari_state,
                      java_class="mayariBot.mayari", deterministic=False)

_LOWER = {k.lower(): k for k in BOTS}


def get_bot(name: str) -> Bot:
    """The bot called `name`: an exact known name first (gym's "randomAI" is
    RandomBiasedSingleUnitAI, Java's "RandomAI" is RandomAI), else case-insensitively."""
    if name in BOTS:
        return BOTS[name]
    key = _LOWER.get(str(name).lower())
    if key is None:
        raise ValueError(f"get_bot: unknown bot {name!r}; known: {', '.join(sorted(BOTS))}")
    return BOTS[key]


def bot_names(deterministic_only: bool = False) -> list[str]:
    return [k for k, b in BOTS.items() if b.deterministic or not deterministic_only]

"""The defense bots of gym-microrts 0.6.0 (spec microrts-bots.md §3.4, §3.5): WorkerDefense and
Light/Heavy/RangedDefense. They are WorkerRush's and LightRush's economies with the defensive
`meleeUnitBehavior` (attack only an enemy closer than H/2, or while within H/2 of the last own
Base; otherwise clear the order and stand), so they are `rush.BotSpec`s with `MELEE_DEFENSE`.
"""

from __future__ import annotations

from jaxrts.agents.rush import FAMILY_UNIT, FAMILY_WORKER, MELEE_DEFENSE, BotSpec
from jaxrts.env.units import HEAVY, LIGHT, RANGED, WORKER

WORKER_DEFENSE = BotSpec.make(FAMILY_WORKER, WORKER, MELEE_DEFENSE)
LIGHT_DEFENSE = BotSpec.make(FAMILY_UNIT, LIGHT, MELEE_DEFENSE)
HEAVY_DEFENSE = BotSpec.make(FAMILY_UNIT, HEAVY, MELEE_DEFENSE)
RANGED_DEFENSE = BotSpec.make(FAMILY_UNIT, RANGED, MELEE_DEFENSE)

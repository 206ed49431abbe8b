"""PassiveAI (spec microrts-bots.md §3.1): NONE(10) for every free own unit, in unit order.

It is the abstraction layer with no behaviour at all: an empty action table translates into
exactly those fills, so PassiveAI is the `FAMILY_PASSIVE` spec of the shared program (one
compiled bot for every deterministic bot)."""

from __future__ import annotations

from jaxrts.agents.rush import PASSIVE, make_policy

passive_ai = make_policy(PASSIVE)

__all__ = ["PASSIVE", "passive_ai"]

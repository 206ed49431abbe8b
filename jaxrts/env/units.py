"""MicroRTS unit-type tables (UTT) as static arrays.

Java's `rts.units.UnitTypeTable` is a list of `UnitType` objects; the engine only ever reads a
handful of integer fields from them, so here a table is a struct of per-type arrays indexed by
the type ID (insertion order in Java: Resource, Base, Barracks, Worker, Light, Heavy, Ranged).

Version 1 (`UnitTypeTable()`, `VERSION_ORIGINAL`) is what gym-microrts 0.6.0 uses and what the
oracle checks. Version 2 (`VERSION_ORIGINAL_FINETUNED`) is the competition table. Fields a table
never sets keep `UnitType`'s defaults; they still matter because an invalid action becomes a NONE
whose duration is the requested action's ETA (spec §2.2, §5.4).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from flax import struct

RESOURCE, BASE, BARRACKS, WORKER, LIGHT, HEAVY, RANGED = range(7)
NUM_TYPES = 7
TYPE_NAMES = ("Resource", "Base", "Barracks", "Worker", "Light", "Heavy", "Ranged")
TYPE_IDS = {name: i for i, name in enumerate(TYPE_NAMES)}

# Java UnitType defaults (spec §2.2).
_DEFAULTS = dict(
    cost=1, hp=1, min_damage=1, max_damage=1, attack_range=1, produce_time=10, move_time=10,
    attack_time=10, harvest_time=10, return_time=10, harvest_amount=1, sight_radius=4,
    is_resource=False, is_stockpile=False, can_harvest=False, can_move=True, can_attack=True,
)

# Per-type overrides of the defaults in version 1 (spec §2.3).
_V1 = {
    "Resource": dict(is_resource=True, can_move=False, can_attack=False, sight_radius=0),
    "Base": dict(cost=10, hp=10, produce_time=250, is_stockpile=True, can_move=False,
                 can_attack=False, sight_radius=5),
    "Barracks": dict(cost=5, hp=4, produce_time=200, can_move=False, can_attack=False,
                     sight_radius=3),
    "Worker": dict(cost=1, hp=1, min_damage=1, max_damage=1, attack_range=1, produce_time=50,
                   move_time=10, attack_time=5, harvest_time=20, return_time=10, harvest_amount=1,
                   can_harvest=True, sight_radius=3),
    "Light": dict(cost=2, hp=4, min_damage=2, max_damage=2, attack_range=1, produce_time=80,
                  move_time=8, attack_time=5, sight_radius=2),
    "Heavy": dict(cost=2, hp=4, min_damage=4, max_damage=4, attack_range=1, produce_time=120,
                  move_time=12, attack_time=5, sight_radius=2),
    "Ranged": dict(cost=2, hp=1, min_damage=1, max_damage=1, attack_range=3, produce_time=100,
                   move_time=10, attack_time=5, sight_radius=3),
}

# Version 2 differs from version 1 only in these fields (spec §2.4).
_V2_CHANGES = {
    "Base": dict(produce_time=200),
    "Barracks": dict(produce_time=100),
    "Heavy": dict(move_time=10, hp=8, cost=3),
}

# `produces` lists, identical in every version; the order is Java's insertion order.
PRODUCES = {"Base": ("Worker",), "Barracks": ("Light", "Heavy", "Ranged"),
            "Worker": ("Base", "Barracks")}


@struct.dataclass
class UnitTypeTable:
    """Per-type integer/boolean properties, each an array of shape (NUM_TYPES,)."""

    cost: jnp.ndarray
    hp: jnp.ndarray
    min_damage: jnp.ndarray
    max_damage: jnp.ndarray
    attack_range: jnp.ndarray
    produce_time: jnp.ndarray
    move_time: jnp.ndarray
    attack_time: jnp.ndarray
    harvest_time: jnp.ndarray
    return_time: jnp.ndarray
    harvest_amount: jnp.ndarray
    sight_radius: jnp.ndarray
    is_resource: jnp.ndarray
    is_stockpile: jnp.ndarray
    can_harvest: jnp.ndarray
    can_move: jnp.ndarray
    can_attack: jnp.ndarray
    produces: jnp.ndarray  # (NUM_TYPES, NUM_TYPES) bool: produces[producer, product]


def _build(overrides: dict) -> dict[str, np.ndarray]:
    fields = {}
    for name, default in _DEFAULTS.items():
        dtype = np.bool_ if isinstance(default, bool) else np.int32
        fields[name] = np.array(
            [overrides.get(t, {}).get(name, default) for t in TYPE_NAMES], dtype=dtype)
    produces = np.zeros((NUM_TYPES, NUM_TYPES), dtype=np.bool_)
    for producer, products in PRODUCES.items():
        for product in products:
            produces[TYPE_IDS[producer], TYPE_IDS[product]] = True
    fields["produces"] = produces
    return fields


def unit_type_table(version: int = 1) -> UnitTypeTable:
    """The Java `UnitTypeTable(version)` as arrays. Versions 1 and 2 are deterministic; version 3
    (random damage from an unseeded Java generator) cannot be reproduced and is refused."""
    if version == 1:
        overrides = _V1
    elif version == 2:
        overrides = {t: {**_V1.get(t, {}), **_V2_CHANGES.get(t, {})} for t in TYPE_NAMES}
    else:
        raise ValueError(
            f"unit_type_table: version must be 1 (gym-microrts default) or 2 (competition), "
            f"got {version!r}; version 3 draws damage from an unseeded Java Random and is not "
            f"reproducible")
    return UnitTypeTable(**{k: jnp.asarray(v) for k, v in _build(overrides).items()})

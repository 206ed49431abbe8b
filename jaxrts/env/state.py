"""The engine's data types: static per-map `GameParams`, the dynamic `GameState`, the two kinds of
player input (`AgentRows`, `ActionList`) and the per-step `StepInfo`.

Units live in a fixed table of `N` slots. By default `N` is the padded number of cells, `Hp*Wp`:
every unit occupies its own cell, so at most `Hp*Wp` units are ever alive at once (a smaller,
economic bound is available, see `maps.economic_capacity`). A dead slot is reused by a later
produce (never within the cycle in which it died, see `cycle.py`). List order
(Java's `pgs.units`) is kept by a monotone creation key, assignment insertion order (Java's
`LinkedHashMap unitActions`) by a monotone issue sequence number (spec §3.5).

Coordinates `x, y` are the true board coordinates. Grids are stored padded as `(Hp, Wp)`; the
true `width`/`height` live in params, and every rule's arithmetic uses them, so a game on a map
padded to a larger size is cycle-for-cycle the unpadded game.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from jaxrts.env.units import UnitTypeTable

# Action types (Java `UnitAction` constants).
NONE, MOVE, HARVEST, RETURN, PRODUCE, ATTACK = range(6)
NUM_ACTION_TYPES = 6
ACTION_NAMES = ("NONE", "MOVE", "HARVEST", "RETURN", "PRODUCE", "ATTACK_LOCATION")
# Directions: UP, RIGHT, DOWN, LEFT.
DIR_DX = (0, 1, 0, -1)
DIR_DY = (-1, 0, 1, 0)
NUM_DIRS = 4
# GridNet rows: [type, move_dir, harvest_dir, return_dir, produce_dir, produce_type, attack_idx].
ROW_LEN = 7
ATTACK_WINDOW = 7  # 2 * maxAttackRange + 1 for UTT v1/v2


@struct.dataclass
class GameParams:
    """Static data of one map. Shapes depend only on the padded size, so a batch of maps of one
    padded size is a `GameParams` with a leading axis and can be vmapped."""

    width: jnp.ndarray  # () int32, true width W
    height: jnp.ndarray  # () int32, true height H
    terrain: jnp.ndarray  # (Hp, Wp) int8; 0 free, anything else blocks; padding is 1
    utt: UnitTypeTable
    init_alive: jnp.ndarray  # (N,) bool, the map's units in XML order in the first slots
    init_type: jnp.ndarray  # (N,) int8
    init_owner: jnp.ndarray  # (N,) int8, -1 neutral
    init_x: jnp.ndarray  # (N,) int16
    init_y: jnp.ndarray  # (N,) int16
    init_hp: jnp.ndarray  # (N,) int16
    init_resources: jnp.ndarray  # (N,) int32
    init_player_resources: jnp.ndarray  # (2,) int32
    max_cycles: jnp.ndarray  # () int32, the per-map cycle limit (truncation)

    @property
    def padded_height(self) -> int:
        return self.terrain.shape[-2]

    @property
    def padded_width(self) -> int:
        return self.terrain.shape[-1]

    @property
    def num_slots(self) -> int:
        return self.init_alive.shape[-1]


@struct.dataclass
class GameState:
    """The full dynamic state of one game. `occupancy[y*Wp + x]` is the slot standing there or -1; it is
    kept in step with the unit table during the cycle, so every lookup sees the live board. It is
    flattened (`y*Wp + x`) so that an off-board lookup can be sent to an out-of-range index and
    dropped, instead of wrapping like a negative index would."""

    time: jnp.ndarray  # () int32
    player_resources: jnp.ndarray  # (2,) int32
    alive: jnp.ndarray  # (N,) bool
    unit_type: jnp.ndarray  # (N,) int8
    owner: jnp.ndarray  # (N,) int8
    x: jnp.ndarray  # (N,) int16
    y: jnp.ndarray  # (N,) int16
    hp: jnp.ndarray  # (N,) int16
    resources: jnp.ndarray  # (N,) int32: carried load, or the amount left in a Resource
    creation_key: jnp.ndarray  # (N,) int32, unit-list order
    next_creation_key: jnp.ndarray  # () int32
    # The pending assignment of each slot (Java `UnitActionAssignment`).
    busy: jnp.ndarray  # (N,) bool
    action_type: jnp.ndarray  # (N,) int8
    action_dir: jnp.ndarray  # (N,) int8
    action_produce_type: jnp.ndarray  # (N,) int8
    action_target_x: jnp.ndarray  # (N,) int16, ATTACK_LOCATION target
    action_target_y: jnp.ndarray  # (N,) int16
    action_start: jnp.ndarray  # (N,) int32, issue cycle
    action_duration: jnp.ndarray  # (N,) int32, ETA
    action_seq: jnp.ndarray  # (N,) int32, insertion order
    next_seq: jnp.ndarray  # () int32
    occupancy: jnp.ndarray  # (Hp*Wp,) int16, flattened padded index y*Wp + x


@struct.dataclass
class AgentRows:
    """A player's GridNet action: one 7-component row per padded cell, `(Hp*Wp, 7)` indexed by
    `y*Wp + x`, decoded in cell order exactly as Java's `JNIAI` does (rows of cells without an idle
    own unit are ignored). Without padding this is Java's `y*W + x` layout."""

    rows: jnp.ndarray


@struct.dataclass
class ActionList:
    """A bot's ordered `PlayerAction`: fixed-capacity entries, issued in list order. `unit` is a
    slot index (-1: unused entry). ATTACK uses the absolute `target_x/target_y`; NONE uses
    `duration` (e.g. 10 for the abstraction layer's idle units)."""

    unit: jnp.ndarray  # (L,) int32
    action_type: jnp.ndarray  # (L,) int32
    direction: jnp.ndarray  # (L,) int32
    produce_type: jnp.ndarray  # (L,) int32
    target_x: jnp.ndarray  # (L,) int32
    target_y: jnp.ndarray  # (L,) int32
    duration: jnp.ndarray  # (L,) int32
    # Static: the list is the abstraction layer's fill alone (every entry a NONE with zero
    # parameters, each naming a different slot; PassiveAI's whole action, see
    # `abstraction.fill_only_actions`). `issue.issue_action_list` then issues it without its
    # per-entry loop; the result is the loop's.
    fill: bool = struct.field(pytree_node=False, default=False)

    @staticmethod
    def empty(capacity: int) -> "ActionList":
        z = jnp.zeros((capacity,), jnp.int32)
        return ActionList(unit=z - 1, action_type=z, direction=z, produce_type=z, target_x=z,
                          target_y=z, duration=z)


@struct.dataclass
class StepInfo:
    """What later layers need from a step. Per-slot arrays are indexed by the *acting* unit's slot
    and describe each player's actions of this step; `issued_*` is the action as Java's reward trace
    sees it (after validity, before CANCEL_BOTH), -1 where the unit was issued nothing."""

    issued_type: jnp.ndarray  # (N,) int8, -1 if no action issued for this slot
    issued_produce_type: jnp.ndarray  # (N,) int8
    issued_target_x: jnp.ndarray  # (N,) int16
    issued_target_y: jnp.ndarray  # (N,) int16
    dropped: jnp.ndarray  # (N,) bool: a row rejected by the decoder's reservations (NONE(1))
    invalid: jnp.ndarray  # (N,) bool: replaced by NONE(ETA) because it was not legal
    cancelled: jnp.ndarray  # (N,) bool: replaced by a conflict in issue (CANCEL_BOTH or older)
    game_over: jnp.ndarray  # () bool
    winner: jnp.ndarray  # () int8: -1 draw or not over
    terminated: jnp.ndarray  # () bool: game over
    truncated: jnp.ndarray  # () bool: time limit reached without game over
    slot_overflow: jnp.ndarray  # () bool: a produce found no free slot (reduced max_units only)

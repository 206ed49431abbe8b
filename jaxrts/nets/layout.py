"""Which observation channels say "a player's unit stands in this cell" (for entity tokens).

The observation layout is defined once, in `jaxrts.env.observation`; the networks need only one
fact from it: the unit-type planes of the six player-owned unit types (Base, Barracks, Worker,
Light, Heavy, Ranged). A cell holds an entity token iff one of those planes is set. The
thesis's code uses the owner planes instead (`p0 + p1 > 0.5`); the unit-type planes give the
same set of cells and do not depend on how the owner planes treat neutral Resources (gym
0.6.0's player-1 view shows them as "own", spec C14). Resources are neutral scenery, not units,
and get no token (as in the thesis's code for player 0).

Both encodings are derived from `jaxrts.env.observation`'s group offsets, in unit-type order
`jaxrts.env.units.TYPE_NAMES` (Resource first): the unit-type group is [empty, 7 types] in the
standard encoding (channels 13..20, players' units 15..20) and [empty, 7 types, pending] in the
extended one (channels 6..14, players' units 8..13). Extra planes (terrain, reserved cell) come
after the base planes; with frame stacking the most recent frame's planes come first, so the
same indices apply. Pass `unit_channels` explicitly to the network for any other layout.
"""

from __future__ import annotations

from jaxrts.env import observation as _obs
from jaxrts.env.units import RESOURCE, TYPE_NAMES

STANDARD_CHANNELS = _obs.NUM_GYM_CHANNELS  # 27
EXTENDED_CHANNELS = _obs.NUM_EXTENDED_CHANNELS  # 73

_PLAYER_TYPES = tuple(t for t in range(len(TYPE_NAMES)) if t != RESOURCE)
# unit-type group = [empty, type 0, type 1, ...]: type t is plane group_start + 1 + t
STANDARD_UNIT_CHANNELS: tuple[int, ...] = tuple(_obs.UNIT_TYPE + 1 + t for t in _PLAYER_TYPES)
EXTENDED_UNIT_CHANNELS: tuple[int, ...] = tuple(_obs.EXT_UNIT_TYPE + 1 + t for t in _PLAYER_TYPES)


def unit_channels_for(encoding: str) -> tuple[int, ...]:
    """The player-unit type planes of an observation encoding ('standard' or 'extended')."""
    if encoding == "standard":
        return STANDARD_UNIT_CHANNELS
    if encoding == "extended":
        return EXTENDED_UNIT_CHANNELS
    raise ValueError(f"unknown observation encoding {encoding!r}; expected one of "
                     f"{_obs.ENCODINGS}")


def default_unit_channels(num_channels: int) -> tuple[int, ...]:
    """Guess the encoding from the channel count `k * (base + e) + extra`: base 73 (extended) or
    27 (standard), `k` stacked frames (1-4, or 1-8 for standard; newest first, as
    `wrappers.FrameStack` stacks them) of the base planes plus `e` <= 2 per-frame planes (the
    terrain pair), and up to 3 extra planes after the stack (reserved cell). A count that fits neither is an error: pass `unit_channels`."""
    for base, stacks, encoding in ((EXTENDED_CHANNELS, range(1, 5), "extended"),
                                   (STANDARD_CHANNELS, range(1, 9), "standard")):
        # k frames of (base + per-frame extras, e.g. the terrain pair), then trailing extras.
        if any(0 <= num_channels - k * (base + e) <= 3 for k in stacks for e in range(3)):
            return unit_channels_for(encoding)
    raise ValueError(f"observation has {num_channels} channels, which is neither the standard "
                     f"({STANDARD_CHANNELS}) nor the extended ({EXTENDED_CHANNELS}) encoding "
                     f"(times 1-4 stacked frames, plus up to 3 extra planes); pass "
                     f"unit_channels for a custom layout")

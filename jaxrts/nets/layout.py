"""Which observation channels say "a player's unit stands in this cell" (for entity tokens).

The observation layout is defined once by the RL interface (`jaxrts/env/observation.py`); the
networks need only one fact from it: the unit-type planes of the six player-owned unit types
(Base, Barracks, Worker, Light, Heavy, Ranged). A cell holds an entity token iff one of those
planes is set. The thesis's code uses the owner planes instead (`p0 + p1 > 0.5`); the unit-type
planes give the same set of cells but do not inherit gym-microrts 0.6.0's owner-plane bug
(player 1 sees neutral Resources as its own, spec C14), which would turn every Resource into a
token for player 1 only. Resources are neutral scenery, not units, and get no token (as in the
thesis's code for player 0).

Layouts (0-based channel indices):
- standard, gym-microrts' 27 planes (spec 8.2, thesis Table 7.1): hp 0-4, resources 5-9,
  owner 10-12, unit type 13-20 = [empty, Resource, Base, Barracks, Worker, Light, Heavy,
  Ranged], action 21-26, then optional extras appended after channel 26 (terrain, reserved);
  player units are planes 15..20.
- extended, 73 planes (thesis Table 7.2): hp 0, resources 1-2, owner 3-5, unit type 6-14 =
  [Resource, Base, Barracks, Worker, Light, Heavy, Ranged, empty, pending] (Table 7.2's order
  K then {empty, pending}); player units are planes 7..12.

With frame stacking the most recent frame's planes come first, so the same indices apply.
Pass `unit_channels` explicitly to the network when a layout differs.
"""

from __future__ import annotations

STANDARD_CHANNELS = 27
EXTENDED_CHANNELS = 73

STANDARD_UNIT_CHANNELS: tuple[int, ...] = (15, 16, 17, 18, 19, 20)
EXTENDED_UNIT_CHANNELS: tuple[int, ...] = (7, 8, 9, 10, 11, 12)


def _from_env_layout() -> dict[str, tuple[int, ...]] | None:
    """The unit-type planes from `jaxrts.env.observation` when that module defines them
    (`PLAYER_UNIT_CHANNELS = {"standard": (...), "extended": (...)}`), else None."""
    try:
        from jaxrts.env import observation  # noqa: PLC0415
    except ImportError:
        return None
    table = getattr(observation, "PLAYER_UNIT_CHANNELS", None)
    return dict(table) if table else None


def unit_channels_for(encoding: str) -> tuple[int, ...]:
    """The player-unit type planes of an observation encoding ('standard' or 'extended')."""
    env = _from_env_layout()
    if env is not None and encoding in env:
        return tuple(int(c) for c in env[encoding])
    if encoding == "standard":
        return STANDARD_UNIT_CHANNELS
    if encoding == "extended":
        return EXTENDED_UNIT_CHANNELS
    raise ValueError(f"unknown observation encoding {encoding!r}; expected 'standard' or "
                     f"'extended'")


def default_unit_channels(num_channels: int) -> tuple[int, ...]:
    """Guess the encoding from the channel count `k * base + extra`: base 73 (extended) or 27
    (standard), `k` stacked frames (1-4, or 1-8 for standard) and up to 3 extra planes
    (terrain, reserved-cell). A count that fits neither is an error: pass `unit_channels`."""
    for base, stacks, encoding in ((EXTENDED_CHANNELS, range(1, 5), "extended"),
                                   (STANDARD_CHANNELS, range(1, 9), "standard")):
        if any(0 <= num_channels - k * base <= 3 for k in stacks):
            return unit_channels_for(encoding)
    raise ValueError(f"observation has {num_channels} channels, which is neither the standard "
                     f"({STANDARD_CHANNELS}) nor the extended ({EXTENDED_CHANNELS}) encoding "
                     f"(times 1-4 stacked frames, plus up to 3 extra planes); pass "
                     f"unit_channels for a custom layout")

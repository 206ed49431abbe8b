"""The raw reward vector of one player for one step (thesis Table 7.4) and the military score
(Table 9.3's note).

Nine components, in the order of the thesis's public code (`microrts_agent/envs/rl_vec_env.py`
`_init_reward_functions`, indices 0-8; its index 9, the military score, drives the cost head
and is `military_score` here):

    win_draw_loss, resource_gather, produce_worker, produce_base, produce_barracks, attack,
    produce_light, produce_heavy, produce_ranged

The shaping components follow Java 0.6.0's timing (spec §8.5, C12): they count the actions
*issued* this step as Java's reward trace sees them (after validity, before CANCEL_BOTH: the
engine's `StepInfo.issued_*`), not their outcomes. So `produce_base + produce_barracks` is 0.6.0's
`ProduceBuildingRewardFunction`, `produce_light + produce_heavy + produce_ranged` its
`ProduceCombatUnitRewardFunction`, and `resource_gather` counts each issued HARVEST and each
issued RETURN (`gather="delivered"` counts the resources delivered to a base instead, the
thesis's wording). `attack` counts issued attacks whose target cell holds a unit on the
pre-step board (0.6.0's `AttackRewardFunction`). `win_draw_loss` is +1 / -1 when the game ends
with a winner, and a draw scores `draw` (0, the thesis and RAISocketAI convention, or -1 as
0.6.0's `WinLossRewardFunction`). A time-limit truncation scores 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp

from jaxrts.env import rules
from jaxrts.env.state import ATTACK, HARVEST, PRODUCE, RETURN, GameParams, GameState, StepInfo
from jaxrts.env.units import BARRACKS, BASE, HEAVY, LIGHT, RANGED, WORKER

COMPONENT_NAMES = ("win_draw_loss", "resource_gather", "produce_worker", "produce_base",
                   "produce_barracks", "attack", "produce_light", "produce_heavy",
                   "produce_ranged")
NUM_COMPONENTS = len(COMPONENT_NAMES)
WIN_DRAW_LOSS, RESOURCE_GATHER, PRODUCE_WORKER, PRODUCE_BASE, PRODUCE_BARRACKS, ATTACK_REWARD, \
    PRODUCE_LIGHT, PRODUCE_HEAVY, PRODUCE_RANGED = range(NUM_COMPONENTS)
# Thesis Table 7.4 defaults, in COMPONENT_NAMES order.
DEFAULT_WEIGHTS = (10.0, 1.0, 1.0, 0.1, 0.1, 1.0, 4.0, 4.0, 4.0)
GATHER_MODES = ("issued", "delivered")
# Produced type of each produce component.
_PRODUCED = {PRODUCE_WORKER: WORKER, PRODUCE_BASE: BASE, PRODUCE_BARRACKS: BARRACKS,
             PRODUCE_LIGHT: LIGHT, PRODUCE_HEAVY: HEAVY, PRODUCE_RANGED: RANGED}


@dataclass(frozen=True)
class RewardConfig:
    """Static reward options: `weights` (9, COMPONENT_NAMES order, Table 7.4 defaults),
    `gather` ("issued": +1 per issued harvest and per issued return, Java 0.6.0; "delivered":
    +1 per resource unit delivered to a base), `draw` (0.0 the thesis, or -1.0 as 0.6.0)."""

    weights: tuple = DEFAULT_WEIGHTS
    gather: str = "issued"
    draw: float = 0.0

    def __post_init__(self):
        w = tuple(float(x) for x in self.weights)
        if len(w) != NUM_COMPONENTS:
            raise ValueError(f"RewardConfig.weights: expected {NUM_COMPONENTS} weights "
                             f"({', '.join(COMPONENT_NAMES)}), got {len(w)}")
        object.__setattr__(self, "weights", w)
        if self.gather not in GATHER_MODES:
            raise ValueError(f"RewardConfig.gather must be one of {GATHER_MODES}, "
                             f"got {self.gather!r}")
        if float(self.draw) not in (0.0, -1.0):
            raise ValueError(f"RewardConfig.draw must be 0 (thesis) or -1 (gym-microrts 0.6.0), "
                             f"got {self.draw!r}")

    def weight_vector(self):
        """The weights as a `(9,)` float32 array."""
        return jnp.asarray(self.weights, jnp.float32)


def reward_components(params: GameParams, prev_state: GameState, state: GameState,
                      info: StepInfo, player, config: RewardConfig = RewardConfig()):
    """The raw, unweighted `(9,)` float32 rewards of `player` (may be traced) for the step that
    led from `prev_state` (pre-issue) to `state` (after the cycle, *before* any auto-reset) with
    the engine's `info`. The scalar reward is `weights @ components`."""
    player = jnp.asarray(player, jnp.int32)
    mine = (prev_state.owner.astype(jnp.int32) == player)  # the acting unit's owner at issue
    t = info.issued_type.astype(jnp.int32)
    ptype = info.issued_produce_type.astype(jnp.int32)

    def count(cond):
        return jnp.sum(mine & cond).astype(jnp.float32)

    comps = [None] * NUM_COMPONENTS
    opponent_wins = info.winner.astype(jnp.int32) == 1 - player
    comps[WIN_DRAW_LOSS] = jnp.where(
        info.game_over,
        jnp.where(info.winner.astype(jnp.int32) == player, 1.0,
                  jnp.where(opponent_wins, -1.0, float(config.draw))), 0.0).astype(jnp.float32)
    if config.gather == "issued":
        comps[RESOURCE_GATHER] = count((t == HARVEST) | (t == RETURN))
    else:
        comps[RESOURCE_GATHER] = delivered_resources(params, prev_state, state, player)
    for comp, produced in _PRODUCED.items():
        comps[comp] = count((t == PRODUCE) & (ptype == produced))
    target = rules.unit_at(params, prev_state, info.issued_target_x.astype(jnp.int32),
                           info.issued_target_y.astype(jnp.int32))
    comps[ATTACK_REWARD] = count((t == ATTACK) & (target >= 0))
    return jnp.stack(comps).astype(jnp.float32)


def delivered_resources(params: GameParams, prev_state: GameState, state: GameState, player):
    """Resources `player`'s workers delivered to a base in this step's cycle, as float32: the
    change of the player's resources plus the costs its produces paid on completion (the only
    other change). A produce completed this cycle made a unit whose creation key is at least the
    pre-step `next_creation_key` (its slot keeps type and owner even if it died in the same
    cycle, and is never reused within it)."""
    player = jnp.clip(jnp.asarray(player, jnp.int32), 0, 1)
    new = ((state.creation_key >= prev_state.next_creation_key)
           & (state.owner.astype(jnp.int32) == player))
    paid = jnp.sum(jnp.where(new, rules.by_type(params.utt.cost, state.unit_type.astype(jnp.int32)),
                             0))
    delta = state.player_resources[player] - prev_state.player_resources[player]
    return (delta + paid).astype(jnp.float32)


def military_score(params: GameParams, state: GameState, player):
    """The normalised military score of Table 9.3's note, `(S_own - S_opp) / (S_own + S_opp + 1)`
    in (-1, 1), with `S = sum over the player's units of cost * (1 + hp / max_hp)` (every
    player-owned unit, buildings and workers included, as the thesis's
    `MilitaryScoreRewardFunction` from RAISocketAI sums `afterGs.getUnits()`). float32 scalar;
    the cost head's reward is its temporal difference, with 0 before the first step."""
    player = jnp.asarray(player, jnp.int32)
    ut = state.unit_type.astype(jnp.int32)
    cost = rules.by_type(params.utt.cost, ut).astype(jnp.float32)
    max_hp = jnp.maximum(rules.by_type(params.utt.hp, ut), 1).astype(jnp.float32)
    value = jnp.where(state.alive, cost * (1.0 + state.hp.astype(jnp.float32) / max_hp), 0.0)
    owner = state.owner.astype(jnp.int32)
    own = jnp.sum(jnp.where(owner == player, value, 0.0))
    opp = jnp.sum(jnp.where(owner == 1 - player, value, 0.0))
    return ((own - opp) / (own + opp + 1.0)).astype(jnp.float32)


def cost_reward(params: GameParams, prev_state: GameState, state: GameState, player,
                episode_start):
    """The cost head's per-step reward (Table 9.3's note): `s_t - s_{t-1}` of `military_score`
    from the state before the step to the state after it (before any auto-reset), with
    `s_{t-1} = 0` on an episode's first step (`episode_start`), so an episode's cost rewards sum
    to the score it ends on. float32 scalar."""
    before = jnp.where(episode_start, jnp.float32(0.0), military_score(params, prev_state, player))
    return military_score(params, state, player) - before


__all__ = ["ATTACK_REWARD", "COMPONENT_NAMES", "DEFAULT_WEIGHTS", "GATHER_MODES",
           "NUM_COMPONENTS", "PRODUCE_BARRACKS", "PRODUCE_BASE", "PRODUCE_HEAVY", "PRODUCE_LIGHT",
           "PRODUCE_RANGED", "PRODUCE_WORKER", "RESOURCE_GATHER", "RewardConfig", "WIN_DRAW_LOSS",
           "cost_reward", "delivered_resources", "military_score", "reward_components"]

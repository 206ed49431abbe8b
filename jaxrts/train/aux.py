"""The auxiliary losses of thesis §9.5 (Table 9.4) in the compiled trainer: targets, data, Eq. 9.10.

Four flags, each turning on one head of `jaxrts.nets.aux_heads` (which reads the critic's input
features, so its gradient reaches the shared encoder and that head only) and one term of

    L_total = L_PPO + sum_i c_i * L_aux,i                      (Eq. 9.10)

- `--aux-spatial` (head `ownership`, c = 0.1): per cell, [a unit of the learner stands here, an
  enemy unit stands here], binary cross-entropy per cell;
- `--aux-unit-count` (`unit_count`, 0.1): the 12-vector [own Base, Barracks, Worker, Light, Heavy,
  Ranged, enemy ...] of alive units (raw counts), MSE;
- `--aux-contrastive` (`contrastive`, 0.05): InfoNCE between the embedding of the observation at
  t (the anchor, with gradient) and the embedding of the same env's observation at t+1 (the
  positive) against the other rows of the minibatch. The positives are the embeddings the rollout
  already computed when it acted (the pre-update network, no gradient: a target network, so a
  pair costs no second forward pass); pairs whose step ended an episode (t+1 is another game's
  first observation) are left out as anchors;
- `--aux-opponent-modeling` (`opponent`, 0.05): per enemy unit's cell, the action type it goes on
  to do from this state: the type issued to it this step (`StepInfo.issued_type`, as Java's
  reward trace sees it), else the type of its in-progress assignment, else NONE; focal
  cross-entropy over the cells holding an enemy unit (all other cells masked).

Targets come from the game state the observation was made on (the pre-step state) and the
step's issue trace, from the learner's seat (own / enemy), in the frame the network saw: under
`--augment-symmetry` the cell-indexed targets are flipped with the episode's mode like the
observation. A flag's coefficient multiplies its term: with coefficient 0 the shared parameters
train exactly as with the flag off (tests/train/test_aux.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxrts.env import symmetry as sym
from jaxrts.env.state import NONE, GameParams, GameState
from jaxrts.env.units import BASE, RANGED
from jaxrts.nets import aux_heads
from jaxrts.train.config import TrainConfig

# TrainConfig flag -> (network head, coefficient field), in `aux_heads.AUX_HEADS` order.
FLAGS: dict[str, tuple[str, str]] = {
    "aux_spatial": ("ownership", "aux_spatial_coef"),
    "aux_unit_count": ("unit_count", "aux_unit_count_coef"),
    "aux_contrastive": ("contrastive", "aux_contrastive_coef"),
    "aux_opponent_modeling": ("opponent", "aux_opponent_modeling_coef"),
}
# The heads whose targets are computed from the game state in the env step.
GAME_TARGETS = ("ownership", "unit_count", "opponent")
UNIT_TYPES = tuple(range(BASE, RANGED + 1))  # the six player-owned types, Base..Ranged


def heads(config: TrainConfig) -> tuple[str, ...]:
    """The network's auxiliary heads for `config` (`ActorCritic(aux=...)`)."""
    return tuple(head for flag, (head, _) in FLAGS.items() if getattr(config, flag))


def coefficients(config: TrainConfig) -> dict[str, float]:
    """{head: c_i} of the enabled heads (Eq. 9.10)."""
    return {head: float(getattr(config, coef)) for flag, (head, coef) in FLAGS.items()
            if getattr(config, flag)}


# ---------------------------------------------------------------------------------------------
# Targets from the game state


def game_targets(names, params: GameParams, state: GameState, issued_type, seat, mode=None) -> dict:
    """One game's targets for the heads in `names` (of `GAME_TARGETS`), from `seat`'s side.

    `state` is the state the observation was made on, `issued_type` `(N,)` the step's
    `StepInfo.issued_type` (-1 where nothing was issued), `mode` the symmetry mode of the
    observation (None: unflipped). Returns {"ownership": (Hp, Wp, 2) float32, "unit_count": (12,)
    float32, "opponent": (Hp*Wp,) int32 labels, "opponent_mask": (Hp*Wp,) bool}, as enabled."""
    names = tuple(n for n in names if n in GAME_TARGETS)
    if not names:
        return {}
    hp, wp = params.padded_height, params.padded_width
    seat = jnp.asarray(seat, jnp.int32)
    owner = state.owner.astype(jnp.int32)
    # The slot standing on each cell (the engine keeps `occupancy` in step with the unit table).
    slot = state.occupancy.astype(jnp.int32)
    has = slot >= 0
    s = jnp.maximum(slot, 0)
    cell_owner = jnp.where(has & state.alive[s], owner[s], -1)
    own_cell, enemy_cell = cell_owner == seat, cell_owner == 1 - seat

    def frame(values):  # cell axis first, into the observation's frame
        return values if mode is None else sym.flip_cells(values, mode, params, axis=0)

    out = {}
    if "ownership" in names:
        grid = jnp.stack([own_cell, enemy_cell], axis=-1).astype(jnp.float32)
        out["ownership"] = frame(grid).reshape(hp, wp, 2)
    if "unit_count" in names:
        utype = state.unit_type.astype(jnp.int32)
        counts = [jnp.sum(state.alive & (owner == p) & (utype == t))
                  for p in (seat, 1 - seat) for t in UNIT_TYPES]
        out["unit_count"] = jnp.stack(counts).astype(jnp.float32)
    if "opponent" in names:
        issued = jnp.asarray(issued_type).astype(jnp.int32)[s]
        pending = jnp.where(state.busy[s], state.action_type.astype(jnp.int32)[s], NONE)
        label = jnp.where(issued >= 0, issued, pending)
        out["opponent"] = frame(jnp.where(enemy_cell, label, NONE))
        out["opponent_mask"] = frame(enemy_cell)
    return out


def batch_targets(names, params: GameParams, states: GameState, issued_type, seats, modes=None,
                  two_seats: bool = False) -> dict:
    """`game_targets` over a group's games (leading axis G; `seats` and `modes` (G,), `modes`
    None when unflipped). Self-play groups (`two_seats`, `seats` ignored) give both seats of each
    game, `(2G, ...)` in the env batch's order (seat 0 then seat 1 of each game)."""
    if not any(n in GAME_TARGETS for n in names):
        return {}

    def one(state, issued, seat, mode):
        if not two_seats:
            return game_targets(names, params, state, issued, seat, mode)
        both = [game_targets(names, params, state, issued, p, mode) for p in (0, 1)]
        return jax.tree.map(lambda a, b: jnp.stack([a, b]), *both)

    out = jax.vmap(one, in_axes=(0, 0, None if two_seats else 0, None if modes is None else 0))(
        states, issued_type, None if two_seats else seats, modes)
    if two_seats:
        out = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), out)
    return out


# ---------------------------------------------------------------------------------------------
# The update's data and the loss


def embedding(policy, params, obs):
    """The contrastive head's embedding of a batch of observations (no gradient)."""
    out = policy.net.apply(params, obs.planes)
    return jax.lax.stop_gradient(out.aux["contrastive"])


def update_data(names, rollout_aux: dict, last_embedding, done) -> dict:
    """The rollout's `(T, B, ...)` aux records as the update's data: the game targets as they
    are, and for the contrastive head the positive of each transition (the embedding of the same
    env's next observation: the next step's record, or `last_embedding` (B, D) after the last
    step) with `contrastive_valid` = the step did not end the episode."""
    data = {k: v for k, v in rollout_aux.items() if k != "embedding"}
    if "contrastive" in names:
        emb = rollout_aux["embedding"]
        data["contrastive_positive"] = jnp.concatenate([emb[1:], last_embedding[None]], axis=0)
        data["contrastive_valid"] = ~done
    return data


def losses(names, aux_out: dict, mb: dict) -> dict:
    """{head: L_aux} for a minibatch: `aux_out` the network's predictions, `mb` the targets."""
    out = {}
    if "ownership" in names:
        out["ownership"] = aux_heads.ownership_loss(aux_out["ownership"], mb["ownership"])
    if "unit_count" in names:
        out["unit_count"] = aux_heads.unit_count_loss(aux_out["unit_count"], mb["unit_count"])
    if "contrastive" in names:
        out["contrastive"] = aux_heads.info_nce_loss(aux_out["contrastive"],
                                                     mb["contrastive_positive"],
                                                     mask=mb["contrastive_valid"])
    if "opponent" in names:
        logits = aux_out["opponent"]
        logits = logits.reshape(logits.shape[0], -1, logits.shape[-1])
        out["opponent"] = aux_heads.focal_loss(logits, mb["opponent"], mb["opponent_mask"])
    return out


def add_losses(total, terms: dict, coefs: dict, aux_out: dict, mb: dict):
    """Eq. 9.10: `total + sum_i c_i L_i`, each term logged as `aux_<head>`."""
    per = losses(tuple(coefs), aux_out, mb)
    for name, value in per.items():
        total = total + coefs[name] * value
    return total, dict(terms, **{f"aux_{k}": v for k, v in per.items()})

"""The policy head: GridNet's factored masked categorical, hierarchical masking, autoregression.

Per map cell the network gives 78 logits, the concatenation of the 7 components of the GridNet
action (thesis Table 7.3): type 6 | move dir 4 | harvest dir 4 | return dir 4 | produce dir 4 |
produce type 7 | attack offset 49, in the env's mask layout (`Observation.action_mask`).

- Masking: an invalid entry's logit is replaced by -1e8 (the thesis's `mask_value`), so its
  probability is exactly 0 in float32 (exp underflows), it is never sampled, its log-prob and
  entropy terms are exactly 0 (0 * finite), and no gradient reaches its logit. A component whose
  entries are all invalid (every component of a non-source cell) becomes uniform: harmless,
  since only source cells are counted.
- The joint log-prob and entropy of an observation are sums over its source cells (cells with
  an idle own unit, `Observation.source_mask`) of the 7 components' terms; with
  `hierarchical=True` component k > 0 counts only when the chosen type is its parent
  (Eq. 9.2, Fig. 9.2): move <- MOVE(1), harvest <- HARVEST(2), return <- RETURN(3),
  produce dir and produce type <- PRODUCE(4), attack <- ATTACK(5).
- Autoregressive (Eq. 9.1): component k's logits are a linear map of the cell's feature vector
  concatenated with 8-d embeddings of the components chosen before it.
"""

from __future__ import annotations

import distrax
import flax.linen as nn
import jax
import jax.numpy as jnp

NVEC: tuple[int, ...] = (6, 4, 4, 4, 4, 7, 49)
NUM_LOGITS = sum(NVEC)  # 78
OFFSETS: tuple[int, ...] = tuple(sum(NVEC[:k]) for k in range(len(NVEC) + 1))
ACTION_TYPES = ("NOOP", "MOVE", "HARVEST", "RETURN", "PRODUCE", "ATTACK")
COMPONENTS = ("type", "move_dir", "harvest_dir", "return_dir", "produce_dir", "produce_type",
              "attack")
# PARENT[k]: the action type that makes component k active; -1: always active (the type itself).
PARENT: tuple[int, ...] = (-1, 1, 2, 3, 4, 4, 5)
MASK_VALUE = -1e8


def split(x: jax.Array) -> tuple[jax.Array, ...]:
    """(..., 78) -> the 7 components' (..., n_k)."""
    if x.shape[-1] != NUM_LOGITS:
        raise ValueError(f"expected {NUM_LOGITS} per-cell logits/mask entries, got {x.shape[-1]}")
    return tuple(x[..., OFFSETS[k]:OFFSETS[k + 1]] for k in range(len(NVEC)))


def mask_logits(logits: jax.Array, mask: jax.Array) -> jax.Array:
    """Invalid entries (mask False) -> MASK_VALUE; `mask` is bool or 0/1 of the same shape."""
    return jnp.where(mask.astype(bool), logits, jnp.asarray(MASK_VALUE, logits.dtype))


def distributions(logits: jax.Array, mask: jax.Array) -> tuple[distrax.Categorical, ...]:
    """The 7 masked categoricals of every cell, each with batch shape `logits.shape[:-1]`."""
    return tuple(distrax.Categorical(logits=l) for l in split(mask_logits(logits, mask)))


def sample(key: jax.Array, logits: jax.Array, mask: jax.Array) -> jax.Array:
    """Independent samples of the 7 components: (..., 78) -> int32 (..., 7)."""
    keys = jax.random.split(key, len(NVEC))
    return jnp.stack([d.sample(seed=k) for d, k in zip(distributions(logits, mask), keys)],
                     axis=-1).astype(jnp.int32)


def mode(logits: jax.Array, mask: jax.Array) -> jax.Array:
    """The greedy action (per-component argmax over valid entries): int32 (..., 7)."""
    return jnp.stack([jnp.argmax(l, axis=-1) for l in split(mask_logits(logits, mask))],
                     axis=-1).astype(jnp.int32)


def hierarchical_weights(action_type: jax.Array) -> jax.Array:
    """m_k of Eq. 9.2 for each cell: (...,) chosen type -> (..., 7) float32 in {0, 1}."""
    parent = jnp.asarray(PARENT, jnp.int32)
    return ((parent < 0) | (action_type[..., None] == parent)).astype(jnp.float32)


def component_log_prob_entropy(logits, mask, actions):
    """Per-cell, per-component log pi_k(a_k) and entropy H_k: two (..., 7) float32 arrays."""
    dists = distributions(logits, mask)
    lp = jnp.stack([d.log_prob(actions[..., k]) for k, d in enumerate(dists)], axis=-1)
    ent = jnp.stack([d.entropy() for d in dists], axis=-1)
    return lp, ent


def log_prob_entropy(logits: jax.Array, mask: jax.Array, actions: jax.Array,
                     source_mask: jax.Array, hierarchical: bool = False
                     ) -> tuple[jax.Array, jax.Array]:
    """Joint log-prob and entropy of `actions` (..., HW, 7) under the masked policy
    `logits` (..., HW, 78): sums over the 7 components (gated by Eq. 9.2 when `hierarchical`)
    and over the source cells (`source_mask` (..., HW)). Returns two (...,) arrays."""
    lp, ent = component_log_prob_entropy(logits, mask, actions)
    w = source_mask.astype(lp.dtype)[..., None]
    if hierarchical:
        w = w * hierarchical_weights(actions[..., 0])
    return jnp.sum(lp * w, axis=(-2, -1)), jnp.sum(ent * w, axis=(-2, -1))


class AutoregressiveHead(nn.Module):
    """Eq. 9.1: l_k = W_k [f, e_0(a_0), ..., e_{k-1}(a_{k-1})] + b_k, embeddings of size 8.

    `__call__(features, actions)` gives the teacher-forced logits of given actions (the PPO
    update); `sample` draws the components one after another (the rollout), feeding each
    sampled component's embedding to the next. Both return the full (..., 78) logits, so
    `log_prob_entropy` applies unchanged."""

    embed_dim: int = 8

    def setup(self):
        init = nn.initializers.orthogonal(0.01)
        self.heads = [nn.Dense(n, kernel_init=init, bias_init=nn.initializers.zeros,
                               name=f"head_{k}") for k, n in enumerate(NVEC)]
        self.embeddings = [nn.Embed(n, self.embed_dim, name=f"embed_{k}")
                           for k, n in enumerate(NVEC[:-1])]

    def __call__(self, features: jax.Array, actions: jax.Array) -> jax.Array:
        parts, out = [features], []
        for k in range(len(NVEC)):
            out.append(self.heads[k](jnp.concatenate(parts, axis=-1)))
            if k < len(NVEC) - 1:
                parts.append(self.embeddings[k](actions[..., k]))
        return jnp.concatenate(out, axis=-1)

    def sample(self, key: jax.Array, features: jax.Array, mask: jax.Array, greedy: bool = False
               ) -> tuple[jax.Array, jax.Array]:
        masks = split(mask)
        keys = jax.random.split(key, len(NVEC))
        parts, out, acts = [features], [], []
        for k in range(len(NVEC)):
            lk = self.heads[k](jnp.concatenate(parts, axis=-1))
            out.append(lk)
            mk = mask_logits(lk, masks[k])
            ak = (jnp.argmax(mk, -1) if greedy else
                  distrax.Categorical(logits=mk).sample(seed=keys[k])).astype(jnp.int32)
            acts.append(ak)
            if k < len(NVEC) - 1:
                parts.append(self.embeddings[k](ak))
        return jnp.stack(acts, axis=-1), jnp.concatenate(out, axis=-1)

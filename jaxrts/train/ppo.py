"""PPO as one compiled function: `make_train(config) -> train(key)` (PureJaxRL-style).

One PPO *update* is, inside `jit`:
1. a rollout `lax.scan` of `num_steps` steps: the learner's network acts for the whole env batch
   (one forward pass), every opponent group steps its own envs with its own bot (rollout.py),
   episodes auto-reset and their returns / outcomes are accumulated;
2. GAE backwards (`gae.gae`, `lax.scan`), optionally PAE;
3. `update_epochs` epochs × `num_minibatches` minibatches of the clipped PPO loss
   (`losses.ppo_loss`), each a gradient step of the optax chain (clip 0.5, Adam, annealed LR),
   with the entropy coefficient of this update and per-minibatch advantage normalisation.

`Trainer.update_chunk(runner, n)` runs n updates as one `lax.scan` (the host loop's chunk);
`train(key)` runs all of them. Everything is a pure function of the `RunnerState` (network and
optimiser state, env and bot states, running episode accumulators, MCW win-rate windows, PRNG key,
update counter), so `train_seeds` trains several seeds in one call (their updates vmapped) and a
run cut into chunks is bit-identical to one that is not.

Supported Table 9.2 mechanisms: `--hierarchical-mask`, `--autoregressive`, `--gelu`,
`--spp-critic` (network options), `--pae-keep`, `--prioritized-sampling` (MCW), `--reward-schedule`,
`--phase-steps` with `--phase-lr` / `--phase-ent-coef` / `--phase-shaped-weight` /
`--phase-advantage-weights` / `--phase-vf-coef`, `--reward-unit-build-time`,
`--triple-value-heads` with `--advantage-weights`, `--popart`, `--hl-gauss` (the value side,
`jaxrts.train.values`: a GAE per head, the blend of Eq. 9.3, PopArt's statistics in the
`RunnerState` and its rescale inside the update), `--extended-obs`, `--filtered-masks`,
`--reserved-obs` (env options), `--bootstrap-truncated`, `--init-from` (the network a run
starts from, `jaxrts.train.finetune`), the auxiliary losses `--aux-spatial`, `--aux-unit-count`,
`--aux-contrastive`, `--aux-opponent-modeling` (Eq. 9.10, `aux.py`: targets from the game state in
the rollout, one forward pass for PPO and the heads), `--augment-symmetry` and `--frame-stack k`
(env wrappers, `rollout.wrap_env`), and the divergence guard `--on-nonfinite` (`guard.py`). The
others are refused by `check_supported` with the flag's name (never silently ignored).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxrts.train import aux as aux_lib
from jaxrts.train import gae as gae_lib
from jaxrts.train import guard as guard_lib
from jaxrts.train import losses, optim, schedule
from jaxrts.train import rollout as rollout_lib
from jaxrts.train import values as values_lib
from jaxrts.train.config import ConfigError, TrainConfig, validate

# Table 9.2 flags the compiled trainer does not implement yet: each is refused by name.
UNSUPPORTED_FLAGS = ("adaptive_opponents", "pfsp", "multi_map", "plr")


def check_supported(config: TrainConfig) -> None:
    on = [f for f in UNSUPPORTED_FLAGS if getattr(config, f)]
    if config.selfplay_pool_size:
        on.append("selfplay_pool_size")
    if on:
        raise ConfigError(f"make_train does not implement {', '.join(on)} yet; turn "
                          f"{'it' if len(on) == 1 else 'them'} off")


# ---------------------------------------------------------------------------------------------
# The policy: a thin adapter over jaxrts.nets' ActorCritic


@dataclasses.dataclass(frozen=True)
class Policy:
    """`net` is a flax module with `act(obs, action_mask, source_mask, key=, actions=, greedy=,
    hierarchical=) -> PolicyOutput` (jaxrts.nets.ActorCritic). Values are `(B, H)`, the
    network's value heads `heads` in order (shaped first; normalised under PopArt)."""

    net: Any
    hierarchical: bool = False
    heads: tuple[str, ...] = ("shaped",)

    def init(self, key, obs):
        return self.net.init(key, obs.planes[:1])

    def _values(self, values: dict):
        return jnp.stack([values[h] for h in self.heads], axis=-1)

    def act(self, params, key, obs, greedy: bool = False):
        out = self.net.apply(params, obs.planes, obs.action_mask, obs.source_mask, key=key,
                             greedy=greedy, hierarchical=self.hierarchical, method=self.net.act)
        return out.actions, out.log_prob, self._values(out.values)

    def forward(self, params, obs, actions):
        """The network's whole `PolicyOutput` on given actions (values, value logits, aux)."""
        return self.net.apply(params, obs.planes, obs.action_mask, obs.source_mask, actions=actions,
                              hierarchical=self.hierarchical, method=self.net.act)

    def evaluate(self, params, obs, actions):
        out = self.forward(params, obs, actions)
        return out.log_prob, out.entropy, self._values(out.values)

    def value(self, params, obs):
        return self._values(self.net.apply(params, obs.planes).values)

    def act_output(self, params, key, obs):
        """`act`'s forward pass with everything it computes (`nets.PolicyOutput`: the
        auxiliary heads' predictions too)."""
        return self.net.apply(params, obs.planes, obs.action_mask, obs.source_mask, key=key,
                              hierarchical=self.hierarchical, method=self.net.act)


def make_policy(config: TrainConfig) -> Policy:
    from jaxrts import nets  # noqa: PLC0415

    options = dict(gelu=config.gelu, spp=config.spp_critic, autoregressive=config.autoregressive,
                   ar_embed=config.ar_embed_dim, aux=aux_lib.heads(config))
    if config.arch_channels is not None:
        options["channels"] = config.arch_channels
    heads = values_lib.head_spec(config).names
    options.update(value_heads=heads, popart=config.popart, hl_gauss=config.hl_gauss)
    return Policy(nets.make_network(config.architecture, **options), hierarchical=config.hierarchical_mask,
                  heads=heads)


# ---------------------------------------------------------------------------------------------
# State


@struct.dataclass
class WinWindows:
    """Per-group sliding windows of the last `W` outcomes (1 win, 0 otherwise) for MCW."""

    outcomes: jnp.ndarray  # (K, W) float32
    count: jnp.ndarray  # (K,) int32, filled entries (<= W)
    ptr: jnp.ndarray  # (K,) int32, next write position

    def win_rate(self):
        """(K,) win rate over the window; 0.5 (a weight of 1) before any game ended."""
        n = self.count.astype(jnp.float32)
        return jnp.where(n > 0, jnp.sum(self.outcomes, axis=1) / jnp.maximum(n, 1.0), 0.5)


def push_outcomes(win: WinWindows, group, done, outcome) -> WinWindows:
    """Append the outcomes of `done` events (flat arrays in time order, `group` their group) to
    each group's window; of more than W new events only the last W are kept (unique slots)."""
    k_groups, width = win.outcomes.shape
    outcomes, count, ptr = win.outcomes, win.count, win.ptr
    rows = []
    for k in range(k_groups):
        m = done & (group == k)
        rank = jnp.cumsum(m.astype(jnp.int32)) - 1
        n = jnp.sum(m.astype(jnp.int32))
        keep = m & (rank >= n - width)
        pos = jnp.where(keep, (ptr[k] + rank) % width, width)
        rows.append(outcomes[k].at[pos].set(outcome, mode="drop"))
        count = count.at[k].set(jnp.minimum(count[k] + n, width))
        ptr = ptr.at[k].set((ptr[k] + n) % width)
    return WinWindows(outcomes=jnp.stack(rows), count=count, ptr=ptr)


@struct.dataclass
class RunnerState:
    params: Any
    opt_state: Any
    env_states: Any
    obs: Any
    stats: rollout_lib.EnvStats
    wins: WinWindows
    key: jnp.ndarray
    update: jnp.ndarray  # () int32, updates done
    value_stats: values_lib.ValueStats  # PopArt mu / sigma per value head
    guard: guard_lib.GuardState  # the divergence guard's record (guard.py)


@struct.dataclass
class Transition:
    obs: Any
    action: jnp.ndarray
    logp: jnp.ndarray
    value: jnp.ndarray  # (B, H) denormalised values of the H heads
    reward: jnp.ndarray
    head_reward: jnp.ndarray  # (B, H) each head's reward (values.head_rewards)
    terminated: jnp.ndarray
    truncated: jnp.ndarray
    final_value: jnp.ndarray
    # episode bookkeeping (only meaningful where done)
    ep_return: jnp.ndarray
    ep_raw: jnp.ndarray
    ep_length: jnp.ndarray
    win: jnp.ndarray
    draw: jnp.ndarray
    aux: Any = None  # {name: (B, ...)}: aux game targets and the contrastive embedding (aux.py)


class Trainer(NamedTuple):
    """The pieces of a compiled run. `init(key) -> RunnerState`; `update_chunk(runner, n) ->
    (runner, metrics stacked over the n updates)`; `train(key) -> (runner, metrics)`;
    `evaluate(params, key, bot, num_games, greedy)` (see `evaluation`); `rollout(runner, key,
    env_params) -> (runner, Transition (T, B, ...))`, the update's rollout alone."""

    config: TrainConfig
    policy: Policy
    batch: rollout_lib.EnvBatch
    env_params: Any
    init: Callable
    update: Callable
    update_chunk: Callable
    train: Callable
    rollout: Callable | None = None


def make_trainer(config: TrainConfig, policy: Policy | None = None, bots=None, ported="registry") -> Trainer:
    """Validate `config` (host-side, before tracing) and build the pure training functions.

    `policy` defaults to `make_policy(config)`; `bots` ({canonical name: (policy, init)}) to
    `jaxrts.agents.registry`; `ported` is passed to `validate` (default: the registry)."""
    if bots is not None and ported == "registry":
        ported = frozenset(bots)
    validate(config, ported=ported)
    check_supported(config)
    policy = policy or make_policy(config)
    batch = rollout_lib.make_env_batch(config, bots)
    env_params = rollout_lib.load_params(config)
    tx = optim.make_optimizer(config)
    ent_schedule = schedule.entropy_coef(config)
    reward_schedule = schedule.reward_weights(config, rollout_lib.reward_weights(config))
    spec = values_lib.head_spec(config)
    blend_schedule = schedule.advantage_weights(config)
    vf_schedule = schedule.value_coefs(config) if config.phase_vf_coef is not None else None
    init_net = _init_from(config, policy, spec, batch) if config.init_from is not None else None
    group_of_env = jnp.asarray(batch.group_index())
    num_groups = len(batch.groups)
    B, T = batch.num_envs, config.num_steps
    mb_size, n_mb = config.minibatch_size, config.num_minibatches
    aux_names, aux_coefs = aux_lib.heads(config), aux_lib.coefficients(config)

    def init(key) -> RunnerState:
        k_env, k_net, k_run = jax.random.split(key, 3)
        env_states, obs = batch.reset(k_env, env_params)
        params = policy.init(k_net, obs)
        value_stats = values_lib.ValueStats.create(spec.num)
        if init_net is not None:  # --init-from: the source's network (and PopArt statistics)
            params, value_stats = jax.tree.map(jnp.asarray, init_net)
        return RunnerState(
            params=params, opt_state=tx.init(params), env_states=env_states, obs=obs,
            stats=rollout_lib.EnvStats(ret=jnp.zeros((B,), jnp.float32),
                                       raw=jnp.zeros((B, rewards_dim()), jnp.float32)),
            wins=WinWindows(outcomes=jnp.zeros((num_groups, config.priority_window), jnp.float32),
                            count=jnp.zeros((num_groups,), jnp.int32), ptr=jnp.zeros((num_groups,), jnp.int32)),
            key=k_run, update=jnp.zeros((), jnp.int32), value_stats=value_stats,
            guard=guard_lib.GuardState.initial())

    def rollout(runner: RunnerState, key, params_env):
        params = runner.params
        denorm = lambda v: values_lib.denormalize(spec, runner.value_stats, v)  # noqa: E731

        def step(carry, k):
            env_states, obs, stats = carry
            k_act, k_env = jax.random.split(k)
            if aux_names:
                pol = policy.act_output(params, k_act, obs)
                action, logp, value = pol.actions, pol.log_prob, policy._values(pol.values)
            else:
                action, logp, value = policy.act(params, k_act, obs)
            value = denorm(value)
            env_states, next_obs, out = batch.step(k_env, env_states, action, params_env)
            if config.bootstrap_truncated:
                final_value = denorm(policy.value(params, out.final_obs))
            else:
                final_value = jnp.zeros_like(value)
            done = out.terminated | out.truncated
            ret = stats.ret + out.reward
            raw = stats.raw + out.raw
            tr = Transition(obs=obs, action=action, logp=logp, value=value, reward=out.reward,
                            head_reward=values_lib.head_rewards(spec, out.reward, out.raw, out.cost),
                            terminated=out.terminated, truncated=out.truncated, final_value=final_value,
                            ep_return=ret, ep_raw=raw, ep_length=out.length,
                            win=(out.winner == out.seat), draw=(out.winner < 0))
            if aux_names:
                tr = tr.replace(aux=rollout_aux(out, pol))
            stats = rollout_lib.EnvStats(ret=jnp.where(done, 0.0, ret), raw=jnp.where(done[:, None], 0.0, raw))
            return (env_states, next_obs, stats), tr

        (env_states, obs, stats), traj = jax.lax.scan(
            step, (runner.env_states, runner.obs, runner.stats), jax.random.split(key, T))
        return runner.replace(env_states=env_states, obs=obs, stats=stats), traj

    def rollout_aux(out, pol) -> dict:
        """What a rollout step records for the aux losses: the env's game targets and, for the
        contrastive head, the embedding of the observation the step acted on."""
        rec = dict(out.aux)
        if "contrastive" in aux_names:
            rec["embedding"] = pol.aux["contrastive"]
        return rec

    def loss_fn(params, mb, ent_coef, heads):
        out = policy.forward(params, mb["obs"], mb["action"])
        logp, entropy = out.log_prob, out.entropy
        # Eq. 9.3's blend of the heads' z-scored advantages (one head: the baseline's normalisation).
        adv = values_lib.blend_advantages(spec, mb["adv"], heads["blend"],
                                          mb["keep"] if config.pae_keep > 0 else None, config.norm_adv)
        if config.pae_keep > 0:
            adv = jnp.where(mb["keep"], adv, 0.0)
        total, terms = head_losses(out, logp, entropy, adv, mb, ent_coef, heads)
        if aux_names:
            total, terms = aux_lib.add_losses(total, terms, aux_coefs, out.aux, mb["aux"])
        return total, terms

    def head_losses(out, logp, entropy, adv, mb, ent_coef, heads):
        """Eq. 3.17 with one value loss per head, each with its c_v: pg - beta H + sum_h c_h L_h."""
        pg, stats = losses.policy_loss(logp, mb["logp"], adv, config.clip_coef,
                                       mb["weight"] if config.prioritized_sampling else None)
        v_losses = values_lib.head_value_losses(spec, policy._values(out.values), out.value_logits,
                                                mb["value"], mb["ret"], heads["stats"], config.clip_coef,
                                                config.clip_vloss)
        ent = jnp.mean(entropy)
        vf = heads["vf"]
        v_term = vf[0] * v_losses[0]
        for i in range(1, spec.num):
            v_term = v_term + vf[i] * v_losses[i]
        total = pg - ent_coef * ent + v_term
        terms = {"pg_loss": pg, "v_loss": v_losses[0], "entropy": ent, **stats}
        terms.update({f"v_loss_{name}": v_losses[i] for i, name in enumerate(spec.names) if i > 0})
        return total, terms

    def head_settings(u, stats):
        """This update's blend weights, value-loss coefficients (phase-scheduled or the config's
        constants) and PopArt statistics, as the loss reads them."""
        vf = (vf_schedule(u) if vf_schedule is not None else
              (config.vf_coef, config.vf_coef_sparse, config.vf_coef_cost))
        blend = blend_schedule(u)
        return {"blend": blend[: spec.num], "vf": vf, "stats": stats}

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def unguarded_update(runner: RunnerState):
        key, k_roll, k_perm = jax.random.split(runner.key, 3)
        u = runner.update
        params_env = env_params.replace(reward_weights=reward_schedule(u))
        runner, traj = rollout(runner, k_roll, params_env)
        last_value = values_lib.denormalize(spec, runner.value_stats, policy.value(runner.params, runner.obs))
        adv, ret = values_lib.head_gae(spec, traj.head_reward, traj.value, traj.terminated, traj.truncated,
                                       last_value, traj.final_value, config.bootstrap_truncated)
        start_params, value_stats, value_metrics = popart(runner, ret, last_value)
        done = traj.terminated | traj.truncated
        keep = (gae_lib.pae_mask(traj.terminated, traj.truncated, config.pae_cutoff)
                if config.pae_keep > 0 else jnp.ones_like(done))
        groups_tb = jnp.broadcast_to(group_of_env, (T, B))
        wins = push_outcomes(runner.wins, groups_tb.reshape(-1), done.reshape(-1),
                             traj.win.reshape(-1).astype(jnp.float32))
        weight = losses.mcw_weights(wins.win_rate(), groups_tb)
        data = {"obs": traj.obs, "action": traj.action, "logp": traj.logp, "value": traj.value,
                "adv": adv, "ret": ret, "keep": keep, "weight": weight}
        if aux_names:
            last_emb = (aux_lib.embedding(policy, runner.params, runner.obs)
                        if "contrastive" in aux_names else None)
            data["aux"] = aux_lib.update_data(aux_names, traj.aux, last_emb, done)
        data = jax.tree.map(lambda x: x.reshape((T * B,) + x.shape[2:]), data)
        ent_coef = ent_schedule(u)
        heads = head_settings(u, value_stats)

        def epoch(carry, k):
            def minibatch(carry, idx):
                params, opt_state = carry
                mb = jax.tree.map(lambda x: x[idx], data)
                (loss, terms), grads = grad_fn(params, mb, ent_coef, heads)
                updates, opt_state = optim_update(grads, opt_state, params)
                params = optax.apply_updates(params, updates)
                terms = dict(terms, loss=loss, grad_norm=optax.global_norm(grads))
                return (params, opt_state), terms

            perm = jax.random.permutation(k, T * B)[: n_mb * mb_size].reshape(n_mb, mb_size)
            return jax.lax.scan(minibatch, carry, perm)

        (params, opt_state), terms = jax.lax.scan(
            epoch, (start_params, runner.opt_state), jax.random.split(k_perm, config.update_epochs))
        flags = guard_lib.finite_flags({k: v for k, v in terms.items() if k != "grad_norm"},
                                       terms["grad_norm"], params)
        metrics = {k: jnp.mean(v) for k, v in terms.items()}
        metrics.update(episode_metrics(traj, done, groups_tb, num_groups))
        metrics["explained_variance"] = losses.explained_variance(traj.value[..., 0].reshape(-1),
                                                                  ret[..., 0].reshape(-1))
        metrics["ent_coef"] = ent_coef
        metrics["learning_rate"] = schedule.learning_rate(config)(u)
        metrics["mcw_win_rate"] = wins.win_rate()
        metrics["reward_weights"] = params_env.reward_weights
        metrics["value_mean"] = jnp.mean(traj.value, axis=(0, 1))
        metrics.update(value_metrics)
        if spec.num > 1:
            metrics["advantage_weights"] = heads["blend"]
            metrics["vf_coefs"] = jnp.stack([jnp.asarray(c, jnp.float32) for c in heads["vf"]])
            for i, name in enumerate(spec.names[1:], 1):
                metrics[f"explained_variance_{name}"] = losses.explained_variance(
                    traj.value[..., i].reshape(-1), ret[..., i].reshape(-1))
        runner = runner.replace(params=params, opt_state=opt_state, wins=wins, key=key, update=u + 1,
                                value_stats=value_stats)
        return runner, metrics, flags

    # The divergence guard; `skip` keeps what the update learns (the network, its optimiser and
    # PopArt's statistics, which rescale the network) at their pre-update values.
    update = guard_lib.guarded(unguarded_update, config.on_nonfinite,
                               learned=("params", "opt_state", "value_stats"))

    def popart(runner: RunnerState, ret, last_value):
        """PopArt's step after GAE (Eq. 9.4 and the output-preserving rescale), with its metrics:
        the new statistics and how far the rescale moved the denormalised values of the
        bootstrap observations (`popart_rescale_error`, float rounding only)."""
        if not spec.popart:
            return runner.params, runner.value_stats, {}
        params, stats = values_lib.popart_step(spec, runner.params, runner.value_stats, ret)
        after = values_lib.denormalize(spec, stats, policy.value(params, runner.obs))
        return params, stats, {"popart_mu": stats.mu, "popart_sigma": stats.sigma,
                               "popart_rescale_error": values_lib.rescale_error(spec, last_value, after)}

    def optim_update(grads, opt_state, params):
        return tx.update(grads, opt_state, params)

    def update_chunk(runner: RunnerState, n: int):
        return jax.lax.scan(update, runner, None, length=n)

    def train(key):
        runner = init(key)
        return update_chunk(runner, config.num_updates)

    return Trainer(config=config, policy=policy, batch=batch, env_params=env_params, init=init,
                   update=update, update_chunk=update_chunk, train=train, rollout=rollout)


def _init_from(config: TrainConfig, policy: Policy, spec, batch) -> tuple:
    """`--init-from`'s `(params, value_stats)`, loaded and checked on the host before anything is
    traced (see `jaxrts.train.finetune`)."""
    from jaxrts.train import finetune  # noqa: PLC0415

    env_params = rollout_lib.load_params(config)
    obs = jax.eval_shape(lambda k: batch.reset(k, env_params)[1], jax.random.PRNGKey(0))
    return finetune.load_network(config, policy, spec, obs)


def rewards_dim() -> int:
    from jaxrts.env.rewards import NUM_COMPONENTS  # noqa: PLC0415

    return NUM_COMPONENTS


def episode_metrics(traj: Transition, done, groups_tb, num_groups: int) -> dict:
    """Sums over the episodes that ended in this rollout, per opponent group: counts, wins,
    draws, returns, per-component raw returns, lengths (the host divides for means)."""
    d = done.astype(jnp.float32)
    seg = lambda x: jax.ops.segment_sum((x * d).reshape(-1), groups_tb.reshape(-1), num_segments=num_groups)
    raw = jax.ops.segment_sum((traj.ep_raw * d[..., None]).reshape(-1, traj.ep_raw.shape[-1]),
                              groups_tb.reshape(-1), num_segments=num_groups)
    return {"episodes": seg(jnp.ones_like(d)), "wins": seg(traj.win.astype(jnp.float32)),
            "draws": seg(traj.draw.astype(jnp.float32)), "return_sum": seg(traj.ep_return),
            "length_sum": seg(traj.ep_length.astype(jnp.float32)), "raw_return_sum": raw}


def make_train(config: TrainConfig, **kwargs) -> Callable:
    """`train(key) -> (RunnerState, metrics per update)`: the whole run as one pure function."""
    return make_trainer(config, **kwargs).train


def train_seeds(trainer: Trainer, keys, mode: str = "vmap"):
    """Train one seed per key in one call: the updates of all seeds vmapped (mode "vmap", the
    fast path) or the whole runs one after another inside one compiled program (mode "map").

    In mode "vmap" the seeds' initial states are built one seed at a time (`lax.map` over
    `init`) and only the updates are vmapped. Batching `init` would batch the QR decompositions
    of the orthogonal initialiser, and on XLA:CPU (jax 0.10.2) a batched QR splits its batch
    over the intra-op thread pool from inside that pool's own threads: with several QRs in
    flight every pool thread waits on work queued behind it and the program never finishes
    (seen as every thread parked on a futex, native stacks in `jax::ParallelBatchMap` under
    `QrFactorization`). The result is the same function of the keys either way."""
    if mode == "vmap":
        runners = jax.lax.map(trainer.init, keys)
        return jax.vmap(lambda r: trainer.update_chunk(r, trainer.config.num_updates))(runners)
    if mode == "map":
        return jax.lax.map(trainer.train, keys)
    raise ValueError(f"train_seeds: mode must be 'vmap' or 'map', got {mode!r}")


def seed_keys(config: TrainConfig) -> jnp.ndarray:
    """The PRNG keys of seeds `seed, seed+1, ...` (`num_seeds` of them), for `jax.vmap(train)`."""
    return jnp.stack([jax.random.PRNGKey(config.seed + s) for s in range(config.num_seeds)])

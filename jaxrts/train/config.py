"""The training configuration: one frozen dataclass, the thesis's defaults, a typed command line.

`TrainConfig` holds every knob of a PPO run. Its defaults are the thesis's baseline — Table 9.1
(PPO hyperparameters, entropy 0.01→0.001 and learning rate 2.5e-4→0 linearly annealed, T=512,
2 epochs × 3 minibatches) and Table 10.1 (basesWorkers16x16A with its 4,000-cycle cap, 24 bot
envs, alternating seats), the opponent mix included: the default preset `"thesis"` is 9 CoacAI,
9 Mayari, 2 RandomBiasedAI, 2 WorkerRush and 2 LightRush envs (`jaxrts.agents.coac`, `.mayari`);
the `"stand-in"` preset, the default before those two were ported, replaces their 18 envs with
rush bots (see `OPPONENT_PRESETS`).

Every mechanism of the thesis's Table 9.2 is a field that is off by default, named as the thesis's
CLI flag (`--autoregressive`, `--hierarchical-mask`, `--pae-keep`, `--prioritized-sampling` (MCW),
`--triple-value-heads`, `--popart`, `--hl-gauss`, …), so `tyro.cli(TrainConfig)` gives the
thesis's command line (`parse_cli`).

`validate(config)` runs on the host before anything is traced or compiled and raises
`ConfigError` naming the conflicting fields: a minibatch count that does not divide the batch,
GridNet on a map that is not 16×16, an unknown or unported bot, an unknown map or architecture,
negative rates, flags that need other flags, … `save_config` / `load_config` write and read the
run's `config.json` (the round trip is exact; unknown or mistyped keys are refused).
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from pathlib import Path
from typing import Literal, Sequence

# ---------------------------------------------------------------------------------------------
# Names

# The seven architectures of thesis Table 8.1, by the names the CLI takes (`--architecture`).
ARCHITECTURES: tuple[str, ...] = (
    "gridnet",
    "impala",
    "unet",
    "impala_entity",
    "unet_entity",
    "unet_entity_cbam",
    "uecd",
)
# GridNet's encoder–decoder (three stride-2 convolutions, then transposed convolutions back) is
# the fixed 16×16 network of gym-microrts: other map sizes do not round-trip through it.
GRIDNET_MAP_SIZE = (16, 16)

# Every bot of gym-microrts 0.6.0's `microrts_ai` module plus the 0.6.0 jar bots the spec lists,
# by canonical (gym-microrts) name, with the thesis's spellings as aliases. A name outside this
# table is an unknown bot; a name inside it that `jaxrts.agents.registry` does not provide is a
# known but unported bot (a different error).
BOT_ALIASES: dict[str, tuple[str, ...]] = {
    "passiveAI": ("PassiveAI",),
    "randomAI": ("RandomBiasedSingleUnitAI",),  # gym-microrts' randomAI
    "RandomAI": (),  # the uniform RandomAI of the jar
    "randomBiasedAI": ("RandomBiasedAI",),
    "workerRushAI": ("WorkerRush", "WorkerRushAI"),
    "lightRushAI": ("LightRush", "LightRushAI"),
    "heavyRushAI": ("HeavyRush", "HeavyRushAI"),
    "rangedRushAI": ("RangedRush", "RangedRushAI"),
    "workerDefense": ("WorkerDefense",),
    "lightDefense": ("LightDefense",),
    "heavyDefense": ("HeavyDefense",),
    "rangedDefense": ("RangedDefense",),
    "workerRushPlusPlus": ("WorkerRushPlusPlus",),
    "POWorkerRush": (),
    "POLightRush": (),
    "POHeavyRush": (),
    "PORangedRush": (),
    "simpleEconomyRush": ("SimpleEconomyRush",),
    "economyRush": ("EconomyRush",),
    "coacAI": ("CoacAI",),
    "mayari": ("Mayari",),
    "naiveMCTSAI": ("NaiveMCTS", "NaiveMCTSAI"),
    "mixedBot": ("MixedBot",),
    "rojo": ("Rojo",),
    "izanagi": ("Izanagi",),
    "tiamat": ("Tiamat",),
    "droplet": ("Droplet",),
    "guidedRojoA3N": ("GuidedRojoA3N",),
}
_BOT_EXACT: dict[str, str] = {}
_BOT_FOLDED: dict[str, set[str]] = {}
for _canon, _aliases in BOT_ALIASES.items():
    for _name in (_canon, *_aliases):
        _BOT_EXACT[_name] = _canon
        _BOT_FOLDED.setdefault(_name.lower(), set()).add(_canon)


def canonical_bot(name: str) -> str | None:
    """The gym-microrts name of a bot given any of its spellings, else None. Exact spellings
    first; otherwise case-insensitively where that is unambiguous (gym's `randomAI` and the
    jar's `RandomAI` are different bots that differ only in case)."""
    if name in _BOT_EXACT:
        return _BOT_EXACT[name]
    found = _BOT_FOLDED.get(name.lower(), set())
    return next(iter(found)) if len(found) == 1 else None


# Named opponent mixes: `(bot, number of envs)` pairs, in the order the batch concatenates them.
# "thesis" is Table 10.1's mix. "stand-in" keeps its shape (18 envs of strong bots, 6 of simple
# ones, 24 in all) with ported bots: the 9 CoacAI envs become 5 WorkerRush + 4 RangedRush (CoacAI
# is a worker/ranged rush with an economy), the 9 Mayari envs 5 LightRush + 4 HeavyRush (Mayari
# wins with military units), and the simple tail is unchanged.
OPPONENT_PRESETS: dict[str, tuple[tuple[str, int], ...]] = {
    "thesis": (
        ("coacAI", 9),
        ("mayari", 9),
        ("randomBiasedAI", 2),
        ("workerRushAI", 2),
        ("lightRushAI", 2),
    ),
    "stand-in": (
        ("workerRushAI", 7),
        ("rangedRushAI", 4),
        ("lightRushAI", 7),
        ("heavyRushAI", 4),
        ("randomBiasedAI", 2),
    ),
}


class ConfigError(ValueError):
    """A configuration that cannot run; the message names the offending field(s) and value(s)."""


# ---------------------------------------------------------------------------------------------
# The configuration


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """A PPO run. Defaults: thesis Table 9.1 (PPO) and Table 10.1 (setup, the thesis opponent mix).

    Field names are the thesis's CLI flags with `-` → `_` (tyro turns them back into flags)."""

    # --- run identity -------------------------------------------------------------------------
    exp_name: str = "ppo"
    """Run name (the run directory's name)."""
    seed: int = 1
    """Base seed; seed s of a vmapped multi-seed run uses seed + s (thesis seed set 1, 2, 3)."""
    num_seeds: int = 1
    """Seeds trained in one compiled call (`jax.vmap` over seeds)."""
    total_timesteps: int = 300_000_000
    """Learner environment steps over the whole run (num_envs * num_steps per update)."""

    # --- environment (Table 10.1) ---------------------------------------------------------------
    map: str = "maps/16x16/basesWorkers16x16A.xml"
    """Map file (gym-style path, resolved against the repository's maps/)."""
    max_steps: int | None = None
    """Game cycle cap; None = the map's Table 6.1 cap (basesWorkers16x16A: 4,000)."""
    reward_weight: tuple[float, ...] | None = None
    """Weights of the 9 raw reward components; None = the env's defaults (Table 7.4)."""

    # --- opponents (Table 10.1; section 9.4) ----------------------------------------------------
    opponents: str = "thesis"
    """Bot groups: a preset name (`stand-in`, `thesis`) or `bot:count,bot:count,...`."""
    num_selfplay_envs: int = 0
    """Learner envs in self-play pairs (the learner plays both seats of one game; even)."""
    alternate_players: bool = True
    """The learner's seat alternates between P0 and P1 each episode in bot envs (Table 10.1)."""

    # --- network --------------------------------------------------------------------------------
    architecture: str = "gridnet"
    """One of the seven architectures of Table 8.1."""
    arch_channels: int | None = None
    """Base channel width where the architecture takes one; None = its default."""

    # --- PPO (Table 9.1) ------------------------------------------------------------------------
    num_steps: int = 512
    """Rollout length T per env per update."""
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_coef: float = 0.1
    """PPO clip range epsilon (policy ratio and value clip, Eq. 3.16 and 3.19)."""
    clip_vloss: bool = True
    """Clipped value loss (Eq. 3.19); False = plain squared error."""
    vf_coef: float = 0.5
    ent_coef: float = 0.01
    """Entropy coefficient at the first update."""
    ent_coef_end: float = 0.001
    """Entropy coefficient reached by linear annealing at the end of training."""
    learning_rate: float = 2.5e-4
    learning_rate_end: float = 0.0
    anneal_lr: bool = True
    """Anneal the learning rate linearly from learning_rate to learning_rate_end."""
    adam_eps: float = 1e-5
    max_grad_norm: float = 0.5
    norm_adv: bool = True
    """Per-minibatch advantage normalisation."""
    update_epochs: int = 2
    num_minibatches: int = 3
    bootstrap_truncated: bool = False
    """Bootstrap timed-out episodes from info's final observation (thesis: a timeout is terminal)."""

    # --- Table 9.2: action sampling -------------------------------------------------------------
    autoregressive: bool = False
    ar_embed_dim: int = 8
    hierarchical_mask: bool = False

    # --- Table 9.2: reward and value signal -----------------------------------------------------
    reward_schedule: Literal["none", "linear"] = "none"
    """Dense-to-sparse reward weights between reward_schedule_start and _end (fractions of training)."""
    reward_schedule_start: float = 0.3
    reward_schedule_end: float = 0.7
    phase_steps: tuple[int, ...] | None = None
    """Multi-phase schedule boundaries s1 e1 s2 e2 ... in environment steps (Figure 9.3)."""
    phase_lr: tuple[float, ...] | None = None
    phase_ent_coef: tuple[float, ...] | None = None
    phase_shaped_weight: tuple[float, ...] | None = None
    """Shaped-reward weight per phase endpoint (Table 10.6): the reward weights are
    `w * dense + (1 - w) * [10, 0, ..., 0]`; replaces `reward_schedule`."""
    phase_advantage_weights: tuple[float, ...] | None = None
    """Blend weights (shaped, sparse, cost) per phase endpoint, three per endpoint, flattened;
    replaces `advantage_weights` (needs triple_value_heads)."""
    phase_vf_coef: tuple[float, ...] | None = None
    """Value-loss coefficients (shaped, sparse, cost) per phase endpoint, three per endpoint,
    flattened; replaces `vf_coef` / `vf_coef_sparse` / `vf_coef_cost` (needs triple_value_heads)."""
    reward_unit_build_time: bool = False
    triple_value_heads: bool = False
    advantage_weights: tuple[float, ...] | None = None
    """Blend weights of the shaped/sparse/cost advantages (Eq. 9.3); None = (0.5, 0.3, 0.2)."""
    gamma_sparse: float = 0.999
    gae_lambda_sparse: float = 0.99
    vf_coef_sparse: float = 0.1
    gamma_cost: float = 0.999
    gae_lambda_cost: float = 0.99
    vf_coef_cost: float = 0.2
    popart: bool = False
    popart_alpha: float = 3e-4
    hl_gauss: bool = False
    hl_gauss_bins: int = 255
    pae_keep: float = 0.0
    """PAE kappa: keep the advantages of the first floor(kappa*T) steps of segments without a
    terminal step (0 = off; the thesis ablation uses 0.95)."""

    # --- Table 9.2: opponent curriculum and self-play -------------------------------------------
    adaptive_opponents: bool = False
    adaptive_threshold: float = 0.7
    adaptive_window: int = 50
    selfplay_pool_size: int = 0
    """Historical self-play: checkpoints kept in the pool (0 = self-play against the latest model)."""
    pfsp: bool = False
    pfsp_mode: Literal["uniform", "hard", "var"] = "hard"
    pfsp_p: float = 1.0
    selfplay_swap_interval: int = 50
    prioritized_sampling: bool = False
    """MCW (Eq. 9.8): weight each transition's policy-gradient term by 1 - |WR_k - 0.5|."""
    priority_window: int = 100

    # --- Table 9.2: auxiliary representation ----------------------------------------------------
    aux_spatial: bool = False
    aux_spatial_coef: float = 0.1
    aux_unit_count: bool = False
    aux_unit_count_coef: float = 0.1
    aux_contrastive: bool = False
    aux_contrastive_coef: float = 0.05
    aux_opponent_modeling: bool = False
    aux_opponent_modeling_coef: float = 0.05

    # --- Table 9.2: generalisation and architecture ---------------------------------------------
    augment_symmetry: bool = False
    multi_map: bool = False
    map_pool: tuple[str, ...] = ()
    map_switch_freq: int = 50
    plr: bool = False
    gelu: bool = False
    spp_critic: bool = False

    # --- Table 9.2: observation and environment (chapter 7) -------------------------------------
    extended_obs: bool = False
    filtered_masks: bool = False
    reserved_obs: bool = False
    frame_stack: int = 0

    # --- host loop: chunks, logging, evaluation, checkpoints ------------------------------------
    updates_per_chunk: int = 10
    """PPO updates compiled into one call between host-side logging/evaluation/checkpointing."""
    eval_interval: int = 0
    """Evaluate every this many updates (0 = only at the end)."""
    eval_games: int = 10
    """In-training evaluation games per opponent (half per seat)."""
    final_eval_games: int = 1000
    """End-of-training evaluation games per opponent (half per seat)."""
    eval_bots: tuple[str, ...] | None = None
    """Evaluation opponents; None = the training mix's bots."""
    eval_deterministic: bool = False
    """Evaluate with the argmax action instead of sampling (thesis: stochastic)."""
    run_dir: str = "runs"
    """Parent directory of run directories."""
    resume: bool = False
    """Continue the run in run_dir/exp_name from its latest checkpoint."""
    init_from: str | None = None
    """Fine-tune: start from the network of this run directory (its newest checkpoint) or
    checkpoint directory (`RUN_DIR/checkpoints/update_N`); the optimiser, envs and schedules
    start afresh (update 0)."""
    init_from_popart: bool = True
    """With `init_from` and PopArt in both runs: keep the source's PopArt statistics (else they
    are folded into the value layers and restart at mu 0, sigma 1; either way the denormalised
    values are the source's)."""
    replay_gif: str | None = None
    """After training, render one evaluation game (learner on P0 vs the first eval bot) to this GIF."""
    on_nonfinite: Literal["stop", "skip", "off"] = "stop"
    """Divergence guard (jaxrts.train.guard): an update with a non-finite loss, gradient or
    parameter ends the run at the last finite state (`stop`), is dropped and counted (`skip`),
    or is not checked (`off`)."""
    xla_fast_compile: bool = False
    """Compile the run's programs with `jaxrts.compile_options.FAST_COMPILE` (about 3x faster
    compiles on CPU, slower steps): for smoke runs and tests, not for real training."""

    # ------------------------------------------------------------------------------------------
    # Derived quantities (not fields: they follow from the fields above).

    @property
    def num_bot_envs(self) -> int:
        return sum(n for _, n in opponent_mix(self.opponents))

    @property
    def num_envs(self) -> int:
        """Learner environments per update: bot envs plus self-play learner seats."""
        return self.num_bot_envs + self.num_selfplay_envs

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    @property
    def num_updates(self) -> int:
        return self.total_timesteps // self.batch_size

    @property
    def pae_cutoff(self) -> int:
        """The number of leading rollout steps PAE keeps in incomplete segments."""
        return int(math.floor(self.pae_keep * self.num_steps))

    def replace(self, **changes) -> "TrainConfig":
        return dataclasses.replace(self, **changes)


def thesis_config(**changes) -> TrainConfig:
    """Table 9.1 + Table 10.1 exactly, the thesis opponent mix included (the default config)."""
    return TrainConfig(opponents="thesis", **changes)


# ---------------------------------------------------------------------------------------------
# Opponent groups


@dataclasses.dataclass(frozen=True)
class OpponentGroup:
    """A slice of the env batch with one kind of opponent.

    kind "bot": `num_envs` games against `bot`, the learner on seat `seat` (0, 1, or "alternate":
    P0 in even episodes of each env, P1 in odd ones). kind "selfplay": `num_envs // 2` games in
    which the learner plays both seats (each game contributes two learner envs)."""

    kind: Literal["bot", "selfplay"]
    name: str
    num_envs: int
    seat: Literal[0, 1, "alternate"] | None = None


def opponent_mix(spec: str) -> tuple[tuple[str, int], ...]:
    """Parse `opponents`: a preset name or `bot:count,...` → `((canonical bot, count), ...)`.

    Raises ConfigError on a malformed entry, an unknown bot or a non-positive count; merges
    nothing (two entries of one bot stay two groups, in order)."""
    spec = spec.strip()
    if spec in OPPONENT_PRESETS:
        return OPPONENT_PRESETS[spec]
    if spec == "":
        return ()
    mix = []
    for entry in spec.split(","):
        entry = entry.strip()
        name, sep, count = entry.partition(":")
        if not sep or not name.strip():
            raise ConfigError(
                f"opponents={spec!r}: entry {entry!r} is not 'bot:count' and {spec!r} is not a "
                f"preset ({', '.join(OPPONENT_PRESETS)})"
            )
        canon = canonical_bot(name.strip())
        if canon is None:
            raise ConfigError(
                f"opponents={spec!r}: unknown bot {name.strip()!r} (known: {', '.join(BOT_ALIASES)})"
            )
        try:
            n = int(count)
        except ValueError:
            raise ConfigError(f"opponents={spec!r}: count {count!r} of {name!r} is not an integer") from None
        if n <= 0:
            raise ConfigError(f"opponents={spec!r}: count of {name!r} must be positive, got {n}")
        mix.append((canon, n))
    return tuple(mix)


def opponent_groups(config: TrainConfig) -> tuple[OpponentGroup, ...]:
    """The env batch as groups, in batch order: the bot groups of `opponents`, then self-play."""
    seat = "alternate" if config.alternate_players else 0
    groups = [OpponentGroup("bot", name, n, seat) for name, n in opponent_mix(config.opponents)]
    if config.num_selfplay_envs:
        groups.append(OpponentGroup("selfplay", "selfplay", config.num_selfplay_envs, None))
    return tuple(groups)


def ported_bots() -> frozenset[str] | None:
    """The canonical names `jaxrts.agents.registry` provides, or None if the registry is absent.

    The registry is read lazily so that the config layer imports without the bots."""
    try:
        from jaxrts.agents import registry  # noqa: PLC0415
    except ImportError:
        return None
    for attr in ("BOTS", "REGISTRY", "POLICIES"):
        table = getattr(registry, attr, None)
        if isinstance(table, dict):
            return frozenset(c for c in (canonical_bot(k) for k in table) if c is not None)
    names = getattr(registry, "bot_names", None) or getattr(registry, "available_bots", None)
    if callable(names):
        return frozenset(c for c in (canonical_bot(k) for k in names()) if c is not None)
    return None


# ---------------------------------------------------------------------------------------------
# Validation


def _check_bots(field: str, names: Sequence[str], ported: frozenset[str] | None) -> None:
    unknown = [n for n in names if canonical_bot(n) is None]
    if unknown:
        raise ConfigError(f"{field}: unknown bot(s) {', '.join(unknown)} (known: {', '.join(BOT_ALIASES)})")
    canon = [canonical_bot(n) for n in names]
    if ported is None:
        raise ConfigError(
            f"{field}: bots {', '.join(dict.fromkeys(canon))} need jaxrts.agents.registry, which is "
            "not available"
        )
    missing = [c for c in dict.fromkeys(canon) if c not in ported]
    if missing:
        pretty = ", ".join(f"{c} ({'/'.join(BOT_ALIASES[c]) or c})" for c in missing)
        raise ConfigError(
            f"{field}: bot(s) {pretty} are not ported to JAX yet (ported: "
            f"{', '.join(sorted(ported)) or 'none'}); use the 'stand-in' preset or ported bots"
        )


def map_spec(path: str):
    """The parsed map file (`maps.MapSpec`, on the host); ConfigError if it cannot be loaded."""
    from jaxrts.env.maps import MapError, parse_map, resolve_map_path  # noqa: PLC0415

    try:
        return parse_map(resolve_map_path(path))
    except MapError as err:
        raise ConfigError(f"map={path!r}: {err}") from None


def map_digests(config: TrainConfig) -> list[dict]:
    """`[{"map", "path", "sha256"}]` of the run's map files (the map, or the multi-map pool): the
    file each name resolved to and its SHA-256, recorded in config.json and every checkpoint so
    that a run is never resumed or loaded against another file of the same name."""
    from jaxrts.env.maps import map_digest  # noqa: PLC0415

    out = []
    for name in (list(config.map_pool) if config.multi_map else [config.map]):
        path, sha = map_digest(name)
        out.append({"map": name, "path": str(path), "sha256": sha})
    return out


def map_size(path: str) -> tuple[int, int]:
    """(height, width) of a map file, parsed on the host; ConfigError if it cannot be loaded."""
    spec = map_spec(path)
    return spec.height, spec.width


def validate(config: TrainConfig, ported: frozenset[str] | None | Literal["registry"] = "registry") -> TrainConfig:
    """Check `config` for contradictions before anything is compiled; return it unchanged.

    `ported` is the set of canonical bot names that exist as JAX policies; by default it is read
    from `jaxrts.agents.registry` (tests pass their own set)."""
    c = config
    if ported == "registry":
        ported = ported_bots()

    def need(cond: bool, msg: str) -> None:
        if not cond:
            raise ConfigError(msg)

    # Counts and sizes.
    for name in ("num_steps", "update_epochs", "num_minibatches", "num_seeds", "updates_per_chunk",
                 "total_timesteps"):
        need(getattr(c, name) >= 1, f"{name} must be >= 1, got {getattr(c, name)}")
    for name in ("num_selfplay_envs", "frame_stack", "eval_interval", "selfplay_pool_size"):
        need(getattr(c, name) >= 0, f"{name} must be >= 0, got {getattr(c, name)}")
    need(c.num_selfplay_envs % 2 == 0,
         f"num_selfplay_envs={c.num_selfplay_envs} must be even (the learner plays both seats of each game)")
    mix = opponent_mix(c.opponents)
    need(c.num_envs >= 1, f"opponents={c.opponents!r} and num_selfplay_envs={c.num_selfplay_envs} give no envs")
    need(c.batch_size % c.num_minibatches == 0,
         f"num_minibatches={c.num_minibatches} does not divide the batch num_envs*num_steps = "
         f"{c.num_envs}*{c.num_steps} = {c.batch_size}")
    need(c.minibatch_size >= 2,
         f"num_minibatches={c.num_minibatches} leaves minibatches of {c.minibatch_size} transition(s) "
         f"(batch {c.batch_size}); advantage normalisation needs at least 2")
    need(c.total_timesteps >= c.batch_size,
         f"total_timesteps={c.total_timesteps} is less than one update's batch num_envs*num_steps = {c.batch_size}")
    if c.max_steps is not None:
        need(c.max_steps >= 1, f"max_steps must be >= 1 or None, got {c.max_steps}")
    need(c.eval_games % 2 == 0 and c.eval_games >= 0,
         f"eval_games={c.eval_games} must be even and >= 0 (half the games on each seat)")
    need(c.final_eval_games % 2 == 0 and c.final_eval_games >= 0,
         f"final_eval_games={c.final_eval_games} must be even and >= 0 (half the games on each seat)")

    # Rates and coefficients.
    for name in ("learning_rate", "learning_rate_end", "ent_coef", "ent_coef_end", "vf_coef",
                 "vf_coef_sparse", "vf_coef_cost", "aux_spatial_coef", "aux_unit_count_coef",
                 "aux_contrastive_coef", "aux_opponent_modeling_coef", "adam_eps", "pfsp_p"):
        v = getattr(c, name)
        need(math.isfinite(v) and v >= 0, f"{name} must be a finite number >= 0, got {v}")
    need(c.max_grad_norm > 0 and math.isfinite(c.max_grad_norm),
         f"max_grad_norm must be > 0, got {c.max_grad_norm}")
    for name in ("gamma", "gae_lambda", "gamma_sparse", "gae_lambda_sparse", "gamma_cost", "gae_lambda_cost"):
        v = getattr(c, name)
        need(0.0 <= v <= 1.0, f"{name} must be in [0, 1], got {v}")
    need(0.0 < c.clip_coef < 1.0, f"clip_coef must be in (0, 1), got {c.clip_coef}")
    need(0.0 <= c.pae_keep < 1.0, f"pae_keep must be in [0, 1) (0 = off), got {c.pae_keep}")
    if c.pae_keep > 0:
        need(c.pae_cutoff >= 1,
             f"pae_keep={c.pae_keep} with num_steps={c.num_steps} keeps no step (floor(kappa*T) = 0)")
    need(0.0 <= c.popart_alpha <= 1.0, f"popart_alpha must be in [0, 1], got {c.popart_alpha}")
    need(0.0 < c.adaptive_threshold <= 1.0, f"adaptive_threshold must be in (0, 1], got {c.adaptive_threshold}")
    for name in ("adaptive_window", "priority_window", "hl_gauss_bins", "ar_embed_dim",
                 "map_switch_freq", "selfplay_swap_interval"):
        need(getattr(c, name) >= 1, f"{name} must be >= 1, got {getattr(c, name)}")
    need(0.0 <= c.reward_schedule_start < c.reward_schedule_end <= 1.0,
         f"reward_schedule_start={c.reward_schedule_start} and reward_schedule_end={c.reward_schedule_end} "
         "must satisfy 0 <= start < end <= 1")
    if c.reward_weight is not None:
        need(len(c.reward_weight) == 9, f"reward_weight needs 9 weights (Table 7.4), got {len(c.reward_weight)}")
        need(all(math.isfinite(w) for w in c.reward_weight), f"reward_weight has a non-finite weight: {c.reward_weight}")

    # Flags that need or exclude other flags.
    need(not (c.popart and c.hl_gauss), "popart and hl_gauss are mutually exclusive (both rescale the value target)")
    need(not c.reserved_obs or c.filtered_masks, "reserved_obs requires filtered_masks (the reserved cells come from the filter)")
    need(not c.plr or c.multi_map, "plr requires multi_map (it samples maps)")
    need(not c.multi_map or len(c.map_pool) >= 2, f"multi_map needs a map_pool of at least 2 maps, got {len(c.map_pool)}")
    need(not c.map_pool or c.multi_map, "map_pool is set but multi_map is off")
    need(not c.pfsp or (c.num_selfplay_envs > 0 and c.selfplay_pool_size > 0),
         f"pfsp needs historical self-play: num_selfplay_envs={c.num_selfplay_envs} and "
         f"selfplay_pool_size={c.selfplay_pool_size} must both be > 0")
    need(c.selfplay_pool_size == 0 or c.num_selfplay_envs > 0,
         f"selfplay_pool_size={c.selfplay_pool_size} needs num_selfplay_envs > 0")
    need(not c.triple_value_heads or c.norm_adv,
         "triple_value_heads z-scores each head's advantage per minibatch (Eq. 9.3): norm_adv=False "
         "cannot apply to it")
    if c.advantage_weights is not None:
        need(c.triple_value_heads, "advantage_weights requires triple_value_heads")
        need(len(c.advantage_weights) == 3,
             f"advantage_weights needs 3 weights (shaped, sparse, cost), got {len(c.advantage_weights)}")
        need(abs(sum(c.advantage_weights) - 1.0) <= 1e-4,
             f"advantage_weights must sum to 1 (Eq. 9.3), got {sum(c.advantage_weights):.6f}")
    _validate_phases(c, need)
    if c.init_from is not None:
        need(c.init_from.strip() != "", "init_from must name a run or checkpoint directory, got ''")

    # Names: architecture, map, bots.
    need(c.architecture in ARCHITECTURES,
         f"architecture={c.architecture!r} is unknown (known: {', '.join(ARCHITECTURES)})")
    if c.arch_channels is not None:
        need(c.arch_channels >= 1, f"arch_channels must be >= 1, got {c.arch_channels}")
    maps = c.map_pool if c.multi_map else (c.map,)
    for path in maps:
        spec = map_spec(path)
        h, w = spec.height, spec.width
        empty = [p for p in (0, 1) if not any(u.owner == p for u in spec.units)]
        need(not empty, f"map={path!r}: player(s) {', '.join(map(str, empty))} own no unit, so every game "
             "would end at its first cycle (MicroRTS ends a game when a player has no units)")
        if c.architecture == "gridnet" and (h, w) != GRIDNET_MAP_SIZE:
            raise ConfigError(
                f"architecture='gridnet' needs a 16x16 map, but map={path!r} is {h}x{w} "
                "(GridNet's strided encoder-decoder is fixed to 16x16; pick another architecture)"
            )
    _check_bots("opponents", [n for n, _ in mix], ported)
    if c.eval_bots is not None:
        _check_bots("eval_bots", list(c.eval_bots), ported)
    return config


# The per-phase schedules, with how many values each phase endpoint takes and the fields whose
# value (or linear annealing) the phase values replace: setting both is refused, naming both.
PHASE_FIELDS: dict[str, tuple[int, tuple[str, ...]]] = {
    "phase_lr": (1, ("learning_rate", "learning_rate_end")),
    "phase_ent_coef": (1, ("ent_coef", "ent_coef_end")),
    "phase_shaped_weight": (1, ("reward_schedule", "reward_schedule_start", "reward_schedule_end")),
    "phase_advantage_weights": (3, ("advantage_weights",)),
    "phase_vf_coef": (3, ("vf_coef", "vf_coef_sparse", "vf_coef_cost")),
}


def _validate_phases(c: TrainConfig, need) -> None:
    """Figure 9.3's multi-phase schedule: `phase_steps` s1 e1 s2 e2 ... and, per scheduled
    quantity, one value (or three) per phase endpoint. A phase value replaces the field that
    otherwise sets the quantity (a constant, or the linear annealing of Table 9.1 / the
    dense-to-sparse schedule), so a config that also moves that field from its default is
    refused naming both fields: only one of them could take effect."""
    given = [name for name in PHASE_FIELDS if getattr(c, name) is not None]
    if c.phase_steps is None:
        need(not given, f"{' / '.join(given)} need phase_steps (the phase boundaries)")
        return
    ps = c.phase_steps
    need(len(ps) >= 2 and len(ps) % 2 == 0,
         f"phase_steps needs pairs 's1 e1 s2 e2 ...', got {len(ps)} value(s)")
    need(all(a < b for a, b in zip(ps, ps[1:])), f"phase_steps must be strictly increasing, got {ps}")
    need(ps[0] >= 0, f"phase_steps must be >= 0, got {ps}")
    need(bool(given), f"phase_steps is set but none of {', '.join(PHASE_FIELDS)}")
    n_phases = len(ps) // 2 + 1
    defaults = {f.name: f.default for f in dataclasses.fields(TrainConfig)}
    for name in given:
        per, replaced = PHASE_FIELDS[name]
        v = getattr(c, name)
        need(len(v) == per * n_phases,
             f"{name} needs {per * n_phases} values ({per} per endpoint of the {n_phases} phases of "
             f"phase_steps={ps}), got {len(v)}")
        need(all(math.isfinite(x) and x >= 0 for x in v), f"{name} must be finite and >= 0, got {v}")
        for field in replaced:
            need(getattr(c, field) == defaults[field],
                 f"{name} and {field}={getattr(c, field)!r} both set the same quantity (the phase values "
                 f"replace {field}); drop one of them")
    if c.phase_shaped_weight is not None:
        need(all(x <= 1.0 for x in c.phase_shaped_weight),
             f"phase_shaped_weight must be in [0, 1] (1 = the dense weights), got {c.phase_shaped_weight}")
    for name in ("phase_advantage_weights", "phase_vf_coef"):
        need(getattr(c, name) is None or c.triple_value_heads,
             f"{name} requires triple_value_heads (three values per endpoint: shaped, sparse, cost)")
    if c.phase_advantage_weights is not None:
        w = c.phase_advantage_weights
        sums = [sum(w[i:i + 3]) for i in range(0, len(w), 3)]
        need(all(abs(x - 1.0) <= 1e-4 for x in sums),
             f"phase_advantage_weights: each endpoint's three weights must sum to 1 (Eq. 9.3), got sums {sums}")


def eval_bots(config: TrainConfig) -> tuple[str, ...]:
    """The evaluation opponents (canonical names): `eval_bots`, else the training mix's bots."""
    if config.eval_bots is not None:
        return tuple(dict.fromkeys(canonical_bot(n) for n in config.eval_bots))
    return tuple(dict.fromkeys(n for n, _ in opponent_mix(config.opponents)))


# ---------------------------------------------------------------------------------------------
# config.json and the command line


def to_dict(config: TrainConfig) -> dict:
    """The fields as JSON-ready values (tuples become lists)."""
    return {f.name: (list(v) if isinstance(v := getattr(config, f.name), tuple) else v)
            for f in dataclasses.fields(config)}


def _coerce(name: str, hint, value):
    """`value` read from JSON as the field's declared type; ConfigError if it does not fit."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(name, arg, value)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(errors[0] if errors else f"config field {name}: {value!r} does not fit {hint}")
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"config field {name}: {value!r} is not one of {args}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"config field {name}: expected a list, got {value!r}")
        return tuple(_coerce(f"{name}[{i}]", args[0], v) for i, v in enumerate(value))
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"config field {name}: expected true/false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config field {name}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config field {name}: expected a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"config field {name}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"config field {name}: unsupported type {hint}")


def from_dict(data: dict) -> TrainConfig:
    """Inverse of `to_dict`. Unknown keys and mistyped values are refused; missing keys take the
    defaults (so configs written by older versions still load)."""
    hints = typing.get_type_hints(TrainConfig)
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"config has unknown field(s): {', '.join(unknown)}")
    return TrainConfig(**{k: _coerce(k, hints[k], v) for k, v in data.items()})


CONFIG_FILE = "config.json"


def save_config(config: TrainConfig, run_dir: str | Path) -> Path:
    """Write `run_dir/config.json` (the fields plus derived sizes, for reading by eye)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / CONFIG_FILE
    doc = {"config": to_dict(config),
           "derived": {"num_envs": config.num_envs, "batch_size": config.batch_size,
                       "minibatch_size": config.minibatch_size, "num_updates": config.num_updates,
                       "maps": map_digests(config)}}
    path.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    return path


def load_config(path: str | Path) -> TrainConfig:
    """Read a `config.json` written by `save_config` (or a run directory holding one)."""
    path = Path(path)
    if path.is_dir():
        path = path / CONFIG_FILE
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except json.JSONDecodeError as err:
        raise ConfigError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("config"), dict):
        raise ConfigError(f"{path}: expected an object with a 'config' object")
    try:
        return from_dict(doc["config"])
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None


def parse_cli(args: Sequence[str] | None = None, default: TrainConfig | None = None,
              ported: frozenset[str] | None | Literal["registry"] = "registry") -> TrainConfig:
    """`TrainConfig` from a command line (`--learning-rate 1e-4 --pae-keep 0.95 ...`), validated."""
    import tyro  # noqa: PLC0415

    config = tyro.cli(TrainConfig, args=args, default=default)
    return validate(config, ported=ported)

"""A `gymnasium.vector.VectorEnv` with gym-microrts' interface, over the JAX environments.

A MicroRTS-Py / CleanRL training script (written for gym-microrts 0.6.0 and stable-baselines3's
`VecEnvWrapper`s) runs on jaxrts by changing its import:

    # from gym_microrts.envs.vec_env import MicroRTSGridModeVecEnv
    # from gym_microrts import microrts_ai
    from jaxrts.env.gym_bridge import LegacyMicroRTSGridModeVecEnv as MicroRTSGridModeVecEnv
    from jaxrts.env.gym_bridge import microrts_ai

(its `gym.spaces` become `gymnasium.spaces`, and an `ai2s` bot that jaxrts has not ported, such
as `naiveMCTSAI`, is refused at construction, named). The constructor takes gym-microrts 0.6.0's
arguments; the action layout (`(num_envs, H*W*7)` or `(num_envs, H*W, 7)`, GridNet rows),
`get_action_mask()` (`(num_envs, H*W, 78)`, and it sets `source_unit_mask`), the 27 observation
planes and `info["raw_rewards"]` are gym's. Self-play envs come in pairs (env `2i` is player 0 of
a game, `2i+1` player 1 of the same game), followed by one env per entry of `ai2s`, where the
learner plays player 0 against that bot, as in gym.

Two APIs: gymnasium's `VectorEnv` (`MicroRTSGridModeVecEnv`; `reset() -> (obs, infos)`,
`step() -> (obs, rewards, terminations, truncations, infos)`, same-step autoreset with
`infos["final_obs"]`, batched `observation_space` / `action_space`) and gym-microrts' own
(`LegacyMicroRTSGridModeVecEnv`, or `legacy_api=True`): `reset() -> obs`, `step()` and
`step_async()` + `step_wait()` `-> (obs, reward, done, infos)` with a list of per-env dicts,
per-env `observation_space` / `action_space`, `rfs` (the reward functions' names, which
MicroRTS-Py's `MicroRTSStatsRecorder` reads) and the `getattr_depth_check` that
stable-baselines3's `VecEnvWrapper` calls on the env it wraps. Differences from gym-microrts 0.6.0
(see docs/FIDELITY.md): player 1's observation is from its own point of view (0.6.0 does not flip
the owner planes), and `raw_rewards` follow jaxrts' reward functions, which equal Java's on the
five shaping components.
"""

from __future__ import annotations

import types
from typing import Any, Sequence

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.vector import AutoresetMode

from jaxrts.env import env as env_lib
from jaxrts.env import masks as masks_lib
from jaxrts.env import observation as obs_lib
from jaxrts.env import rewards as rewards_lib
from jaxrts.env.batching import vmap_games
from jaxrts.env.maps import load_map, stack_params
from jaxrts.env.render import render_rgb
from jaxrts.env.rules import ROW_HIGH, check_rows
from jaxrts.env.state import ROW_LEN

# gym-microrts 0.6.0's six reward functions, as sums of jaxrts' nine components.
GYM_REWARD_NAMES = ("WinLoss", "ResourceGather", "ProduceWorker", "ProduceBuilding", "Attack",
                    "ProduceCombatUnit")
_GYM_FROM_COMPONENTS = {
    "WinLoss": ("win_draw_loss",),
    "ResourceGather": ("resource_gather",),
    "ProduceWorker": ("produce_worker",),
    "ProduceBuilding": ("produce_base", "produce_barracks"),
    "Attack": ("attack",),
    "ProduceCombatUnit": ("produce_light", "produce_heavy", "produce_ranged"),
}


def gym_reward_matrix() -> np.ndarray:
    """`(9, 6)` 0/1 matrix: `raw9 @ M` is gym-microrts' six-component raw reward."""
    names = list(rewards_lib.COMPONENT_NAMES)
    m = np.zeros((len(names), len(GYM_REWARD_NAMES)), np.float32)
    for j, gym_name in enumerate(GYM_REWARD_NAMES):
        for comp in _GYM_FROM_COMPONENTS[gym_name]:
            m[names.index(comp), j] = 1.0
    return m


class _BotNames(types.SimpleNamespace):
    """gym's `microrts_ai` module: `microrts_ai.workerRushAI` etc. Here each attribute is the
    bot's registry name, resolved when the env is built (so an unported bot fails there, named)."""

    def __getattr__(self, name: str) -> str:
        if name.startswith("__"):
            raise AttributeError(name)
        return name


microrts_ai = _BotNames()


def _resolve_bot(entry) -> tuple[Any, Any, str]:
    """`(policy, init_state_fn, name)` for an `ai2s` entry: a registry name or a
    `(policy, init_state_fn)` pair."""
    if isinstance(entry, str):
        from jaxrts.agents import registry

        try:
            bot = registry.get_bot(entry)
        except ValueError as e:
            raise ValueError(f"ai2s: {e}") from None
        return bot.policy, bot.init_bot_state, entry
    if isinstance(entry, tuple) and len(entry) == 2 and callable(entry[0]):
        return entry[0], entry[1], getattr(entry[0], "__name__", "policy")
    raise ValueError(f"ai2s: each entry must be a bot name (see jaxrts.agents.registry) or a "
                     f"(policy, init_state) pair, got {entry!r}")


def _same_bot(a, b) -> bool:
    return a == b if isinstance(a, str) and isinstance(b, str) else a is b


def _bot_opponent(policy):
    """A bot policy `(key, params, state, bot_state, player)` as a `SingleAgentEnv` opponent."""
    return lambda key, params, state, bot_state, player: policy(key, params, state, bot_state,
                                                                player)


class MicroRTSGridModeVecEnv(gymnasium.vector.VectorEnv):
    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_selfplay_envs: int = 0, num_bot_envs: int = 0, partial_obs: bool = False,
                 max_steps: int = 2000, render_theme: int = 2, frame_skip: int = 0,
                 ai2s: Sequence[Any] = (), map_paths: Sequence[str] = ("maps/10x10/basesTwoWorkers10x10.xml",),
                 reward_weight=np.array([0.0, 1.0, 0.0, 0.0, 0.0, 5.0]), *, legacy_api: bool = False,
                 seed: int = 0, config: env_lib.EnvConfig | None = None):
        if partial_obs:
            raise ValueError("partial_obs=True: jaxrts has no partial observability "
                             "(the thesis's runs are fully observable)")
        if frame_skip:
            raise ValueError(f"frame_skip={frame_skip}: not supported (use 0)")
        if num_selfplay_envs % 2:
            raise ValueError(f"num_selfplay_envs={num_selfplay_envs} must be even "
                             f"(self-play envs come in pairs: one game, two seats)")
        if num_bot_envs != len(ai2s):
            raise ValueError(f"num_bot_envs={num_bot_envs} but {len(ai2s)} ai2s given: "
                             f"for each bot environment, a microrts ai should be provided")
        self.num_selfplay_envs = int(num_selfplay_envs)
        self.num_bot_envs = int(num_bot_envs)
        self.num_envs = self.num_selfplay_envs + self.num_bot_envs
        if self.num_envs == 0:
            raise ValueError("num_selfplay_envs + num_bot_envs must be at least 1")
        map_paths = list(map_paths)
        if len(map_paths) == 1:
            map_paths = map_paths * self.num_envs
        if len(map_paths) != self.num_envs:
            raise ValueError(f"map_paths: {len(map_paths)} maps for {self.num_envs} envs "
                             f"(give one, or one per env)")
        for i in range(0, self.num_selfplay_envs, 2):
            if map_paths[i] != map_paths[i + 1]:
                raise ValueError(f"map_paths[{i}] and map_paths[{i + 1}] are the two seats of "
                                 f"one self-play game and must be the same map")
        self.map_paths = map_paths
        self.max_steps = int(max_steps)
        self.render_theme = render_theme
        self.legacy_api = legacy_api
        self.config = config or env_lib.EnvConfig(terrain_planes=False)
        weight = np.asarray(reward_weight, np.float32)
        n9 = len(rewards_lib.COMPONENT_NAMES)
        if weight.shape == (len(GYM_REWARD_NAMES),):
            self._raw_matrix = gym_reward_matrix()
        elif weight.shape == (n9,):
            self._raw_matrix = np.eye(n9, dtype=np.float32)
        else:
            raise ValueError(f"reward_weight must have {len(GYM_REWARD_NAMES)} (gym-microrts) or "
                             f"{n9} (jaxrts) entries, got shape {weight.shape}")
        self.reward_weight = weight
        # The reward functions' names, one per raw reward (gym-microrts holds the Java objects,
        # whose names MicroRTS-Py's stats recorder reads with `str(rf)`).
        self.rfs = (tuple(n + "RewardFunction" for n in GYM_REWARD_NAMES)
                    if weight.shape == (len(GYM_REWARD_NAMES),) else rewards_lib.COMPONENT_NAMES)

        loaded = {p: load_map(p, max_cycles=self.max_steps) for p in dict.fromkeys(map_paths)}
        sizes = {(int(p.height), int(p.width), p.padded_height, p.padded_width, p.num_slots)
                 for p in loaded.values()}
        if len(sizes) != 1:
            raise ValueError(f"map_paths: all maps must have one size, got "
                             f"{sorted(sizes)} (as in gym-microrts, whose spaces are those of map 0)")
        first = loaded[map_paths[0]]
        self.height, self.width = int(first.height), int(first.width)
        self._first_params = first
        self._cells = self.height * self.width

        def env_params(paths):
            return env_lib.make_params(stack_params([loaded[p] for p in paths]), self.config)

        # Self-play games (one per pair) and the bot envs grouped by consecutive identical bots.
        self._selfplay = env_lib.SelfPlayEnv(self.config)
        self._selfplay_params = (env_params(map_paths[0:self.num_selfplay_envs:2])
                                 if self.num_selfplay_envs else None)
        self._groups = []
        start = self.num_selfplay_envs
        entries = list(ai2s)
        i = 0
        while i < len(entries):
            j = i
            while j + 1 < len(entries) and _same_bot(entries[j + 1], entries[i]):
                j += 1
            policy, init_state, name = _resolve_bot(entries[i])
            env = env_lib.SingleAgentEnv(self.config, opponent=_bot_opponent(policy), seat="p0",
                                         opponent_init=init_state)
            paths = map_paths[start + i:start + j + 1]
            self._groups.append((name, env, env_params(paths)))
            i = j + 1

        self._key = jax.random.PRNGKey(seed)
        self._state = None
        self._obs = None
        self._build_spaces()
        self._reset_fn = jax.jit(self._reset_all)
        self._step_fn = jax.jit(self._step_all)
        self.source_unit_mask = None
        self._masks = None
        self._pending = None  # actions given to step_async, stepped by step_wait

    # -- spaces --------------------------------------------------------------------------------
    def _build_spaces(self):
        c = obs_lib.num_channels(self.config.encoding, self.config.terrain_planes,
                                 self.config.reserved_channel)
        self.single_observation_space = gymnasium.spaces.Box(
            low=0, high=1, shape=(self.height, self.width, c), dtype=np.int32)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space,
                                                                    self.num_envs)
        self.action_space_dims = [int(h) for h in ROW_HIGH]
        self.single_action_space = gymnasium.spaces.MultiDiscrete(
            np.array([self.action_space_dims] * self._cells).flatten())
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space,
                                                               self.num_envs)
        if self.legacy_api:  # gym-microrts' spaces are those of one env
            self.observation_space = self.single_observation_space
            self.action_space = self.single_action_space
        self.action_plane_space = gymnasium.spaces.MultiDiscrete(self.action_space_dims)

    # -- the jitted batch ------------------------------------------------------------------------
    def _crop(self, obs: env_lib.Observation, params) -> env_lib.Observation:
        """Padded `(Hp, Wp)` grids cut to the map's `(H, W)` (all maps here have one size)."""
        p = self._first_params
        h, w = self.height, self.width
        lead = obs.planes.shape[:-3]
        planes = obs.planes[..., :h, :w, :]
        cm = masks_lib.bool_mask(obs.action_mask)
        cm = cm.reshape(lead + (p.padded_height, p.padded_width, -1))[..., :h, :w, :]
        sm = obs.source_mask.reshape(lead + (p.padded_height, p.padded_width))[..., :h, :w]
        return env_lib.Observation(planes=planes, action_mask=cm.reshape(lead + (h * w, -1)),
                                   source_mask=sm.reshape(lead + (h * w,)))

    def _pad_actions(self, rows):
        """`(..., H*W, 7)` rows laid out on the padded grid."""
        p = self._first_params
        lead = rows.shape[:-2]
        r = rows.reshape(lead + (self.height, self.width, ROW_LEN))
        full = jnp.zeros(lead + (p.padded_height, p.padded_width, ROW_LEN), jnp.int32)
        full = full.at[..., :self.height, :self.width, :].set(r)
        return full.reshape(lead + (p.padded_height * p.padded_width, ROW_LEN))

    def _reset_all(self, key):
        keys = jax.random.split(key, 1 + len(self._groups))
        obs, states = [], []
        if self._selfplay_params is not None:
            n = self.num_selfplay_envs // 2
            o, s = vmap_games(self._selfplay.reset)(jax.random.split(keys[0], n),
                                                    self._selfplay_params)
            obs.append(jax.tree.map(lambda a: a.reshape((2 * n,) + a.shape[2:]), o))
            states.append(s)
        for (name, env, params), k in zip(self._groups, keys[1:]):
            n = params.reward_weights.shape[0]
            o, s = vmap_games(env.reset)(jax.random.split(k, n), params)
            obs.append(o)
            states.append(s)
        obs = jax.tree.map(lambda *a: jnp.concatenate(a), *obs)
        return self._crop(obs, None), tuple(states)

    def _step_all(self, key, states, actions):
        actions = self._pad_actions(actions)
        keys = jax.random.split(key, 1 + len(self._groups))
        outs = []
        i = 0
        states = list(states)
        new_states = []
        if self._selfplay_params is not None:
            n = self.num_selfplay_envs // 2
            a = actions[:2 * n].reshape((n, 2) + actions.shape[1:])
            o, s, r, te, tr, info = vmap_games(self._selfplay.step)(
                jax.random.split(keys[0], n), states[0], a, self._selfplay_params)
            flat = lambda x: x.reshape((2 * n,) + x.shape[2:])
            outs.append((jax.tree.map(flat, o), flat(r), jnp.repeat(te, 2), jnp.repeat(tr, 2),
                         flat(info["raw_rewards"]), jax.tree.map(flat, info["final_observation"])))
            new_states.append(s)
            i, states = 2 * n, states[1:]
        for (name, env, params), k, st in zip(self._groups, keys[1:], states):
            n = params.reward_weights.shape[0]
            o, s, r, te, tr, info = vmap_games(env.step)(jax.random.split(k, n), st,
                                                         actions[i:i + n], params)
            outs.append((o, r, te, tr, info["raw_rewards"], info["final_observation"]))
            new_states.append(s)
            i += n
        obs, _, term, trunc, raw, final = jax.tree.map(lambda *a: jnp.concatenate(a), *outs)
        raw = raw @ jnp.asarray(self._raw_matrix)
        return (self._crop(obs, None), raw, term, trunc, self._crop(final, None),
                tuple(new_states))

    # -- gym API -------------------------------------------------------------------------------
    def _publish(self, obs):
        """Host copies of the observation and its masks (gym reads masks after each step)."""
        planes = np.asarray(obs.planes).astype(np.int32)
        self._masks = np.asarray(obs.action_mask).astype(np.int32)
        self.source_unit_mask = np.asarray(obs.source_mask).astype(np.int32)
        return planes

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._key = jax.random.PRNGKey(seed)
        self._key, k = jax.random.split(self._key)
        obs, self._state = self._reset_fn(k)
        planes = self._publish(obs)
        return planes if self.legacy_api else (planes, {})

    def get_action_mask(self) -> np.ndarray:
        """`(num_envs, H*W, 78)` int32, the masks of the current observation (gym's layout);
        also sets `source_unit_mask` `(num_envs, H*W)`."""
        if self._masks is None:
            raise RuntimeError("get_action_mask() before reset()")
        return self._masks

    def _check_actions(self, actions) -> np.ndarray:
        a = np.asarray(actions)
        try:
            a = a.reshape(self.num_envs, self._cells, ROW_LEN)
        except ValueError:
            raise ValueError(f"actions: expected {self.num_envs} x {self._cells * ROW_LEN} "
                             f"(num_envs x H*W*7) values, got shape {a.shape}") from None
        if not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"actions: expected an integer dtype (the action components are "
                             f"indices), got {a.dtype}")
        a = a.astype(np.int32)
        for e in range(self.num_envs):
            check_rows(a[e], name=f"actions[env {e}]")
        return a

    def step(self, actions):
        return self._step_checked(self._check_actions(actions))

    def _step_checked(self, a):
        if self._state is None:
            raise RuntimeError("step() before reset()")
        self._key, k = jax.random.split(self._key)
        obs, raw, term, trunc, final, self._state = self._step_fn(k, self._state, jnp.asarray(a))
        planes = self._publish(obs)
        raw = np.asarray(raw)
        reward = raw @ self.reward_weight
        term, trunc = np.asarray(term), np.asarray(trunc)
        if self.legacy_api:
            return planes, reward, term | trunc, [{"raw_rewards": r} for r in raw]
        done = term | trunc
        infos = {"raw_rewards": raw}
        if done.any():
            infos["final_obs"] = np.asarray(final.planes).astype(np.int32)
            infos["_final_obs"] = done
        return planes, reward, term, trunc, infos

    def step_async(self, actions):
        """The first half of `step` in stable-baselines3's VecEnv protocol (gym-microrts has it):
        the actions are checked now and stepped by `step_wait`."""
        self._pending = self._check_actions(actions)

    def step_wait(self):
        if self._pending is None:
            raise RuntimeError("step_wait() without step_async()")
        actions, self._pending = self._pending, None
        return self._step_checked(actions)

    def seed(self, seed: int | None = None):
        """The key of the next `reset` (stable-baselines3's `VecEnv.seed`): one seed for the
        batch, which is one program."""
        if seed is not None:
            self._key = jax.random.PRNGKey(seed)
        return [seed] * self.num_envs

    def getattr_depth_check(self, name: str, already_found: bool):
        """What stable-baselines3's `VecEnvWrapper` asks the env it wraps (as gym-microrts
        answers): this env's name where a wrapper above already has attribute `name` too."""
        if already_found and hasattr(self, name):
            return f"{type(self).__module__}.{type(self).__name__}"
        return None

    def render(self, mode: str = "rgb_array"):
        if mode != "rgb_array":
            raise ValueError(f"render mode {mode!r}: only 'rgb_array' (no window here)")
        if self._state is None:
            raise RuntimeError("render() before reset()")
        state = self._state[0]
        params = (self._selfplay_params if self._selfplay_params is not None
                  else self._groups[0][2]).game
        one = lambda t: jax.tree.map(lambda a: a[0], t)
        return render_rgb(one(state.game), one(params))

    def close(self, **kwargs):
        self._state = None


class LegacyMicroRTSGridModeVecEnv(MicroRTSGridModeVecEnv):
    """`MicroRTSGridModeVecEnv` with gym-microrts 0.6.0's own API (`legacy_api=True`, see the
    module doc): what an unmodified MicroRTS-Py / CleanRL script and stable-baselines3's
    `VecEnvWrapper`s (`VecMonitor`, ...) drive, imported under the gym-microrts name."""

    def __init__(self, *args, **kwargs):
        if not kwargs.pop("legacy_api", True):
            raise ValueError("LegacyMicroRTSGridModeVecEnv is the legacy API; for gymnasium's "
                             "use MicroRTSGridModeVecEnv")
        super().__init__(*args, legacy_api=True, **kwargs)

"""The gymnasium bridge (jaxrts/env/gym_bridge.py): gym-microrts' interface over the JAX envs,
and, against Java's own `JNIGridnetVecClient` (self-play and bot envs), the same observations,
masks, raw rewards and dones for the same actions."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.env import gym_bridge
from jaxrts.env.gym_bridge import MicroRTSGridModeVecEnv, gym_reward_matrix

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
SEGMENTS = ((0, 6), (6, 10), (10, 14), (14, 18), (18, 22), (22, 29), (29, 78))


def passive_pair():
    from jaxrts.env.state import ActionList

    def passive(key, params, state, bot_state, player):
        n = params.num_slots
        idle = state.alive & ~state.busy & (state.owner == player)
        z = jnp.zeros((n,), jnp.int32)
        return ActionList(unit=jnp.where(idle, jnp.arange(n), -1).astype(jnp.int32),
                          action_type=z, direction=z, produce_type=z, target_x=z, target_y=z,
                          duration=z + 10), bot_state

    return passive, lambda params: ()


def sample(rng, mask):
    noise = np.where(mask != 0, rng.random(mask.shape), -1.0)
    return np.stack([noise[..., a:b].argmax(-1) for a, b in SEGMENTS], -1).astype(np.int32)


def test_gym_interface_shapes_and_apis():
    bot = passive_pair()
    env = MicroRTSGridModeVecEnv(num_selfplay_envs=2, num_bot_envs=2, max_steps=30,
                                 ai2s=[bot, bot], map_paths=[MAP8])
    obs, infos = env.reset(seed=0)
    assert obs.shape == (4, 8, 8, 27) and obs.dtype == np.int32 and infos == {}
    assert env.observation_space.shape == (4, 8, 8, 27)
    mask = env.get_action_mask()
    assert mask.shape == (4, 64, 78) and env.source_unit_mask.shape == (4, 64)
    rng = np.random.default_rng(0)
    ends = 0
    for t in range(35):
        a = sample(rng, env.get_action_mask())
        obs, reward, term, trunc, infos = env.step(a.reshape(4, -1))
        assert reward.shape == (4,) and infos["raw_rewards"].shape == (4, 6)
        np.testing.assert_allclose(reward, infos["raw_rewards"] @ env.reward_weight, rtol=1e-6)
        if (term | trunc).any():
            ends += 1
            assert infos["final_obs"].shape == (4, 8, 8, 27)
            assert t == 29 and trunc.all()
    assert ends == 1
    assert env.render().shape[-1] == 3


class _VecEnvWrapper:
    """stable-baselines3's `VecEnvWrapper` protocol, as its 2.x source has it (the package needs
    torch, which this project does not install): the spaces and `num_envs` read off the wrapped
    env at construction, `step` = `step_async` + `step_wait`, and every other attribute forwarded
    down after a `getattr_depth_check` of the wrapped env."""

    def __init__(self, venv):
        self.venv = venv
        self.num_envs = venv.num_envs
        self.observation_space = venv.observation_space
        self.action_space = venv.action_space

    def step_async(self, actions):
        self.venv.step_async(actions)

    def step(self, actions):
        self.step_async(actions)
        return self.step_wait()

    def getattr_depth_check(self, name, already_found):
        mine = name in self.__dict__ or hasattr(type(self), name)
        if mine and already_found:
            return f"{type(self).__module__}.{type(self).__name__}"
        return self.venv.getattr_depth_check(name, already_found or mine)

    def __getattr__(self, name):
        if name.startswith("__") or name == "venv":
            raise AttributeError(name)
        if self.getattr_depth_check(name, already_found=False) is not None:
            raise AttributeError(f"{name} is shadowed")
        return getattr(self.venv, name)


class _StatsRecorder(_VecEnvWrapper):
    """MicroRTS-Py's `MicroRTSStatsRecorder` as its ppo_gridnet.py uses it: per env, the raw
    rewards of the episode summed at its end, named by `str(rf) for rf in self.rfs`."""

    def reset(self):
        obs = self.venv.reset()
        self.raw = [[] for _ in range(self.num_envs)]
        return obs

    def step_wait(self):
        obs, rews, dones, infos = self.venv.step_wait()
        infos = [dict(i) for i in infos]
        for i in range(len(dones)):
            self.raw[i].append(infos[i]["raw_rewards"])
            if dones[i]:
                infos[i]["microrts_stats"] = dict(zip([str(rf) for rf in self.rfs],
                                                      np.array(self.raw[i]).sum(0)))
                self.raw[i] = []
        return obs, rews, dones, infos


class _Monitor(_VecEnvWrapper):
    """stable-baselines3's `VecMonitor`: `info["episode"]` (return, length) at each episode end."""

    def reset(self):
        obs = self.venv.reset()
        self.ret = np.zeros(self.num_envs)
        self.len = np.zeros(self.num_envs, int)
        return obs

    def step_wait(self):
        obs, rews, dones, infos = self.venv.step_wait()
        self.ret += rews
        self.len += 1
        infos = list(infos)
        for i in np.flatnonzero(dones):
            infos[i] = dict(infos[i], episode={"r": self.ret[i], "l": int(self.len[i])})
            self.ret[i], self.len[i] = 0, 0
        return obs, rews, dones, infos


def test_legacy_env_under_stable_baselines3_style_wrappers_as_cleanrl_drives_it():
    """`LegacyMicroRTSGridModeVecEnv` imported as gym-microrts' class, wrapped and driven the way
    MicroRTS-Py's ppo_gridnet.py does: per-env spaces, `reset() -> obs`, `get_action_mask()`,
    flat actions through `step_async`/`step_wait`, the episode stats of both wrappers. (The
    batch is `test_gym_interface_shapes_and_apis`' one, so its program comes from the
    compilation cache.)"""
    from gymnasium.spaces import MultiDiscrete

    from jaxrts.env.gym_bridge import LegacyMicroRTSGridModeVecEnv as GymEnv

    weight = np.array([10.0, 1.0, 1.0, 0.2, 1.0, 4.0])
    bot = passive_pair()
    envs = GymEnv(num_selfplay_envs=2, num_bot_envs=2, max_steps=30, render_theme=2,
                  ai2s=[bot, bot], map_paths=[MAP8], reward_weight=weight)
    envs = _Monitor(_StatsRecorder(envs))
    assert isinstance(envs.action_space, MultiDiscrete)
    h, w, c = envs.observation_space.shape
    assert (h, w, c) == (8, 8, 27) and envs.action_space.nvec.shape == (h * w * 7,)
    assert envs.action_plane_space.nvec.sum() == 78 and envs.num_envs == 4
    envs.seed(3)
    obs = envs.reset()
    assert obs.shape == (4, h, w, c)
    rng = np.random.default_rng(3)
    episodes = []
    for t in range(31):
        mask = envs.get_action_mask()
        assert mask.shape == (4, h * w, envs.action_plane_space.nvec.sum())
        obs, rews, dones, infos = envs.step(sample(rng, mask).reshape(envs.num_envs, -1))
        assert obs.shape == (4, h, w, c) and rews.shape == (4,) and dones.shape == (4,)
        episodes += [(t, i, info) for i, info in enumerate(infos) if "episode" in info]
    # Every env's 30-step episode ended at step 29, with both wrappers' stats.
    assert [(t, i) for t, i, _ in episodes] == [(29, i) for i in range(4)]
    for _, _, info in episodes:
        stats = info["microrts_stats"]
        assert list(stats) == [n + "RewardFunction" for n in gym_bridge.GYM_REWARD_NAMES]
        assert info["episode"]["l"] == 30
        np.testing.assert_allclose(info["episode"]["r"], np.array(list(stats.values())) @ weight,
                                   rtol=1e-5)
    # Some shaping reward was earned (workers gather under random actions on this map).
    assert sum(info["microrts_stats"]["ResourceGatherRewardFunction"] for *_, info in episodes) > 0
    assert isinstance(infos, list) and infos[0]["raw_rewards"].shape == (6,)
    with pytest.raises(RuntimeError, match="step_wait"):
        envs.venv.venv.step_wait()
    with pytest.raises(ValueError, match="legacy API"):
        GymEnv(num_selfplay_envs=2, map_paths=[MAP8], legacy_api=False)


def test_gym_reward_matrix_sums_the_right_components():
    m = gym_reward_matrix()
    names = gym_bridge.rewards_lib.COMPONENT_NAMES
    assert m.shape == (9, 6) and m.sum() == 9
    assert m[names.index("produce_heavy"), gym_bridge.GYM_REWARD_NAMES.index("ProduceCombatUnit")]
    assert m[names.index("produce_base"), gym_bridge.GYM_REWARD_NAMES.index("ProduceBuilding")]


def test_registry_bots_by_gym_name():
    """ai2s entries by gym-microrts name (`microrts_ai.workerRushAI`) resolve to the ported
    bots; an unported one is refused at construction, named. (The batch of
    `test_same_as_java_vec_client`, so one program serves both.)"""
    env = MicroRTSGridModeVecEnv(num_selfplay_envs=2, num_bot_envs=2, max_steps=200,
                                 map_paths=[MAP8], ai2s=[gym_bridge.microrts_ai.passiveAI,
                                                         gym_bridge.microrts_ai.workerRushAI])
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(120):
        obs, *_ = env.step(sample(rng, env.get_action_mask()))
    # The worker rush has trained workers by now (a worker takes 50 cycles); the passive bot
    # never trains.
    ch = gym_bridge.obs_lib.STANDARD_GYM_CHANNELS
    enemy_workers = obs[..., ch.index("type_worker")] * obs[..., ch.index("owner_enemy")]
    assert enemy_workers[3].sum() > enemy_workers[2].sum()
    with pytest.raises(ValueError, match="ai2s: .*naiveMCTSAI"):
        MicroRTSGridModeVecEnv(num_bot_envs=1, ai2s=[gym_bridge.microrts_ai.naiveMCTSAI],
                               map_paths=[MAP8])


def test_bad_arguments_are_named():
    bot = passive_pair()
    with pytest.raises(ValueError, match="num_selfplay_envs=3"):
        MicroRTSGridModeVecEnv(num_selfplay_envs=3, map_paths=[MAP8])
    with pytest.raises(ValueError, match="num_bot_envs=2 but 1 ai2s"):
        MicroRTSGridModeVecEnv(num_bot_envs=2, ai2s=[bot], map_paths=[MAP8])
    with pytest.raises(ValueError, match="partial_obs"):
        MicroRTSGridModeVecEnv(num_selfplay_envs=2, partial_obs=True, map_paths=[MAP8])
    with pytest.raises(ValueError, match="reward_weight"):
        MicroRTSGridModeVecEnv(num_selfplay_envs=2, map_paths=[MAP8], reward_weight=np.ones(4))
    with pytest.raises(ValueError, match="one size"):
        MicroRTSGridModeVecEnv(num_selfplay_envs=2, num_bot_envs=1, ai2s=[bot],
                               map_paths=[MAP8, MAP8, "maps/16x16/basesWorkers16x16A.xml"])
    env = MicroRTSGridModeVecEnv(num_selfplay_envs=2, map_paths=[MAP8])
    env.reset()
    with pytest.raises(ValueError, match="expected 2 x 448"):
        env.step(np.zeros((2, 10), np.int32))
    bad = np.zeros((2, 64, 7), np.int32)
    bad[1, 5, 6] = 49
    with pytest.raises(ValueError, match=r"actions\[env 1\].*5.*49"):
        env.step(bad)


@pytest.mark.java
def test_same_as_java_vec_client(java):
    """A self-play pair and two bot envs (the learner on player 0 against PassiveAI and against
    WorkerRush) stepped with the same masked random actions in the bridge and in Java's
    `JNIGridnetVecClient` (as gym-microrts drives it): player 0's observation planes, the
    learners' masks, the shaping raw rewards and the dones agree every step."""
    import jpype
    from jpype.types import JArray, JInt

    from jaxrts.validation.java import start_jvm

    root = start_jvm()
    J = java
    RF = "ai.rewardfunction."
    rfs = JArray(jpype.JClass(RF + "RewardFunctionInterface"))(
        [jpype.JClass(RF + n)() for n in ("WinLossRewardFunction", "ResourceGatherRewardFunction",
                                          "ProduceWorkerRewardFunction",
                                          "ProduceBuildingRewardFunction", "AttackRewardFunction",
                                          "ProduceCombatUnitRewardFunction")])
    Client = jpype.JClass("tests.JNIGridnetVecClient")
    AI = jpype.JClass("ai.core.AI")
    utt = J.UnitTypeTable()
    bots = [jpype.JClass("ai.PassiveAI")(utt), jpype.JClass("ai.abstraction.WorkerRush")(utt)]
    n = 4
    client = Client(2, 2, 200, rfs, str(root), ["maps/8x8/basesWorkers8x8A.xml"] * n,
                    JArray(AI)(bots), utt, False)
    client.reset([0] * n)
    env = MicroRTSGridModeVecEnv(num_selfplay_envs=2, num_bot_envs=2, max_steps=200,
                                 map_paths=[MAP8], ai2s=[gym_bridge.microrts_ai.passiveAI,
                                                         gym_bridge.microrts_ai.workerRushAI])
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(4)
    num_planes = [5, 5, 3, 8, 6]
    prefix = np.cumsum([0] + num_planes)

    def encode(o):
        o = o.reshape(len(o), -1).clip(0, np.array([num_planes]).T - 1)
        planes = np.zeros((64, prefix[-1]), np.int32)
        for i in range(len(num_planes)):
            planes[np.arange(64), o[i] + prefix[i]] = 1
        return planes.reshape(8, 8, -1)

    java_obs = None
    p0 = [0, 2, 3]  # the envs observed by player 0: the pair's first seat and the bot envs
    for t in range(150):
        jm = np.array(client.getMasks(0))
        java_mask = jm[..., 1:].reshape(n, 64, 78)
        np.testing.assert_array_equal(env.get_action_mask(), java_mask, err_msg=f"step {t}")
        np.testing.assert_array_equal(env.source_unit_mask, jm[..., 0].reshape(n, 64))
        if java_obs is not None:
            for e in p0:
                np.testing.assert_array_equal(obs[e], java_obs[e],
                                              err_msg=f"step {t}: env {e} planes")
        a = sample(rng, java_mask)
        src = env.source_unit_mask
        java_actions = JArray(JArray(JArray(JInt)))([
            JArray(JArray(JInt))([JArray(JInt)(np.concatenate([[c], a[e, c]]).astype(np.int32))
                                  for c in np.flatnonzero(src[e])]) for e in range(n)])
        resp = client.gameStep(java_actions, [0] * n)
        java_obs = [encode(np.array(o)) for o in resp.observation]
        obs, reward, term, trunc, infos = env.step(a)
        jr = np.array(resp.reward)
        # Shaping components (gather, worker, building, attack, combat) agree exactly.
        np.testing.assert_allclose(infos["raw_rewards"][:, 1:], jr[:, 1:], err_msg=f"step {t}")
        assert (term | trunc).tolist() == np.array(resp.done)[:, 0].astype(bool).tolist()
    # The worker rush changed the board the learner sees (its workers left the base).
    assert not np.array_equal(obs[3], env.reset(seed=0)[0][3])
    client.close()

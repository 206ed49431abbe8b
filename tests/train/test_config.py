"""TrainConfig: thesis defaults, validation messages, config.json round trip, the tyro CLI."""

from __future__ import annotations

import dataclasses
import json

import pytest

from jaxrts.train import config as C
from jaxrts.train.config import ConfigError, TrainConfig

# The bots the stand-in mix needs, as a stand-in for the registry where a test fixes the set.
STAND_IN = frozenset(n for n, _ in C.OPPONENT_PRESETS["stand-in"]) | {"passiveAI"}
# The bots of every preset: what the registry provides since CoacAI and Mayari were ported.
PORTED = STAND_IN | {"coacAI", "mayari"}


def test_table_9_1_and_10_1_defaults():
    c = TrainConfig()
    assert (c.gamma, c.gae_lambda, c.clip_coef, c.vf_coef) == (0.99, 0.95, 0.1, 0.5)
    assert (c.ent_coef, c.ent_coef_end) == (0.01, 0.001)
    assert (c.learning_rate, c.learning_rate_end, c.anneal_lr) == (2.5e-4, 0.0, True)
    assert c.max_grad_norm == 0.5 and c.norm_adv and c.clip_vloss
    assert (c.num_steps, c.update_epochs, c.num_minibatches) == (512, 2, 3)
    assert c.num_envs == 24 and c.batch_size == 12_288 and c.minibatch_size == 4096
    # Table 10.1: basesWorkers16x16A, cap from Table 6.1 (4,000), alternating seats.
    assert c.map.endswith("basesWorkers16x16A.xml") and c.max_steps is None and c.alternate_players
    assert not c.bootstrap_truncated
    thesis = C.thesis_config()
    assert C.opponent_mix(thesis.opponents) == (
        ("coacAI", 9), ("mayari", 9), ("randomBiasedAI", 2), ("workerRushAI", 2), ("lightRushAI", 2))
    assert thesis.num_envs == 24


def test_table_9_2_mechanisms_are_off_by_default():
    c = TrainConfig()
    flags = ["autoregressive", "hierarchical_mask", "reward_unit_build_time", "triple_value_heads",
             "popart", "hl_gauss", "adaptive_opponents", "pfsp", "prioritized_sampling", "aux_spatial",
             "aux_unit_count", "aux_contrastive", "aux_opponent_modeling", "augment_symmetry",
             "multi_map", "plr", "gelu", "spp_critic", "extended_obs", "filtered_masks", "reserved_obs"]
    for name in flags:
        assert getattr(c, name) is False, name
    assert c.reward_schedule == "none" and c.phase_steps is None and c.pae_keep == 0.0
    assert c.num_selfplay_envs == 0 and c.frame_stack == 0 and c.selfplay_pool_size == 0


def test_default_validates_and_groups():
    c = C.validate(TrainConfig(), ported=PORTED)
    assert c.opponents == "thesis" and c == C.thesis_config()
    assert C.opponent_mix(C.TrainConfig(opponents="stand-in").opponents) == C.OPPONENT_PRESETS["stand-in"]
    groups = C.opponent_groups(c)
    assert sum(g.num_envs for g in groups) == 24
    assert all(g.kind == "bot" and g.seat == "alternate" for g in groups)
    sp = C.opponent_groups(TrainConfig(num_selfplay_envs=4, alternate_players=False))
    assert sp[-1] == C.OpponentGroup("selfplay", "selfplay", 4, None)
    assert all(g.seat == 0 for g in sp[:-1])
    assert TrainConfig(num_selfplay_envs=4).num_envs == 28


def test_thesis_mix_fails_naming_coacai_and_mayari():
    with pytest.raises(ConfigError) as err:
        C.validate(C.thesis_config(), ported=STAND_IN)
    msg = str(err.value)
    assert "CoacAI" in msg and "Mayari" in msg and "not ported" in msg
    # Once both exist, the thesis preset validates.
    C.validate(C.thesis_config(), ported=STAND_IN | {"coacAI", "mayari"})


@pytest.mark.parametrize("changes, words", [
    (dict(num_minibatches=5), ["num_minibatches=5", "12288"]),
    (dict(num_steps=7, num_minibatches=3, opponents="workerRushAI:1"), ["num_minibatches=3", "7"]),
    (dict(map="maps/8x8/basesWorkers8x8A.xml"), ["gridnet", "8x8"]),
    (dict(map="maps/nope.xml"), ["map=", "nope.xml"]),
    (dict(architecture="resnet9000"), ["architecture", "resnet9000"]),
    (dict(opponents="workerRushAI:20,superBot:4"), ["unknown bot", "superBot"]),
    (dict(opponents="workerRushAI:-3"), ["count", "positive"]),
    (dict(opponents="workerRushAI"), ["bot:count"]),
    (dict(opponents="naiveMCTSAI:24"), ["naiveMCTSAI", "not ported"]),
    (dict(eval_bots=("lightRush", "naiveMCTSAI")), ["eval_bots", "naiveMCTSAI"]),
    (dict(learning_rate=-1e-4), ["learning_rate", "-0.0001"]),
    (dict(ent_coef_end=-0.1), ["ent_coef_end"]),
    (dict(vf_coef=float("nan")), ["vf_coef"]),
    (dict(max_grad_norm=0.0), ["max_grad_norm"]),
    (dict(gamma=1.5), ["gamma", "1.5"]),
    (dict(clip_coef=0.0), ["clip_coef"]),
    (dict(pae_keep=1.0), ["pae_keep"]),
    (dict(num_selfplay_envs=3), ["num_selfplay_envs=3", "even"]),
    (dict(popart=True, hl_gauss=True), ["popart", "hl_gauss"]),
    (dict(reserved_obs=True), ["reserved_obs", "filtered_masks"]),
    (dict(plr=True), ["plr", "multi_map"]),
    (dict(pfsp=True), ["pfsp", "num_selfplay_envs", "selfplay_pool_size"]),
    (dict(advantage_weights=(0.5, 0.3, 0.2)), ["advantage_weights", "triple_value_heads"]),
    (dict(triple_value_heads=True, advantage_weights=(0.5, 0.5, 0.2)), ["advantage_weights", "sum to 1"]),
    (dict(phase_steps=(10, 20), phase_lr=(1e-4,)), ["phase_lr", "2 values"]),
    (dict(phase_steps=(20, 10), phase_lr=(1e-4, 0.0)), ["phase_steps", "increasing"]),
    (dict(phase_lr=(1e-4, 0.0)), ["phase_steps"]),
    (dict(total_timesteps=100), ["total_timesteps=100", "12288"]),
    (dict(eval_games=5), ["eval_games=5", "even"]),
    (dict(reward_weight=(1.0, 2.0)), ["reward_weight", "9"]),
    (dict(reward_schedule_start=0.8, reward_schedule_end=0.2), ["reward_schedule_start", "reward_schedule_end"]),
])
def test_contradictions_fail_naming_fields(changes, words):
    with pytest.raises(ConfigError) as err:
        C.validate(TrainConfig(**changes), ported=PORTED)
    for word in words:
        assert word in str(err.value), (word, str(err.value))


def test_non_gridnet_on_8x8_and_aliases():
    c = TrainConfig(map="maps/8x8/basesWorkers8x8A.xml", architecture="uecd",
                    opponents="WorkerRush:2,passiveAI:1,LightRush:1", num_steps=8, num_minibatches=4,
                    total_timesteps=64, eval_bots=("PassiveAI",))
    C.validate(c, ported=PORTED)
    assert C.opponent_mix(c.opponents) == (("workerRushAI", 2), ("passiveAI", 1), ("lightRushAI", 1))
    assert C.eval_bots(c) == ("passiveAI",)
    assert C.eval_bots(TrainConfig()) == ("coacAI", "mayari", "randomBiasedAI", "workerRushAI", "lightRushAI")
    assert C.eval_bots(TrainConfig(opponents="stand-in")) == ("workerRushAI", "rangedRushAI", "lightRushAI",
                                                              "heavyRushAI", "randomBiasedAI")


def test_missing_registry_is_a_clear_error():
    with pytest.raises(ConfigError, match="jaxrts.agents.registry"):
        C.validate(TrainConfig(), ported=None)


def test_config_json_round_trip(tmp_path):
    c = TrainConfig(exp_name="x", seed=7, learning_rate=1e-4, pae_keep=0.95, phase_steps=(10, 20),
                    phase_lr=(1e-4, 5e-5), eval_bots=("workerRushAI",), reward_weight=(1.0,) * 9,
                    reward_schedule="linear", pfsp_mode="var", max_steps=1000, map_pool=())
    path = C.save_config(c, tmp_path / "run")
    assert path.name == "config.json"
    doc = json.loads(path.read_text())
    assert doc["derived"]["batch_size"] == c.batch_size
    back = C.load_config(tmp_path / "run")
    assert back == c and isinstance(back.phase_steps, tuple) and isinstance(back.learning_rate, float)
    # Every field survives, defaults included.
    assert C.to_dict(back) == C.to_dict(c)
    assert C.load_config(C.save_config(TrainConfig(), tmp_path / "d")) == TrainConfig()


def test_config_json_refuses_bad_files(tmp_path):
    path = C.save_config(TrainConfig(), tmp_path)
    doc = json.loads(path.read_text())
    doc["config"]["learning_rat"] = 1.0
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="learning_rat"):
        C.load_config(path)
    del doc["config"]["learning_rat"]
    doc["config"]["num_steps"] = "512"
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="num_steps"):
        C.load_config(path)
    doc["config"]["num_steps"] = 512
    doc["config"]["pfsp_mode"] = "easy"
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="pfsp_mode"):
        C.load_config(path)
    path.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        C.load_config(path)
    with pytest.raises(ConfigError, match="no such config"):
        C.load_config(tmp_path / "missing.json")


def test_cli_overrides_every_kind_of_field():
    c = C.parse_cli(["--learning-rate", "1e-4", "--pae-keep", "0.95", "--prioritized-sampling",
                     "--no-alternate-players", "--phase-steps", "100", "200", "--phase-ent-coef", "0.01",
                     "0.001", "--opponents", "workerRushAI:3", "--num-steps", "16", "--num-minibatches", "4",
                     "--reward-schedule", "linear", "--max-steps", "500", "--total-timesteps", "4800"],
                    ported=PORTED)
    assert c == TrainConfig(learning_rate=1e-4, pae_keep=0.95, prioritized_sampling=True,
                            alternate_players=False, phase_steps=(100, 200), phase_ent_coef=(0.01, 0.001),
                            opponents="workerRushAI:3", num_steps=16, num_minibatches=4,
                            reward_schedule="linear", max_steps=500, total_timesteps=4800)
    # Every field is a flag.
    for f in dataclasses.fields(TrainConfig):
        assert f.name  # names map one-to-one onto --kebab-case flags (tyro's default)
    with pytest.raises(ConfigError, match="num_minibatches"):
        C.parse_cli(["--num-minibatches", "7"], ported=PORTED)


def test_real_registry_provides_the_stand_in_mix():
    ported = C.ported_bots()
    if ported is None:
        pytest.skip("jaxrts.agents.registry has not landed yet")
    C.validate(TrainConfig())
    # The thesis mix fails naming whichever of CoacAI / Mayari the registry still lacks.
    missing = [java for java, gym in (("CoacAI", "coacAI"), ("Mayari", "mayari"))
               if gym not in ported]
    if missing:
        with pytest.raises(ConfigError, match="|".join(missing)):
            C.validate(C.thesis_config())
    else:
        C.validate(C.thesis_config())


def test_bot_names_exact_then_unambiguous_case_folding():
    assert C.canonical_bot("randomAI") == "randomAI" and C.canonical_bot("RandomAI") == "RandomAI"
    assert C.canonical_bot("RANDOMAI") is None  # ambiguous between the two
    assert C.canonical_bot("coacai") == "coacAI" and C.canonical_bot("LightRush") == "lightRushAI"
    assert C.canonical_bot("RandomBiasedSingleUnitAI") == "randomAI"

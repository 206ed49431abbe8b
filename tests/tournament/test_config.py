"""Config validation: every invalid config is refused before any game runs, naming the field."""

from __future__ import annotations

import json

import pytest

from jaxrts.tournament.config import ConfigError, config_from_dict, load_config

JAX = ["WorkerRush", "LightRush", "RandomBiasedAI"]
JAVA = ["CoacAI", "Mayari", "WorkerRush"]
MAP8 = "maps/8x8/basesWorkers8x8A.xml"


def cfg(**kw):
    raw = {"maps": [MAP8], "agents": ["WorkerRush", "LightRush"], "games_per_matchup": 2}
    raw.update(kw)
    return raw


def load(raw, tmp_path=None):
    return config_from_dict(raw, base_dir=tmp_path or ".", known_jax=JAX, known_java=JAVA)


def test_valid_config_defaults_and_table_6_1_cycles():
    c = load(cfg(agents=["WorkerRush", "java:CoacAI", {"name": "M", "type": "java",
                                                        "bot": "mayari"}]))
    assert [a.name for a in c.agents] == ["WorkerRush", "CoacAI", "M"]
    assert c.agents[2].bot == "Mayari" and c.agents[1].type == "java"
    assert c.cycles_for(MAP8) == 3000  # Table 6.1
    assert c.sampling == "deterministic" and c.games_per_matchup == 2
    assert not c.xla_fast_compile and load(cfg(xla_fast_compile=True)).xla_fast_compile
    c = load(cfg(max_cycles={"basesWorkers8x8A": 123}))
    assert c.cycles_for(MAP8) == 123


@pytest.mark.parametrize("raw, field", [
    (cfg(maps=["maps/nope.xml"]), "maps[0]"),
    (cfg(maps=[]), "maps"),
    (cfg(agents=["WorkerRush", "NoSuchBot"]), "agents[1].bot"),
    (cfg(agents=["WorkerRush", "java:NoSuchJavaBot"]), "agents[1].bot"),
    (cfg(agents=["WorkerRush"]), "agents"),
    (cfg(agents=["WorkerRush", "WorkerRush"]), "agents[1].name"),
    (cfg(agents=["WorkerRush", {"type": "robot", "bot": "x"}]), "agents[1].type"),
    (cfg(agents=["WorkerRush", {"bot": "LightRush", "colour": 1}]), "agents[1].colour"),
    (cfg(games_per_matchup=3), "games_per_matchup"),
    (cfg(games_per_matchup=0), "games_per_matchup"),
    (cfg(games_per_matchup=True), "games_per_matchup"),
    (cfg(sampling="greedy"), "sampling"),
    (cfg(max_cycles={"chambers32x32": 10}), "max_cycles.chambers32x32"),
    (cfg(max_cycles={"basesWorkers8x8A": -5}), "max_cycles.basesWorkers8x8A"),
    (cfg(seed="zero"), "seed"),
    (cfg(save_traces="yes"), "save_traces"),
    (cfg(xla_fast_compile=1), "xla_fast_compile"),
    (cfg(alpha_sweep=[]), "alpha_sweep"),
    (cfg(gamez=4), "gamez"),
    (cfg(agents=["WorkerRush", {"name": "ppo", "type": "checkpoint",
                                "path": "no/such/checkpoint"}]), "agents[1].path"),
    (cfg(agents=["WorkerRush", {"name": "ppo", "type": "checkpoint"}]), "agents[1].path"),
])
def test_invalid_configs_name_the_field(raw, field):
    with pytest.raises(ConfigError) as e:
        load(raw)
    assert str(e.value).startswith(field + ":"), str(e.value)


def test_checkpoint_needs_its_config_json(tmp_path):
    ck = tmp_path / "ckpt"
    ck.mkdir()
    raw = cfg(agents=["WorkerRush", {"name": "ppo", "type": "checkpoint", "path": "ckpt"}])
    with pytest.raises(ConfigError, match=r"agents\[1\].path: .*config.json"):
        load(raw, tmp_path)
    (ck / "config.json").write_text("{}")
    c = load(raw, tmp_path)  # relative to the config file's folder
    assert c.agents[1].path == str(ck)


def test_one_checkpoint_of_a_run_reads_the_runs_config_json(tmp_path):
    update = tmp_path / "run" / "checkpoints" / "update_3"
    update.mkdir(parents=True)
    raw = cfg(agents=["WorkerRush", {"name": "ppo", "type": "checkpoint", "path": str(update)}])
    with pytest.raises(ConfigError, match=r"agents\[1\].path: .*config.json"):
        load(raw)  # not a checkpoint (no meta.json) and no config.json
    (update / "meta.json").write_text("{}")
    with pytest.raises(ConfigError, match=r"agents\[1\].path: .*config.json"):
        load(raw)  # a checkpoint, but its run has no config.json
    (tmp_path / "run" / "config.json").write_text("{}")
    assert load(raw).agents[1].path == str(update)


def test_checkpoint_without_a_loader_is_refused_before_any_game(tmp_path, monkeypatch):
    from jaxrts.tournament.agents import AgentError, build_jax_agent

    ck = tmp_path / "ckpt"
    ck.mkdir()
    (ck / "config.json").write_text(json.dumps({"arch": "uecd"}))
    c = load(cfg(agents=["WorkerRush", {"name": "ppo", "type": "checkpoint",
                                        "path": str(ck)}]))
    import jaxrts.tournament.agents as agents_mod

    saved = list(agents_mod._CHECKPOINT_LOADERS)
    agents_mod._CHECKPOINT_LOADERS.clear()
    monkeypatch.setattr(agents_mod, "CHECKPOINT_LOADER_MODULES", ())  # nothing registers one
    try:
        with pytest.raises(AgentError, match="no checkpoint loader"):
            build_jax_agent(c.agents[1])
    finally:
        agents_mod._CHECKPOINT_LOADERS[:] = saved


def test_a_loaders_refusal_names_the_agent_and_the_reason(tmp_path):
    """A config.json no loader reads is refused naming its fields; a trainer run's that the
    training layer's loader cannot load is refused with that loader's reason."""
    from jaxrts.tournament.agents import AgentError, build_jax_agent

    ck = tmp_path / "ckpt"
    ck.mkdir()
    (ck / "config.json").write_text(json.dumps({"arch": "uecd"}))
    c = load(cfg(agents=["WorkerRush", {"name": "ppo", "type": "checkpoint",
                                        "path": str(ck)}]))
    with pytest.raises(AgentError, match=r"agent 'ppo': no checkpoint loader .*fields: arch"):
        build_jax_agent(c.agents[1])
    (ck / "config.json").write_text(json.dumps({"config": {"architecture": "unet"}}))
    with pytest.raises(AgentError, match=r"agent 'ppo': checkpoint .* refused: "):
        build_jax_agent(c.agents[1])


def test_a_registered_checkpoint_loader_plugs_in(tmp_path):
    """The training layer's hook: a loader turns a checkpoint directory into a JaxAgent."""
    import jaxrts.tournament.agents as A

    ck = tmp_path / "ckpt"
    ck.mkdir()
    (ck / "config.json").write_text(json.dumps({"arch": "toy"}))
    seen = {}

    def loader(path, config, deterministic):
        if config.get("arch") != "toy":
            return None
        seen["args"] = (path, deterministic)
        return A.JaxAgent(name="x", kind="rows", policy=lambda *a: None,
                          init_state=lambda p, pl: ())

    saved = list(A._CHECKPOINT_LOADERS)
    A.register_checkpoint_loader(loader)
    try:
        c = load(cfg(agents=["WorkerRush", {"name": "ppo", "type": "checkpoint",
                                            "path": str(ck)}], sampling="stochastic"))
        agent = A.build_jax_agent(c.agents[1], c.sampling)
    finally:
        A._CHECKPOINT_LOADERS[:] = saved
    assert agent.name == "ppo" and agent.kind == "rows"
    assert seen["args"] == (ck, False)


def test_load_config_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "none.json")
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_config(p)


def test_default_bot_lists_include_the_java_competition_bots():
    from jaxrts.tournament.agents import java_bot_names

    names = java_bot_names()
    for b in ("CoacAI", "Mayari", "Droplet", "MixedBot", "Tiamat", "NaiveMCTS", "WorkerRush"):
        assert b in names


@pytest.mark.parametrize("name", ["bots", "java", "thesis"])
def test_experiment_configs_validate(name):
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    c = load_config(root / "experiments" / "configs" / f"tournament_{name}.json")
    assert c.games_per_matchup % 2 == 0 and len(c.agents) >= 3

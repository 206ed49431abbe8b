"""Trained checkpoints as policies and tournament agents (`jaxrts.train.policy`).

One tiny run (test_trainer's settings: 8x8 map, an 8-channel U-Net, 4 envs x 8 steps against
PassiveAI, two updates) is trained once for the module. Then:
- `load_policy` gives back the trained parameters bit for bit, from the run directory (newest
  checkpoint) and from an older checkpoint directory; the agent observes, masks and samples as
  the training rollout does, on both seats, whatever the key's form;
- two checkpoints of one architecture share one program (one compile in the tournament);
- the checkpoint plays the JAX tournament against WorkerRush on basesWorkers8x8A on both seats,
  and the CSV and the reports are written; greedy games repeat exactly whatever their key,
  sampled games differ between keys;
- corrupt, truncated and incompatible checkpoints, and config.json files that do not describe the
  run, are refused with a message naming the file and the field; the observation options come
  from the config (a reserved-cell channel the arrays were not trained with is refused);
- (Java oracle) the checkpoint plays Java WorkerRush in the Java engine through `java_mode`.

The run uses the standard observation: the filtered masks and the reserved-cell channel double
the tournament's compile time on CPU, and the config-editing test covers that they are read.
"""
from __future__ import annotations

import csv
import json
import shutil

import jax
import numpy as np
import pytest

from jaxrts.compile_options import jit
from jaxrts.train import checkpoint as ck
from jaxrts.train import policy as P
from jaxrts.train import trainer as T
from tests.train.test_ppo import BOTS, SMALL

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
STEM = "basesWorkers8x8A"
CYCLES = 80

RUN = SMALL.replace(opponents="passiveAI:4", num_selfplay_envs=0, total_timesteps=2 * 4 * 8,
                    updates_per_chunk=1, eval_interval=0, final_eval_games=0)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("policy_run")
    result = T.run(RUN.replace(run_dir=str(root), exp_name="tiny"), bots=BOTS, stream=None,
                   tensorboard=False)
    assert int(result.runner.update) == 2
    return result


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def test_load_policy_round_trips_params_and_observes_as_training(run):
    lp = P.load_policy(run.run_dir)
    assert lp.update == 2 and lp.checkpoint == ck.latest(run.run_dir)
    assert lp.obs_shape == (8, 8, 29)  # 27 one-hot planes + 2 terrain planes
    saved, loaded = jax.tree.leaves(run.runner.params), jax.tree.leaves(lp.params)
    assert jax.tree.structure(run.runner.params) == jax.tree.structure(lp.params)
    for a, b in zip(saved, loaded):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # A checkpoint directory works too, and it is that checkpoint's parameters.
    first = ck.list_checkpoints(run.run_dir)[0]
    lp1 = P.load_policy(first)
    assert lp1.update == 1 and lp1.run_dir == run.run_dir
    assert any(not np.array_equal(a, b) for a, b in zip(_leaves(lp1.params), _leaves(lp.params)))

    # On the training rollout's last game states (4 envs, some units busy) the agent
    # sees what the learner saw on each seat, and acts as the rollout's policy does with the
    # same key, greedy or sampling.
    trainer = run.trainer
    env, env_params = trainer.batch.envs[0], trainer.env_params
    games = run.runner.env_states[0].game
    assert np.any(np.asarray(games.busy) & np.asarray(games.alive))

    def check(game, key):
        out = {}
        for seat in (0, 1):
            mine, theirs = lp.observe(env_params.game, game, seat), env.observe(env_params, game, seat)
            out[f"obs{seat}"] = (mine, theirs)
            batched = jax.tree.map(lambda x: x[None], theirs)
            for det in (True, False):
                ref = trainer.policy.act(lp.params, key, batched, greedy=det)[0][0]
                out[f"act{seat}{det}"] = (lp.act(key, env_params.game, game, seat, det).rows, ref)
        # Tournament keys are typed: the same key as raw data gives the same sample; greedy
        # play ignores the key, sampling does not.
        typed = jax.random.wrap_key_data(key)
        other = jax.random.fold_in(typed, 1)
        out["typed"] = (lp.act(typed, env_params.game, game, 1).rows, out["act1False"][0])
        out["greedy_other_key"] = (lp.act(other, env_params.game, game, 1, True).rows,
                                   out["act1True"][0])
        out["sample_other_key"] = lp.act(other, env_params.game, game, 1).rows
        return out

    keys = jax.random.split(jax.random.PRNGKey(11), games.time.shape[0])
    out = jax.device_get(jit(jax.vmap(check), fast=True)(games, keys))
    for name, pair in out.items():
        if name == "sample_other_key":
            continue
        for a, b in zip(jax.tree.leaves(pair[0]), jax.tree.leaves(pair[1])):
            np.testing.assert_array_equal(a, b, err_msg=name)
    assert out["obs0"][0].planes.shape == (4, 8, 8, 29)
    assert not np.array_equal(out["obs0"][0].planes, out["obs1"][0].planes)
    assert not np.array_equal(out["sample_other_key"], out["typed"][0])


def test_agents_of_one_architecture_share_one_program(run):
    from jaxrts.tournament.runner import _groups

    a = P.load_policy(run.run_dir).agent(deterministic=True, name="a")
    b = P.load_policy(ck.list_checkpoints(run.run_dir)[0]).agent(deterministic=True, name="b")
    assert a.kind == b.kind == "rows" and a.deterministic
    assert a.program is b.program and a.init_state is b.init_state
    groups, where = _groups([a, b])
    assert len(groups) == 1 and where == [(0, 0), (0, 1)]
    s = P.load_policy(run.run_dir).agent(deterministic=False)
    assert s.program is not a.program and not s.deterministic


def _tournament(run, out, **kw):
    from jaxrts.tournament.config import config_from_dict

    raw = {"maps": [MAP8], "games_per_matchup": 4, "max_cycles": {STEM: CYCLES},
           "agents": [{"name": "ppo", "type": "checkpoint", "path": str(run.run_dir)}, "WorkerRush"],
           "chunk_steps": CYCLES, "output_dir": str(out), "save_traces": True,
           "dedupe_deterministic": False, "alpha_sweep": [0.1, 1.0], "xla_fast_compile": True}
    raw.update(kw)
    return config_from_dict(raw, known_jax=["WorkerRush"], known_java=["WorkerRush"])


def _traces(out):
    """{game index: trace} of the ppo-vs-WorkerRush matchup."""
    d = out / "traces" / STEM
    return {g: dict(np.load(d / f"ppo_vs_WorkerRush_g{g}.npz")) for g in range(4)}


def _same(a, b):
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_checkpoint_plays_the_tournament_on_both_seats_and_greedy_repeats(run, tmp_path):
    """Four games against WorkerRush, the checkpoint on player 0 in games 0 and 2, on player 1
    in games 1 and 3; each game has its own key (seed, game identity). Greedy: the two games
    of a seat order are the same game (nothing but the key differs between them)."""
    from jaxrts.tournament.runner import RESULTS_FILE, run_tournament

    out = tmp_path / "greedy"
    recs = run_tournament(_tournament(run, out), progress=False)
    assert len(recs) == 4
    assert [(r.agent_p0, r.agent_p1) for r in sorted(recs, key=lambda r: r.game)] == [
        ("ppo", "WorkerRush"), ("WorkerRush", "ppo")] * 2
    for r in recs:
        assert r.backend == "jax" and 1 <= r.cycles <= CYCLES and r.winner in (-1, 0, 1)
    rows = list(csv.DictReader((out / RESULTS_FILE).open()))
    assert len(rows) == 4 and {row["agent_p0"] for row in rows} == {"ppo", "WorkerRush"}
    rep = json.loads((out / "report.json").read_text())
    assert rep["games_played"] == 4 and rep["overall"]["agents"] == ["ppo", "WorkerRush"]
    assert rep["agents"]["ppo"]["games"] == 4
    for name in ("standings", "head_to_head"):
        assert (out / f"{name}.png").stat().st_size > 0
    t = _traces(out)
    assert _same(t[0], t[2]) and _same(t[1], t[3])
    assert not _same(t[0], t[1])


def test_sampling_differs_across_keys(run, tmp_path):
    """Stochastic: the two games of each seat order differ (their keys differ, as between two
    seeds; WorkerRush is deterministic, so the network's samples make the difference)."""
    from jaxrts.tournament.runner import run_tournament

    out = tmp_path / "sample"
    run_tournament(_tournament(run, out, sampling="stochastic"), progress=False, report=False)
    t = _traces(out)
    assert not _same(t[0], t[2]) and not _same(t[1], t[3])


def _copy(run, tmp_path, name="copy"):
    dst = tmp_path / name
    shutil.copytree(run.run_dir, dst)
    return dst


def _state_files(ck_dir):
    return sorted(p for p in (ck_dir / ck.STATE_DIR).rglob("*") if p.is_file() and p.stat().st_size > 0)


def test_corrupt_and_truncated_checkpoints_are_refused(run, tmp_path):
    d = _copy(run, tmp_path, "flip")
    victim = max(_state_files(ck.latest(d)), key=lambda p: p.stat().st_size)
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    with pytest.raises(ck.CheckpointError, match=r"update_000000002: corrupt or incomplete files: .*"
                                                  + victim.name):
        P.load_policy(d)

    d = _copy(run, tmp_path, "cut")
    victim = max(_state_files(ck.latest(d)), key=lambda p: p.stat().st_size)
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 3])
    with pytest.raises(ck.CheckpointError, match="corrupt or incomplete files"):
        P.load_policy(d)

    d = _copy(run, tmp_path, "meta")
    meta = ck.latest(d) / ck.META_FILE
    meta.write_text(meta.read_text()[:100])
    with pytest.raises(ck.CheckpointError, match="meta.json is corrupt"):
        P.load_policy(d)
    # Without any finished checkpoint a run directory is refused, not half-read.
    d = _copy(run, tmp_path, "none")
    for c in ck.list_checkpoints(d):
        (c / ck.META_FILE).unlink()
    with pytest.raises(ck.CheckpointError, match="no finished checkpoint"):
        P.load_policy(d)


def _edit_config(run_dir, **changes):
    path = run_dir / "config.json"
    doc = json.loads(path.read_text())
    doc["config"].update(changes)
    path.write_text(json.dumps(doc))


def _edit_both(run_dir, **changes):
    """Change the run's config.json and its newest checkpoint's saved config alike."""
    _edit_config(run_dir, **changes)
    meta = ck.latest(run_dir) / ck.META_FILE
    doc = json.loads(meta.read_text())
    doc["config"].update(changes)
    meta.write_text(json.dumps(doc))


def test_incompatible_configs_are_refused(run, tmp_path):
    d = _copy(run, tmp_path, "arch")
    _edit_config(d, architecture="impala")
    with pytest.raises(ck.CheckpointError,
                       match=r"arch/config.json does not describe the run .*architecture: 'unet'"):
        P.load_policy(d)

    d = _copy(run, tmp_path, "notrain")
    (d / "config.json").write_text(json.dumps({"maps": [MAP8], "agents": []}))
    with pytest.raises(ck.CheckpointError, match=r"notrain/config.json: expected an object with a 'config'"):
        P.load_policy(d)
    assert P.checkpoint_loader(d, json.loads((d / "config.json").read_text()), True) is None

    d = _copy(run, tmp_path, "badfield")
    _edit_config(d, arch_channel=8)
    with pytest.raises(ck.CheckpointError, match=r"badfield/config.json: .*unknown field.*arch_channel"):
        P.load_policy(d)

    # A checkpoint whose saved network is not the one its config builds (both files say 16
    # channels, the arrays have 8): refused on the layout before any array is read.
    d = _copy(run, tmp_path, "layout")
    _edit_both(d, arch_channels=16)
    with pytest.raises(ck.CheckpointError, match=r"network layout differs.*actor_out.*\[3, 3, 8, 78\]"):
        P.load_policy(d)

    # The observation options are read from the config: a run that says it was trained with
    # the reserved-cell channel is rebuilt with 30 input channels, so the saved 29-channel
    # arrays are refused; filtered masks change no shape and are honoured.
    d = _copy(run, tmp_path, "obs")
    _edit_both(d, reserved_obs=True, filtered_masks=True)
    with pytest.raises(ck.CheckpointError,
                       match=r"input_proj.*\[3, 3, 29, 8\] float32 \(saved\) != \[3, 3, 30, 8\]"):
        P.load_policy(d)
    _edit_both(d, reserved_obs=False, filtered_masks=True)
    lp = P.load_policy(d)
    assert lp.env_config.filtered_masks and not lp.env_config.reserved_channel
    assert lp.obs_shape == (8, 8, 29)

    # Through the tournament: the config is refused when the agents are built, before any game.
    from jaxrts.tournament.agents import AgentError
    from jaxrts.tournament.runner import Tournament

    with pytest.raises(AgentError, match=r"agent 'bad': checkpoint .* refused: .*architecture"):
        Tournament(_tournament(run, tmp_path / "t", agents=[
            {"name": "bad", "type": "checkpoint", "path": str(tmp_path / "arch")}, "WorkerRush"]))


@pytest.mark.java
def test_checkpoint_plays_a_java_bot_in_the_java_engine(java, run, tmp_path):
    """A short Java-mode game on each seat (the JAX mirror checked against Java every 20
    cycles), written to the CSV and reported like any tournament."""
    from jaxrts.tournament.config import config_from_dict
    from jaxrts.tournament.runner import read_results, run_tournament

    raw = {"maps": [MAP8], "games_per_matchup": 2, "max_cycles": {STEM: 100},
           "agents": [{"name": "ppo", "type": "checkpoint", "path": str(run.run_dir)},
                      "java:WorkerRush"],
           "output_dir": str(tmp_path), "java_check_every": 20, "alpha_sweep": [0.1, 1.0],
           "xla_fast_compile": True}
    cfg = config_from_dict(raw, known_jax=[], known_java=["WorkerRush"])
    recs = run_tournament(cfg, progress=False)
    assert len(recs) == 2 and {r.backend for r in recs} == {"java"}
    assert {(r.agent_p0, r.agent_p1) for r in recs} == {("ppo", "WorkerRush"), ("WorkerRush", "ppo")}
    assert all(1 <= r.cycles <= 100 for r in recs)
    assert len(read_results(tmp_path / "results.csv")) == 2
    assert json.loads((tmp_path / "report.json").read_text())["games_played"] == 2

"""jaxrts as a library: pyproject.toml states ranges, requirements.lock pins a set that satisfies
them, and the wheel — maps included — installs into a fresh virtual environment outside the
repository, where it imports, loads a shipped map by name, steps games, trains one update and
runs each console entry point."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
LOCK = ROOT / "requirements.lock"
LOCKED_EXTRAS = ("test",)  # the extras the lock resolves (gpu and tournament-test are optional)


def _lock() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, sep, version = line.partition("==")
            assert sep, f"requirements.lock: {line!r} is not an exact pin"
            pins[canonicalize_name(name)] = version.strip()
    return pins


def _requirements(extras=LOCKED_EXTRAS) -> list[Requirement]:
    project = PYPROJECT["project"]
    reqs = list(project["dependencies"])
    for extra in extras:
        reqs += project["optional-dependencies"][extra]
    return [Requirement(r) for r in reqs]


def test_dependencies_are_ranges_and_the_lock_satisfies_them():
    project = PYPROJECT["project"]
    every = list(project["dependencies"]) + [r for rs in project["optional-dependencies"].values() for r in rs]
    for text in every:
        req = Requirement(text)
        assert "==" not in text and "===" not in text, f"pyproject.toml pins {text!r} exactly (use a range)"
        assert any(s.operator in (">=", ">") for s in req.specifier), f"{text!r} has no lower bound"
    assert set(project["optional-dependencies"]) >= {"gpu", "test", "tournament-test"}
    [gpu] = [Requirement(r) for r in project["optional-dependencies"]["gpu"]]
    [jax_req] = [r for r in _requirements(()) if r.name == "jax"]
    assert gpu.name == "jax" and "cuda12" in gpu.extras and gpu.specifier == jax_req.specifier
    pins = _lock()
    for req in _requirements():
        name = canonicalize_name(req.name)
        assert name in pins, f"requirements.lock lacks {req.name}"
        assert req.specifier.contains(pins[name], prereleases=True), \
            f"requirements.lock pins {req.name}=={pins[name]}, outside pyproject.toml's {req.specifier}"
    # The nightly distrax pulls unpinned is pinned in the lock.
    assert re.fullmatch(r"0\.\d+\.\d+\.dev\d{8}", pins["tfp-nightly"])


def test_listed_packages_are_the_tree():
    """pyproject.toml lists the packages (one lives outside jaxrts/): the list must be the tree's."""
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "jaxrts").rglob("__init__.py")}
    assert listed == found | {"jaxrts.maps"}
    assert PYPROJECT["tool"]["setuptools"]["package-dir"] == {"jaxrts.maps": "maps"}


SCRIPT = textwrap.dedent("""
    import jax, jax.numpy as jnp, jaxrts
    from pathlib import Path
    from jaxrts.env import game
    from jaxrts.env.batching import vmap_games
    from jaxrts.env.maps import MAPS_DIR, load_map
    from jaxrts.env.sampling import uniform_rows
    assert "site-packages" in jaxrts.__file__, jaxrts.__file__
    assert (MAPS_DIR / "README.md").is_file() and "site-packages" in str(MAPS_DIR)
    params = load_map("basesWorkers16x16A")
    assert (int(params.width), int(params.height)) == (16, 16)
    cells = params.padded_height * params.padded_width
    step = jax.jit(vmap_games(game.step, in_axes=(None, 0, 0, 0)))
    state = jax.vmap(lambda _: game.init(params))(jnp.arange(4))
    for k in jax.random.split(jax.random.PRNGKey(0), 5):
        a = jax.vmap(lambda kk: uniform_rows(kk, cells))(jax.random.split(k, 4))
        state, info = step(params, state, a, a)
    assert state.time.tolist() == [5] * 4
    print("games ok")
""")


def test_wheel_installs_and_runs_outside_the_repository(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(ROOT)],
                   check=True, env=env, cwd=tmp_path)
    [wheel] = wheels.glob("jaxrts-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, env=env)
    bindir = venv / "bin"
    subprocess.run([str(bindir / "python"), "-m", "pip", "install", "-q", "-r", str(LOCK), str(wheel)],
                   check=True, env=env, cwd=tmp_path)
    work = tmp_path / "elsewhere"
    work.mkdir()
    run = lambda *cmd: subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True,  # noqa: E731
                                      timeout=600)
    out = run(str(bindir / "python"), "-c", SCRIPT)
    assert out.returncode == 0 and "games ok" in out.stdout, out.stderr[-3000:]
    for tool in ("jaxrts-play", "jaxrts-train", "jaxrts-tournament"):
        out = run(str(bindir / tool), "--help")
        assert out.returncode == 0 and "usage" in out.stdout.lower(), (tool, out.stderr[-2000:])
    out = run(str(bindir / "jaxrts-train"), "--exp-name", "one", "--map", "basesWorkers8x8A",
              "--architecture", "unet", "--arch-channels", "8", "--opponents", "passiveAI:2",
              "--num-selfplay-envs", "2", "--num-steps", "8", "--num-minibatches", "2",
              "--total-timesteps", "32", "--max-steps", "6", "--final-eval-games", "0",
              "--xla-fast-compile")
    assert out.returncode == 0, out.stderr[-3000:]
    assert (work / "runs" / "one" / "checkpoints").is_dir() and "run directory" in out.stdout

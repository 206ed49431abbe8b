"""Session-wide test set-up: JAX's persistent compilation cache and the Java oracle fixture.

The compilation cache lives in `$JAXRTS_CACHE/jax/lru` when `JAXRTS_CACHE` is set, else in the
repository's (gitignored) `.jax_cache/lru`, so that the jitted step of each map is compiled once
across test runs, not once per run, and across the parallel test processes of `pytest -n 2`.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def jax_cache_dir() -> Path:
    base = os.environ.get("JAXRTS_CACHE")
    # `lru/`: entries written with the size limit below carry the access-time files its eviction
    # reads; a cache written without them (older checkouts used the parent folder) would make
    # every write fail with a warning.
    return (Path(base) / "jax" if base else REPO_ROOT / ".jax_cache") / "lru"


def configure_jax_cache() -> Path:
    """Point JAX's persistent compilation cache at `jax_cache_dir()`, for this process and for
    the test subprocesses (which call it too). Every writer must use the same settings: an
    entry written without the size limit has no access-time file, and then every later write
    by a process with the limit fails (its eviction scan reads each entry's access time), so
    nothing more is cached. Entries left without one (by an older checkout, or a process
    killed between the two writes) get one here."""
    import time

    import jax

    path = jax_cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    now = time.time_ns().to_bytes(8, "little")
    for entry in path.glob("*-cache"):
        atime = entry.with_name(entry.name[: -len("-cache")] + "-atime")
        if not atime.exists():
            try:
                atime.write_bytes(now)
            except OSError:
                pass
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    # A size limit turns on the cache's LRU eviction and, with it, the file lock that lets the
    # test processes of `pytest -n 2` read and write the cache at the same time.
    jax.config.update("jax_compilation_cache_max_size", 8 * 2**30)
    return path


def pytest_configure(config):
    configure_jax_cache()


@pytest.fixture(autouse=True, scope="module")
def _release_module_programs():
    """After each test file: drop JAX's in-memory caches (traced functions, compiled programs)
    and collect. With `--dist loadfile` a process runs many files one after another; what each
    file left alive (its jitted functions and their executables, and the Python objects they
    hold) made every later garbage collection walk it. In a full `-n 2` run (2026-12-15, this
    2-core machine, fresh compilation cache) the files' Python-heavy work (tracing, lowering)
    ran 3-4x slower than alone, and the suite took 1,951 s; with the caches cleared after each
    file, 1,171 s. (Freezing the survivors with `gc.freeze()` as well changed nothing measurable:
    1,220 s.) A later file that needs one of the dropped programs gets it back from the
    persistent compilation cache."""
    yield
    import gc

    import jax

    jax.clear_caches()
    gc.collect()


@pytest.fixture(scope="session")
def java():
    """The Java oracle's classes (`jaxrts.validation.oracle.java_classes()`), with the JVM
    started and Java's `System.out` silenced; skips where the oracle cannot run (no jpype1, no
    Java, or no sdist download), with the reason."""
    from jaxrts.validation.java import OracleUnavailable, start_jvm

    try:
        start_jvm()
        from jaxrts.validation import oracle

        J = oracle.java_classes()
    except OracleUnavailable as e:
        pytest.skip(f"Java oracle unavailable: {e}")
    oracle.silence_java_output(stdout=True, stderr=False)
    return J


# The costliest test files first (seconds of test time in a full `-n 2` run on 2 cores with a
# fresh compilation cache, 2026-12-15, after `_release_module_programs`): with `--dist loadfile`
# pytest-xdist hands whole files to its processes in collection order, so starting with the
# long ones keeps both processes busy to the end instead of leaving one long file running
# alone. Files not listed keep their order after these. The files of 2026-12-21 (marked ~) are
# placed by their times alone on a loaded machine, divided by about 3: estimates until the next
# full run on a quiet one.
_COSTLIEST_FIRST = (
    "tests/agents/test_bot_parity.py",  # 265 s
    "tests/train/test_learning_heads.py",  # ~200 s (one 40k-step training, 40 evaluation games)
    "tests/agents/test_mayari_maps.py",  # ~180 s (three 16x16A Java games + one compile)
    "tests/test_packaging.py",  # ~150 s (a wheel, a fresh venv, one compile outside the repo)
    "tests/train/test_guard.py",  # ~150 s
    "tests/train/test_value_heads.py",  # ~120 s
    "tests/agents/test_coac.py",  # ~100 s
    "tests/train/test_seeds_finetune.py",  # ~100 s
    "tests/agents/test_mayari.py",  # ~100 s
    "tests/train/test_policy.py",  # 174 s
    "tests/train/test_learning.py",  # 170 s
    "tests/env/test_masks.py",  # 133 s
    "tests/env/test_differential.py",  # 120 s
    "tests/env/test_game.py",  # 118 s
    "tests/nets/test_shapes.py",  # 108 s
    "tests/env/test_env.py",  # 105 s
    "tests/env/test_gym_bridge.py",  # 103 s
    "tests/agents/test_random_bots.py",  # 102 s
    "tests/env/test_wrappers.py",  # 88 s
    "tests/train/test_ppo.py",  # 86 s
    "tests/tournament/test_bot_tournament.py",  # 66 s
    "tests/tournament/test_runner.py",  # 63 s
    "tests/train/test_trainer.py",  # 55 s
    "tests/train/test_frame_stack.py",  # ~80 s
    "tests/train/test_aux.py",  # ~70 s
    "tests/agents/test_economy.py",  # ~60 s
)


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(_COSTLIEST_FIRST)}

    def key(item):
        rel = Path(str(item.fspath)).resolve().relative_to(REPO_ROOT).as_posix()
        return rank.get(rel, len(rank))

    items.sort(key=key)  # stable: each file's own order is kept

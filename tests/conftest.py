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


# The costliest test files first (seconds of wall in `-n 2` runs on 2 cores, 2026-12-15; the
# train/ figures from a run at load ~5, about twice a quiet CI's): with `--dist loadfile`
# pytest-xdist hands whole files to its processes in collection order, so starting with the
# long ones keeps both processes busy to the end instead of leaving one long file running
# alone. Files not listed keep their order after these.
_COSTLIEST_FIRST = (
    "tests/train/test_policy.py",  # 840 s at load ~5
    "tests/train/test_ppo.py",  # 620 s at load ~5
    "tests/agents/test_bot_parity.py",  # 560 s
    "tests/train/test_learning.py",  # 370 s at load ~5
    "tests/env/test_wrappers.py",  # 470 s
    "tests/env/test_gym_bridge.py",  # 250 s
    "tests/env/test_masks.py",  # 250 s
    "tests/tournament/test_java_mode.py",  # 190 CPU s
    "tests/train/test_trainer.py",  # 200 s at load ~5
    "tests/tournament/test_bot_tournament.py",  # 175 s at load ~6
    "tests/nets/test_shapes.py",  # 110 CPU s
    "tests/env/test_game.py",  # 180 s
    "tests/env/test_differential.py",  # 175 s
)


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(_COSTLIEST_FIRST)}

    def key(item):
        rel = Path(str(item.fspath)).resolve().relative_to(REPO_ROOT).as_posix()
        return rank.get(rel, len(rank))

    items.sort(key=key)  # stable: each file's own order is kept

"""Session-wide test set-up: JAX's persistent compilation cache and the Java oracle fixture.

The compilation cache lives in `$JAXRTS_CACHE/jax` when `JAXRTS_CACHE` is set, else in the
repository's (gitignored) `.jax_cache/`, so that the jitted step of each map is compiled once
across test runs, not once per run, and across the parallel test processes of `pytest -n 2`.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def jax_cache_dir() -> Path:
    base = os.environ.get("JAXRTS_CACHE")
    return Path(base) / "jax" if base else REPO_ROOT / ".jax_cache"


def pytest_configure(config):
    import jax

    path = jax_cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    # A size limit turns on the cache's LRU eviction and, with it, the file lock that lets the
    # test processes of `pytest -n 2` read and write the cache at the same time.
    jax.config.update("jax_compilation_cache_max_size", 8 * 2**30)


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

"""Getting the gym-microrts 0.6.0 Java engine and starting one JVM for the process.

The Java engine is the oracle of the tests and the baseline of the benchmarks; it is never a
dependency of training. `ensure_sdist` downloads the 0.6.0 sdist (a 6 MB tarball, no wheel
exists) with pip into a cache directory and unpacks it; `start_jvm` puts the jars on the class
path in gym's order (the engine first, so its `ai.abstraction` classes win over Coac.jar's copies)
and starts the JVM once.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

SDIST_VERSION = "0.6.0"
BOT_JARS = ("Coac.jar", "Droplet.jar", "GRojoA3N.jar", "Izanagi.jar", "MixedBot.jar",
            "TiamatBot.jar", "mayariBot.jar")


class OracleUnavailable(RuntimeError):
    """The Java oracle cannot run here (no network for the download, no Java, or no jpype1)."""


def cache_dir() -> Path:
    """`$JAXRTS_CACHE`, else `~/.cache/jaxrts`."""
    return Path(os.environ.get("JAXRTS_CACHE", Path.home() / ".cache" / "jaxrts"))


@contextlib.contextmanager
def _exclusive(lock_path: Path):
    """Hold an exclusive `flock` on `lock_path`: test processes running in parallel (pytest-xdist)
    share one cache directory, and only one of them may download and unpack the sdist."""
    with open(lock_path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def ensure_sdist(directory: Path | None = None) -> Path:
    """Return the unpacked `gym_microrts/microrts` folder of the 0.6.0 sdist, downloading it once."""
    directory = Path(directory) if directory else cache_dir()
    root = directory / f"gym-microrts-{SDIST_VERSION}" / "gym_microrts" / "microrts"
    unpacked = directory / f".gym-microrts-{SDIST_VERSION}.unpacked"  # written after the last file
    if unpacked.exists():
        return root
    directory.mkdir(parents=True, exist_ok=True)
    with _exclusive(directory / ".sdist.lock"):
        if not unpacked.exists():  # another process may have finished while this one waited
            _download_and_unpack(directory, root)
            unpacked.touch()
    return root


def _download_and_unpack(directory: Path, root: Path) -> None:
    tarball = directory / f"gym-microrts-{SDIST_VERSION}.tar.gz"
    if not tarball.exists():
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--ignore-requires-python",
               f"gym-microrts=={SDIST_VERSION}", "-d", str(directory), "-q"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0 or not tarball.exists():
            raise OracleUnavailable(
                f"could not download the gym-microrts {SDIST_VERSION} sdist from PyPI into "
                f"{directory} (is the network reachable?): {proc.stderr.strip()[-500:]}")
    with tarfile.open(tarball) as tar:
        tar.extractall(directory, filter="data")
    if not (root / "microrts.jar").exists():
        raise OracleUnavailable(f"{tarball} does not contain gym_microrts/microrts/microrts.jar")


def start_jvm() -> Path:
    """Start the JVM with the 0.6.0 jars (idempotent). Returns the microrts folder."""
    try:
        import jpype
        import jpype.imports  # noqa: F401  (enables `import rts` style imports)
    except ImportError as e:  # pragma: no cover - depends on the install
        raise OracleUnavailable("the Java oracle needs jpype1: pip install -e '.[test]'") from e
    root = ensure_sdist()
    if jpype.isJVMStarted():
        return root
    if shutil.which("java") is None and not os.environ.get("JAVA_HOME"):
        raise OracleUnavailable("the Java oracle needs a Java runtime (java not on PATH, "
                                "JAVA_HOME unset); Java 17 works")
    jpype.addClassPath(str(root / "microrts.jar"))
    for jar in BOT_JARS:
        if (root / "lib" / "bots" / jar).exists():
            jpype.addClassPath(str(root / "lib" / "bots" / jar))
    jpype.startJVM(convertStrings=False)
    from jpype.imports import registerDomain

    registerDomain("ts", alias="tests")
    return root


def sdist_maps_dir() -> Path:
    """The sdist's `maps/` folder (144 XML maps)."""
    return ensure_sdist() / "maps"

"""benchmarks/rl_env_throughput.py: the multi-device rollout it times is the single-device one run
on each device's share of the games (the same states, observations and keys come back), so its
throughput measures the same work."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

from benchmarks.rl_env_throughput import jax_device_env

REPO = Path(__file__).resolve().parents[2]

_CHECK = textwrap.dedent("""
    import jax, numpy as np
    from benchmarks.rl_env_throughput import build_rollout
    assert jax.local_device_count() == 2, jax.local_devices()
    run2, carry2, _, _ = build_rollout(8, "selfplay", "standard", 6, 0, mask_form="packed",
                                       devices=2)
    run1, _, _, _ = build_rollout(4, "selfplay", "standard", 6, 0, mask_form="packed")
    out2 = jax.device_get(jax.jit(run2)(*carry2))
    states, obs, keys = jax.device_get(carry2)
    total = 0
    for d in range(2):
        share = lambda x: np.asarray(x)[4 * d:4 * d + 4]
        out1 = jax.device_get(jax.jit(run1)(jax.tree.map(share, states),
                                            jax.tree.map(share, obs), keys[d]))
        for a, b in zip(jax.tree.leaves((out2[0], out2[1])), jax.tree.leaves((out1[0], out1[1]))):
            assert np.array_equal(share(a), b)
        assert np.array_equal(out2[2][d], out1[2])
        total += int(out1[3])
    assert int(out2[3]) == total and int(out2[4]) == 0
    print("OK")
""")


def test_two_device_rollout_is_the_one_device_rollout_on_each_share():
    proc = subprocess.run([sys.executable, "-c", _CHECK], cwd=REPO, env=jax_device_env(2),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("OK"), proc.stderr[-3000:]


def test_device_env_sets_the_host_device_count_only_when_asked():
    assert "xla_force_host_platform_device_count=3" in jax_device_env(3)["XLA_FLAGS"]
    assert "xla_force_host_platform_device_count" not in jax_device_env(1).get("XLA_FLAGS", "")

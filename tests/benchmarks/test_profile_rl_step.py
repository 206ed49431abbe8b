"""benchmarks/profile_rl_step.py: the trace's op times come back attributed to jaxrts source lines
and the engine's loops are found (a small batch: this checks the tool, not the numbers)."""

from __future__ import annotations

import pytest

from benchmarks import profile_rl_step


@pytest.mark.parametrize("opponent", ["selfplay"])
def test_profile_attributes_ops_to_source_and_finds_the_loops(opponent, capsys):
    assert profile_rl_step.main(["--envs", "8", "--opponent", opponent, "--steps", "4",
                                 "--calls", "1", "--advance", "40", "--top", "8"]) == 0
    out = capsys.readouterr().out
    assert "wall per step under the profiler" in out
    by_func = out.split("by innermost jaxrts function")[1].split("loop bodies")[0]
    # The planes and the masks are always computed, so their source lines must show up.
    assert "observation.py:_observe_standard" in by_func
    assert "masks.py:" in by_func
    loops = out.split("loop bodies")[1]
    assert "ops, wall" in loops  # at least one loop body (decode or cycle) was found

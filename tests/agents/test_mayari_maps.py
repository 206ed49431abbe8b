"""Mayari's decision parity with Java on maps beyond basesWorkers8x8A (see `test_mayari.py`, whose
`run` this file uses): three pairings on basesWorkers16x16A in CI; `slow`: the rest of 16x16A,
NoWhereToRun9x8, TwoBasesBarracks16x16, DoubleGame24x24 and chambers32x32 (on the last two,
mismatches at cycles with >= 24 units are counted apart: Java's wall-clock budget, which the port
treats as never exhausted, can run out there).
"""

from __future__ import annotations

import pytest

from tests.agents.test_mayari import OPPONENTS, run

pytestmark = [pytest.mark.java, pytest.mark.usefixtures("java")]

MAP16 = "maps/16x16/basesWorkers16x16A.xml"
NOWHERE = "maps/NoWhereToRun9x8.xml"
BARRACKS16 = "maps/16x16/TwoBasesBarracks16x16.xml"
DOUBLE24 = "maps/DoubleGame24x24.xml"
CHAMBERS32 = "maps/chambers32x32.xml"

# CI on 16x16A: three pairings; the rest is `slow`.
CI_16 = [("WorkerRush", 1), ("LightRush", 0), ("CoacAI", 0)]


@pytest.mark.parametrize("opponent,seat", CI_16)
def test_decisions_basesWorkers16x16A(opponent, seat):
    run(MAP16, opponent, seat)


@pytest.mark.slow
@pytest.mark.parametrize("opponent,seat", [(o, s) for o in OPPONENTS for s in (0, 1)
                                           if (o, s) not in CI_16])
def test_decisions_basesWorkers16x16A_rest(opponent, seat):
    run(MAP16, opponent, seat)


@pytest.mark.slow
@pytest.mark.parametrize("map_path", [NOWHERE, BARRACKS16])
@pytest.mark.parametrize("seat", [0, 1])
@pytest.mark.parametrize("opponent", OPPONENTS)
def test_decisions_other_maps(map_path, opponent, seat):
    run(map_path, opponent, seat)


@pytest.mark.slow
@pytest.mark.parametrize("map_path", [DOUBLE24, CHAMBERS32])
@pytest.mark.parametrize("seat", [0, 1])
@pytest.mark.parametrize("opponent", OPPONENTS)
def test_decisions_large_maps(map_path, opponent, seat):
    """Java's wall-clock budget can run out at cycles with >= 24 units on these maps (the port
    treats it as never exhausted): mismatches there are counted apart, not failed."""
    res = run(map_path, opponent, seat, max_units_exact=24)
    print(map_path, opponent, seat, "mismatches at >= 24 units:", len(res.mismatches))

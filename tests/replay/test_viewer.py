"""The HTML replay in a real headless Chromium (selenium + Debian's chromium-driver): what the
page's draw routine drew at fixed cycles — units, hp, resources, pending actions and hp-bar
pixels — against the states the engine re-simulates from the trace's inputs; load and step
times; the controls; a version-1 trace.

Skipped only when the `CI` variable is unset and no browser is installed (`.ci/run` installs
`chromium` and `chromium-driver`; the README's setup says how)."""

from __future__ import annotations

import json
import os
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
MAP8 = "maps/8x8/basesWorkers8x8A.xml"
STEM = "basesWorkers8x8A"
ATTACK, MOVE = 5, 1
DX, DY = (0, 1, 0, -1), (-1, 0, 1, 0)


def _need_browser():
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing.append("the selenium package")
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"CI needs {', '.join(missing)} (.ci/run installs them)")
        pytest.skip(f"no browser: {', '.join(missing)} not installed (see the README's setup)")


@pytest.fixture(scope="module")
def driver():
    _need_browser()
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    opts.binary_location = str(CHROMIUM)
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1300,1000", "--force-device-scale-factor=1"):
        opts.add_argument(a)
    d = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    yield d
    d.quit()


@pytest.fixture(scope="module")
def game(tmp_path_factory):
    """A fresh WorkerRush-vs-LightRush game through the CLI (trace + page), and the frames
    the engine re-simulates from the trace's inputs."""
    _need_browser()
    from jaxrts.replay.__main__ import main
    from jaxrts.replay.trace import load_trace, restep

    out = tmp_path_factory.mktemp("replay")
    page, npz = out / "game.html", out / "game.npz"
    assert main(["WorkerRush", "LightRush", "--map", MAP8, "--max-cycles", "400",
                 "--out", str(page), "--trace-out", str(npz), "--xla-fast-compile"]) == 0
    trace = load_trace(npz)
    return {"page": page, "trace": trace, "frames": restep(trace, fast_compile=True),
            "out": out}


def _open(driver, page):
    t0 = time.perf_counter()
    driver.get(page.resolve().as_uri())
    for _ in range(600):
        st = driver.execute_script("return [window.replay.ready, window.replay.error]")
        if st[0] or st[1]:
            break
        time.sleep(0.01)
    assert st[1] is None, st[1]
    assert st[0], "the page never became ready"
    return time.perf_counter() - t0, driver.execute_script("return window.replay.loadMs")


def _slide(driver, frame):
    """Move the slider to `frame` as a user would (value + input event); the draw it caused."""
    return driver.execute_script(
        "const s = document.getElementById('slider'); s.value = String(arguments[0]);"
        "s.dispatchEvent(new Event('input')); return window.replay.lastDraw;", int(frame))


def _engine_units(frames, f):
    alive = np.nonzero(frames["alive"][f])[0]
    return {int(s): {k: int(frames[k][f, s]) for k in
                     ("unit_type", "owner", "x", "y", "hp", "resources", "busy", "action_type",
                      "action_dir", "action_target_x", "action_target_y")} for s in alive}


def test_the_page_is_self_contained_and_loads_fast(driver, game):
    html = game["page"].read_text()
    assert not re.search(r"<(script|link|img|iframe)[^>]+(src|href)=", html)
    assert "http://" not in html and "https://" not in html
    wall, load_ms = _open(driver, game["page"])
    assert load_ms < 3000 and wall < 6  # the page's own load <= 3 s; the driver's overhead
    t = game["trace"]
    meta = driver.execute_script("return window.replay.meta")
    assert meta["agents"] == ["WorkerRush", "LightRush"] and meta["frames"] == t.cycles + 1
    side = driver.find_element("id", "side").text
    assert "WorkerRush" in side and "LightRush" in side and t.result in side


def test_drawn_units_hp_and_actions_are_the_engine_states(driver, game):
    """At fixed cycles, the draw routine drew exactly the engine's alive units (type, owner,
    cell, hp, carried resources), its players' resources and unit counts, and an arrow of the
    right kind toward the right cell for every busy unit."""
    _open(driver, game["page"])
    frames, t = game["frames"], game["trace"]
    n = t.cycles
    checked_kinds = set()
    for f in sorted({0, 1, 17, 60, 120, n // 2, n - 1, n}):
        d = _slide(driver, f)
        assert d["frame"] == f and d["cycle"] == int(frames["time"][f]) == f
        want = _engine_units(frames, f)
        got = {u["slot"]: u for u in d["units"]}
        assert set(got) == set(want), f
        for s, w in want.items():
            u = got[s]
            assert (u["type"], u["owner"], u["x"], u["y"], u["hp"], u["resources"]) == (
                w["unit_type"], w["owner"], w["x"], w["y"], w["hp"], w["resources"]), (f, s)
            assert bool(u["busy"]) == bool(w["busy"]), (f, s)
        assert d["resources"] == [int(v) for v in frames["player_resources"][f]]
        for p in (0, 1):
            assert d["counts"][p][3] == sum(w["owner"] == p for w in want.values())
        arrows = {a["slot"]: a for a in d["arrows"]}
        busy = {s for s, w in want.items() if w["busy"] and w["action_type"] != 0}
        assert set(arrows) == busy, f
        for s in busy:
            w, a = want[s], arrows[s]
            if w["action_type"] == ATTACK:
                to = [w["action_target_x"], w["action_target_y"]]
            else:
                to = [w["x"] + DX[w["action_dir"]], w["y"] + DY[w["action_dir"]]]
            assert a["to"] == to and a["from"] == [w["x"], w["y"]], (f, s)
            assert 0 <= a["progress"] <= 1
            checked_kinds.add(a["kind"])
    assert {"move", "harvest", "produce"} <= checked_kinds  # the frames show several kinds


def _pixel(driver, x, y):
    return tuple(driver.execute_script(
        "return Array.from(document.getElementById('board').getContext('2d')"
        ".getImageData(arguments[0], arguments[1], 1, 1).data.slice(0, 3));", x, y))


def test_hp_bar_pixels_follow_the_engine_hp(driver, game):
    """Canvas pixels of hp bars: the bar's hp-coloured part ends where the engine's hp says
    (damaged units found in the re-simulated states, and a full one)."""
    from jaxrts.env.render import COLORS

    _open(driver, game["page"])
    frames, t = game["frames"], game["trace"]
    max_hp = np.asarray(t.params.utt.hp)
    cs = driver.execute_script("return window.replay.cellSize")
    typ, hp = frames["unit_type"].astype(int), frames["hp"].astype(int)
    damaged = frames["alive"] & (typ != 0) & (hp < max_hp[typ]) & (hp > 0)
    picks = [tuple(np.argwhere(damaged)[i]) for i in (0, len(np.argwhere(damaged)) // 2, -1)]
    full = np.argwhere(frames["alive"][5] & (typ[5] != 0))
    picks.append((5, int(full[0][0])))
    assert np.any(damaged), "the game has no damaged unit to check"
    for f, s in picks:
        _slide(driver, f)
        x, y, h, m = int(frames["x"][f, s]), int(frames["y"][f, s]), int(hp[f, s]), int(max_hp[typ[f, s]])
        bar = driver.execute_script("return window.replay.hpBar(...arguments)", x, y, h, m)
        # The documented layout (docs/REPLAYS.md).
        assert (bar["x"], bar["y"], bar["w"]) == (x * cs + 2, y * cs + 1, cs - 4)
        assert bar["fill"] == round((cs - 4) * h / m)
        mid = bar["y"] + bar["h"] // 2
        assert _pixel(driver, bar["x"], mid) == COLORS["hp"]
        assert _pixel(driver, bar["x"] + bar["fill"] - 1, mid) == COLORS["hp"]
        if h < m:
            assert _pixel(driver, bar["x"] + bar["fill"], mid) == COLORS["hp_lost"]
            assert _pixel(driver, bar["x"] + bar["w"] - 1, mid) == COLORS["hp_lost"]


def test_step_keys_play_and_step_time(driver, game):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    _open(driver, game["page"])
    _slide(driver, 50)
    body = driver.find_element("tag name", "body")
    ActionChains(driver).send_keys_to_element(body, Keys.ARROW_RIGHT).perform()
    assert driver.execute_script("return window.replay.frame()") == 51
    ActionChains(driver).send_keys(Keys.ARROW_LEFT, Keys.ARROW_LEFT).perform()
    assert driver.execute_script("return window.replay.lastDraw.frame") == 49
    # Slider steps: each redraw well under 50 ms (the draw's own time, measured in the page).
    ms = [_slide(driver, f)["ms"] for f in range(60, 100)]
    assert max(ms) < 50, ms
    driver.find_element("id", "play").click()
    time.sleep(0.5)
    driver.find_element("id", "play").click()
    assert driver.execute_script("return window.replay.playing()") is False
    assert driver.execute_script("return window.replay.frame()") > 49


def test_a_version1_trace_opens_without_arrows(driver, game):
    """A trace as today's tournament wrote it before version 2 (post-step states only, no map,
    no inputs) opens: its map is found from the directory name, the units are drawn, no arrow."""
    from jaxrts.replay.trace import V1_UNIT_FIELDS, load_trace

    t = game["trace"]
    d = game["out"] / "v1" / "traces" / STEM
    d.mkdir(parents=True)
    old = {k: t.frames[k][1:] for k in V1_UNIT_FIELDS + ("player_resources", "time")}
    np.savez_compressed(d / "WorkerRush_vs_LightRush_g0.npz", agent_p0=t.agent_p0,
                        agent_p1=t.agent_p1, winner=t.winner, **old)
    v1 = load_trace(d / "WorkerRush_vs_LightRush_g0.npz")
    assert v1.version == 1 and v1.inputs is None and v1.cycles == t.cycles
    np.testing.assert_array_equal(v1.terrain, t.terrain)
    from jaxrts.replay.__main__ import main

    page = game["out"] / "v1.html"  # through the command, SOURCE a trace file
    assert main([str(d / "WorkerRush_vs_LightRush_g0.npz"), "--out", str(page)]) == 0
    _open(driver, page)
    assert driver.execute_script("return window.replay.meta.pending") is False
    f = 30  # frame 29 of a version-1 trace is cycle 30
    drawn = _slide(driver, f - 1)
    assert drawn["cycle"] == f and drawn["arrows"] == []
    want = _engine_units(game["frames"], f)
    assert {u["slot"]: (u["x"], u["y"], u["hp"]) for u in drawn["units"]} == {
        s: (w["x"], w["y"], w["hp"]) for s, w in want.items()}

"""Replay pages in headless Chromium: file size, load time and slider-step redraw time.

    python benchmarks/replay_viewer.py PAGE.html [PAGE.html ...] [--steps 200] [--out bench.md]

For each page (written by `python -m jaxrts.replay`): its size; the page's own load time
(`window.replay.loadMs`: base64 decode, gzip inflate, first draw) and the wall time from the
driver's `get` to `ready`; then `--steps` consecutive slider steps from the middle of the game and
as many random seeks, each driven as a user's slider input, with the draw's own time
(`lastDraw.ms`, measured in the page) and the driver's round trip per step. Needs `/usr/bin/chromium`,
`/usr/bin/chromedriver` and selenium (the README's setup).
"""

from __future__ import annotations

import argparse
import json
import random
import statistics
import sys
import time
from pathlib import Path


def _driver():
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    opts.binary_location = "/usr/bin/chromium"
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1400,1100", "--force-device-scale-factor=1"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)


def measure(d, page: Path, steps: int, seed: int = 0) -> dict:
    t0 = time.perf_counter()
    d.get(page.resolve().as_uri())
    while True:
        st = d.execute_script("return [window.replay.ready, window.replay.error]")
        if st[0] or st[1]:
            break
        time.sleep(0.005)
    wall = time.perf_counter() - t0
    if st[1]:
        raise RuntimeError(f"{page}: {st[1]}")
    meta = d.execute_script("const m = window.replay.meta; return [m.frames, m.slots, m.map,"
                            " m.agents, m.width, m.height];")
    frames = meta[0]
    slide = ("const s = document.getElementById('slider'); s.value = String(arguments[0]);"
             "s.dispatchEvent(new Event('input')); const d = window.replay.lastDraw;"
             "return [d.ms, d.units.length];")
    # From the input event to the next frame the browser paints (requestAnimationFrame after
    # the draw; includes the wait for the frame slot).
    painted = ("const done = arguments[arguments.length - 1]; const t = performance.now();"
               "const s = document.getElementById('slider'); s.value = String(arguments[0]);"
               "s.dispatchEvent(new Event('input'));"
               "requestAnimationFrame(() => done(performance.now() - t));")
    rng = random.Random(seed)
    start = frames // 2 - steps // 2
    out = {}
    for name, targets in (("step", [max(0, start) + i for i in range(steps)]),
                          ("seek", [rng.randrange(frames) for _ in range(steps)])):
        ms, rt, units = [], [], []
        for f in targets:
            t1 = time.perf_counter()
            m, n = d.execute_script(slide, f)
            rt.append((time.perf_counter() - t1) * 1e3)
            ms.append(m)
            units.append(n)
        paint = [d.execute_async_script(painted, f) for f in targets[: max(1, steps // 4)]]
        out[name] = {"draw_ms_median": statistics.median(ms), "draw_ms_max": max(ms),
                     "paint_ms_median": statistics.median(paint), "paint_ms_max": max(paint),
                     "roundtrip_ms_median": statistics.median(rt), "roundtrip_ms_max": max(rt),
                     "units_max": max(units)}
    return {"page": str(page), "bytes": page.stat().st_size, "frames": frames,
            "slots": meta[1], "map": meta[2], "agents": meta[3], "size": f"{meta[4]}x{meta[5]}",
            "load_ms": d.execute_script("return window.replay.loadMs"), "load_wall_s": wall,
            **out}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("pages", nargs="+", type=Path)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--out", type=Path, default=None, help="a markdown table here")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    d = _driver()
    try:
        rows = [measure(d, p, args.steps) for p in args.pages]
    finally:
        d.quit()
    lines = ["| game | map | cycles | file | load (page) | load (driver) | step draw median / max |"
             " seek draw median / max | step input to painted frame median / max |"
             " driver round trip per step (median / max) |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['agents'][0]} vs {r['agents'][1]} | {r['map']} ({r['size']}) | "
            f"{r['frames'] - 1:,} | {r['bytes'] / 1e6:.2f} MB | {r['load_ms']:.0f} ms | "
            f"{r['load_wall_s'] * 1e3:.0f} ms | {r['step']['draw_ms_median']:.1f} / "
            f"{r['step']['draw_ms_max']:.1f} ms | {r['seek']['draw_ms_median']:.1f} / "
            f"{r['seek']['draw_ms_max']:.1f} ms | {r['step']['paint_ms_median']:.1f} / "
            f"{r['step']['paint_ms_max']:.1f} ms | {r['step']['roundtrip_ms_median']:.1f} / "
            f"{r['step']['roundtrip_ms_max']:.1f} ms |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Tournament reports: a JSON file with every metric (overall and per map) and the plots, each as
PNG and PDF: the standings (one bar chart per metric), the head-to-head heat map, the α-Rank sweep
and the per-map win-rate table. Matplotlib runs on its Agg backend (no display needed). An
`index.html` shows the standings, the head-to-head matrix and the replays of the saved games
(`jaxrts.replay`: one self-contained page each, by default the first game of each matchup and
seat order)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np

from jaxrts.tournament import metrics as M

__all__ = ["summarise", "write_reports", "write_index", "replay_games", "PLOTS"]

PLOTS = ("standings", "head_to_head", "alpha_sweep", "per_map")
REPORT_FILE = "report.json"


def _agent_counts(records, agents) -> dict:
    out = {a: {"games": 0, "wins": 0, "draws": 0, "losses": 0} for a in agents}
    for r in records:
        for seat, name in ((0, r.agent_p0), (1, r.agent_p1)):
            if name not in out:
                continue
            c = out[name]
            c["games"] += 1
            if r.winner < 0:
                c["draws"] += 1
            elif r.winner == seat:
                c["wins"] += 1
            else:
                c["losses"] += 1
    return out


def _metrics_or_reason(W, agents, cfg) -> dict:
    try:
        return M.all_metrics(W, agents, alpha=cfg.alpha, m=cfg.m, alphas=cfg.alpha_sweep)
    except ValueError as e:
        return {"agents": list(agents), "incomplete": str(e),
                "win_rate_matrix": [[None if np.isnan(v) else float(v) for v in row]
                                    for row in W]}


def summarise(config, records) -> dict:
    """The report as a JSON-ready dict: per-agent game counts, overall and per-map metrics."""
    from jaxrts.tournament.config import map_stem
    from jaxrts.tournament.runner import schedule

    agents = config.agent_names
    W, n = M.win_rate_matrix(records, agents)
    per_map = {}
    for m in config.maps:
        stem = map_stem(m)
        Wm, nm = M.win_rate_matrix(records, agents, stem)
        per_map[stem] = {"games": nm.tolist(), **_metrics_or_reason(Wm, agents, config),
                         "cycles": config.cycles_for(m)}
    cyc = [r.cycles for r in records]
    return {
        "name": config.name,
        "config": config.to_dict(),
        "games_played": len(records),
        "games_scheduled": len(schedule(config)),
        "mean_cycles": float(np.mean(cyc)) if cyc else None,
        "agents": _agent_counts(records, agents),
        "overall": {"games": n.tolist(), **_metrics_or_reason(W, agents, config)},
        "per_map": per_map,
    }


def _save(fig, out: Path, stem: str) -> list[str]:
    paths = []
    for ext in ("png", "pdf"):
        p = out / f"{stem}.{ext}"
        fig.savefig(p, bbox_inches="tight", dpi=120 if ext == "png" else None)
        paths.append(str(p))
    return paths


def _standings(plt, summary, out):
    o = summary["overall"]
    agents = o["agents"]
    panels = [("Win rate", o["overall_win_rate"], True),
              ("Nash score", o["nash"]["scores"], True),
              (f"α-Rank π (α={o['alpharank']['alpha']:g}, m={o['alpharank']['m']})",
               o["alpharank"]["pi"], True),
              ("Copeland", o["copeland"], True),
              ("Average regret (lower is better)", o["regret"]["average"], False),
              ("Worst-case regret (lower is better)", o["regret"]["worst"], False)]
    fig, axes = plt.subplots(2, 3, figsize=(15, 4 + 0.25 * len(agents)))
    for ax, (title, vals, higher) in zip(axes.flat, panels):
        vals = np.asarray(vals, float)
        order = np.argsort(-vals if higher else vals, kind="stable")
        ax.barh(range(len(order)), vals[order], color="tab:blue" if higher else "tab:red")
        ax.set_yticks(range(len(order)), [agents[i] for i in order])
        ax.invert_yaxis()
        ax.set_title(title, fontsize=10)
        ax.axvline(0, color="k", lw=0.5)
    fig.suptitle(f"{summary['name']}: standings over {summary['games_played']} games")
    fig.tight_layout()
    return fig


def _head_to_head(plt, summary, out):
    o = summary["overall"]
    agents = o["agents"]
    W = np.array([[np.nan if v is None else v for v in row] for row in o["win_rate_matrix"]])
    n = len(agents)
    fig, ax = plt.subplots(figsize=(1.2 + 0.7 * n, 1 + 0.6 * n))
    im = ax.imshow(W, cmap="RdBu", vmin=0, vmax=1)
    ax.set_xticks(range(n), agents, rotation=45, ha="right")
    ax.set_yticks(range(n), agents)
    for i in range(n):
        for j in range(n):
            if i != j and np.isfinite(W[i, j]):
                ax.text(j, i, f"{W[i, j]:.2f}", ha="center", va="center", fontsize=8,
                        color="white" if abs(W[i, j] - 0.5) > 0.3 else "black")
    ax.set_xlabel("opponent")
    ax.set_ylabel("agent (row's win rate)")
    fig.colorbar(im, ax=ax, fraction=0.046)
    ax.set_title("Head-to-head win rate (draw = ½)")
    fig.tight_layout()
    return fig


def _alpha_sweep(plt, summary, out):
    o = summary["overall"]
    sw = o["alpharank_sweep"]
    alphas = np.asarray(sw["alphas"], float)
    pi = np.array([[np.nan if v is None else v for v in row] for row in sw["pi"]])
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, a in enumerate(o["agents"]):
        ax.plot(alphas, pi[:, k], marker=".", label=a)
    if np.all(alphas > 0):
        ax.set_xscale("log")
    ax.set_xlabel("α (selection intensity)")
    ax.set_ylabel("stationary mass π")
    ax.set_title(f"α-Rank sweep (m = {sw['m']})")
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return fig


def _per_map(plt, summary, out):
    agents = summary["overall"]["agents"]
    maps = list(summary["per_map"])
    cells, cols = [], maps + ["overall"]
    for k, a in enumerate(agents):
        row = []
        for m in maps:
            wr = summary["per_map"][m].get("overall_win_rate")
            row.append("—" if wr is None else f"{wr[k]:.2f}")
        wr = summary["overall"].get("overall_win_rate")
        row.append("—" if wr is None else f"{wr[k]:.2f}")
        cells.append(row)
    fig, ax = plt.subplots(figsize=(2 + 1.6 * len(cols), 0.8 + 0.35 * len(agents)))
    ax.axis("off")
    t = ax.table(cellText=cells, rowLabels=agents, colLabels=cols, loc="center")
    t.auto_set_font_size(False)
    t.set_fontsize(8)
    t.scale(1, 1.3)
    ax.set_title("Win rate per map", fontsize=10)
    fig.tight_layout()
    return fig


def write_reports(config, records, out_dir, plots: Sequence[str] = PLOTS,
                  all_replays: bool = False) -> dict:
    """Write `report.json`, the plots (PNG + PDF) and `index.html` (with the replays of the
    saved games, see `write_index`) into `out_dir`; returns the file paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(config, records)
    (out / REPORT_FILE).write_text(json.dumps(summary, indent=2) + "\n")
    files = {"report": str(out / REPORT_FILE)}
    if "incomplete" in summary["overall"]:
        files["plots_skipped"] = summary["overall"]["incomplete"]
    else:
        makers = {"standings": _standings, "head_to_head": _head_to_head,
                  "alpha_sweep": _alpha_sweep, "per_map": _per_map}
        for name in plots:
            fig = makers[name](plt, summary, out)
            files[name] = _save(fig, out, name)
            plt.close(fig)
    files.update(write_index(summary, records, out, all_replays=all_replays))
    return files


# ------------------------------------------------------------------------------------------------
# index.html: standings, head-to-head, replays

INDEX_FILE = "index.html"
REPLAY_DIR = "replays"


def replay_games(records, out_dir, all_games: bool = False) -> list:
    """The records whose trace is saved under `out_dir/traces`, in schedule order: every one
    with `all_games`, else the first game of each map, matchup and seat order."""
    from jaxrts.tournament.runner import trace_path

    seen, out = set(), []
    for r in sorted(records, key=lambda r: (r.map, r.agent_a, r.agent_b, r.game)):
        k = (r.map, r.agent_a, r.agent_b, r.agent_p0)
        if (not all_games and k in seen) or not trace_path(out_dir, r).exists():
            continue
        seen.add(k)
        out.append(r)
    return out


def _fmt(v, digits=2):
    return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{digits}f}"


def write_index(summary: dict, records, out_dir, all_replays: bool = False) -> dict:
    """`index.html` in `out_dir`: the standings, the head-to-head matrix, the per-map win
    rates, the plots, and one self-contained replay page per saved game chosen by
    `replay_games` (written to `replays/<map>/<game>.html`). Returns the paths."""
    import html as H

    from jaxrts.replay.trace import load_trace
    from jaxrts.replay.viewer import write_html
    from jaxrts.tournament.runner import trace_path

    out = Path(out_dir)
    e = H.escape
    o = summary["overall"]
    agents = o["agents"]
    counts = summary["agents"]
    cols = [("win rate", o.get("overall_win_rate")), ("Nash", (o.get("nash") or {}).get("scores")),
            ("α-Rank π", (o.get("alpharank") or {}).get("pi")), ("Copeland", o.get("copeland")),
            ("avg regret", (o.get("regret") or {}).get("average"))]
    order = list(range(len(agents)))
    if o.get("overall_win_rate") is not None:
        order.sort(key=lambda i: -o["overall_win_rate"][i])
    rows = []
    for rank, i in enumerate(order, 1):
        a, c = agents[i], counts[agents[i]]
        cells = "".join(f"<td>{_fmt(v[i] if v is not None else None, 3)}</td>" for _, v in cols)
        rows.append(f"<tr><td>{rank}</td><td>{e(a)}</td><td>{c['games']}</td><td>{c['wins']}"
                    f"</td><td>{c['draws']}</td><td>{c['losses']}</td>{cells}</tr>")
    standings = ("<table><tr><th>#</th><th>agent</th><th>games</th><th>won</th><th>drawn</th>"
                 "<th>lost</th>" + "".join(f"<th>{e(n)}</th>" for n, _ in cols) + "</tr>"
                 + "".join(rows) + "</table>")
    W = o["win_rate_matrix"]
    h2h = ["<table class='m'><tr><th>row vs column</th>"
           + "".join(f"<th>{e(a)}</th>" for a in agents) + "</tr>"]
    for i, a in enumerate(agents):
        tds = []
        for j in range(len(agents)):
            v = W[i][j] if i != j else None
            if v is None or (isinstance(v, float) and not np.isfinite(v)):
                tds.append("<td class='n'>—</td>")
            else:
                r, b = int(255 * (1 - v)), int(255 * v)
                tds.append(f"<td style='background:rgb({r},70,{b})'>{v:.2f}</td>")
        h2h.append(f"<tr><th>{e(a)}</th>{''.join(tds)}</tr>")
    h2h.append("</table>")
    maps = list(summary["per_map"])
    per_map = ["<table><tr><th>agent</th>" + "".join(f"<th>{e(m)}</th>" for m in maps) + "</tr>"]
    for k, a in enumerate(agents):
        vals = [(summary["per_map"][m].get("overall_win_rate") or [None] * len(agents))[k]
                for m in maps]
        per_map.append(f"<tr><td>{e(a)}</td>" + "".join(f"<td>{_fmt(v)}</td>" for v in vals)
                       + "</tr>")
    per_map.append("</table>")
    files = {"index": str(out / INDEX_FILE), "replays": []}
    items = []
    for r in replay_games(records, out, all_replays):
        page = out / REPLAY_DIR / r.map / (trace_path(out, r).stem + ".html")
        write_html(load_trace(trace_path(out, r)), page,
                   title=f"{r.agent_p0} vs {r.agent_p1} on {r.map} (game {r.game})")
        files["replays"].append(str(page))
        res = "draw" if r.winner < 0 else f"{r.winner_agent} won"
        items.append(f"<li><a href='{e(page.relative_to(out).as_posix())}'>{e(r.map)}: "
                     f"{e(r.agent_p0)} (P0) vs {e(r.agent_p1)} (P1), game {r.game}</a> — {e(res)}"
                     f" in {r.cycles} cycles</li>")
    which = "every saved game" if all_replays else "the first saved game of each matchup and seat order"
    replays = (f"<p>{len(items)} replays ({which}).</p><ul>" + "".join(items) + "</ul>"
               if items else "<p>No replays: run the tournament with <code>save_traces</code>.</p>")
    plots = "".join(f"<img src='{p}.png' alt='{p}'>" for p in PLOTS if (out / f"{p}.png").exists())
    note = (f"<p class='n'>Metrics incomplete: {e(o['incomplete'])}</p>" if "incomplete" in o
            else "")
    page = f"""<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">
<title>{e(summary['name'])}: tournament</title><style>
body{{font:14px system-ui,sans-serif;margin:16px;color:#222}} table{{border-collapse:collapse;margin:6px 0 16px}}
td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}} th{{background:#f2f2f2}}
table.m td{{color:#fff;text-align:center}} .n{{color:#888}} img{{max-width:48%;margin:4px}}
</style></head><body>
<h1>{e(summary['name'])}</h1>
<p>{summary['games_played']} of {summary['games_scheduled']} games played; mean length
{_fmt(summary['mean_cycles'], 0)} cycles. Report data: <a href="{REPORT_FILE}">{REPORT_FILE}</a>.</p>
{note}<h2>Standings</h2>{standings}
<h2>Head-to-head win rate (row's, draw = ½)</h2>{''.join(h2h)}
<h2>Win rate per map</h2>{''.join(per_map)}
<h2>Replays</h2>{replays}
<h2>Plots</h2>{plots or "<p class='n'>none</p>"}
</body></html>
"""
    (out / INDEX_FILE).write_text(page, encoding="utf-8")
    return files

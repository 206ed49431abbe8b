"""The learning curve of a training run: win rate against each opponent vs environment steps.

Reads a run directory written by `python -m jaxrts.train.trainer` (its `history.json`: one
record per compiled chunk, with the training win rate per opponent group, `win_rate/<bot>`,
and, at evaluation points, the evaluation win rate `eval/<bot>`; and its `final_eval.json`)
and writes `<out>.csv` (one row per record) and `<out>.png` / `<out>.pdf` (training win rate
as thin lines, evaluation win rates as markers, the final evaluation as a star at the last step).

    python -m experiments.learning_curve runs/small --out docs/learning_curve

The figure committed under `docs/` is the README job's (see README, "Training").
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from jaxrts.train.trainer import FINAL_EVAL_FILE, HISTORY_FILE


class RunDirError(ValueError):
    """A run directory without a readable history; the message names the file."""


def read_run(run_dir: str | Path) -> tuple[list[dict], dict | None]:
    """`(history, final_eval)` of a run directory; a missing or corrupt history is an error."""
    run_dir = Path(run_dir)
    path = run_dir / HISTORY_FILE
    if not path.is_file():
        raise RunDirError(f"{path}: no such file (is {run_dir} a trainer run directory?)")
    try:
        history = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise RunDirError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(history, list) or not all(isinstance(h, dict) and "step" in h for h in history):
        raise RunDirError(f"{path}: expected a list of records with a 'step' field")
    final_path = run_dir / FINAL_EVAL_FILE
    final = json.loads(final_path.read_text()) if final_path.is_file() else None
    return history, final


def curve_table(history: list[dict]) -> tuple[list[str], list[list]]:
    """Columns `step` then every `win_rate/*` and `eval/*` key (sorted), one row per record;
    empty cells where a record lacks the key (no episode ended, no evaluation due)."""
    keys = sorted({k for h in history for k in h if k.startswith(("win_rate/", "eval/"))})
    rows = [[h["step"]] + [h.get(k, "") for k in keys] for h in history]
    return ["step"] + keys, rows


def write_curve(run_dir: str | Path, out: str | Path, title: str | None = None) -> list[Path]:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    history, final = read_run(run_dir)
    header, rows = curve_table(history)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    csv_path = out.with_suffix(".csv")
    with csv_path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
    bots = sorted({k.split("/", 1)[1] for k in header[1:]})
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, bot in enumerate(bots):
        color = f"C{i}"
        train = [(h["step"], h[f"win_rate/{bot}"]) for h in history if f"win_rate/{bot}" in h]
        if train:
            ax.plot(*zip(*train), color=color, lw=1, alpha=0.6, label=f"{bot} (training episodes)")
        ev = [(h["step"], h[f"eval/{bot}"]) for h in history if f"eval/{bot}" in h]
        if ev:
            ax.plot(*zip(*ev), "o-", color=color, ms=4, label=f"{bot} (evaluation)")
        if final and bot in final and history:
            r = final[bot]
            ax.plot([history[-1]["step"]], [r["wins"] / r["games"]], "*", color=color, ms=12,
                    label=f"{bot} final ({r['wins']}/{r['games']})")
    ax.set_xlabel("environment steps (learner)")
    ax.set_ylabel("win rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title(title or Path(run_dir).name)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    paths = [csv_path]
    for ext in (".png", ".pdf"):
        p = out.with_suffix(ext)
        fig.savefig(p, dpi=120)
        paths.append(p)
    plt.close(fig)
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--out", default=None, help="output path without extension (default: <run_dir>/learning_curve)")
    ap.add_argument("--title", default=None)
    args = ap.parse_args(argv)
    out = args.out or str(Path(args.run_dir) / "learning_curve")
    try:
        paths = write_curve(args.run_dir, out, args.title)
    except RunDirError as err:
        print(f"learning_curve: {err}", file=sys.stderr)
        return 2
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Host-side logging of a run: TensorBoard event files and a one-line console progress report.

The compiled chunk returns per-update metrics (losses, entropy, approx-KL, clip fraction,
explained variance, schedules) and per-group episode sums (episodes, wins, draws, returns, raw
reward components, lengths). `summarize` turns a chunk's metrics into scalars — rates per group
are computed over the chunk's finished episodes — and `RunLogger` writes them with the SPS.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from jaxrts.env.rewards import COMPONENT_NAMES

LOSS_KEYS = ("loss", "pg_loss", "v_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm",
             "explained_variance", "ent_coef", "learning_rate",
             # decomposed value heads and PopArt (jaxrts.train.values)
             "v_loss_sparse", "v_loss_cost", "explained_variance_sparse", "explained_variance_cost",
             "popart_rescale_error")


def summarize(metrics: dict, group_names: list[str]) -> dict[str, float]:
    """Scalars of one chunk (metrics stacked over its updates; per-group arrays (n, K))."""
    out = {f"losses/{k}": float(np.mean(np.asarray(metrics[k]))) for k in LOSS_KEYS if k in metrics}
    # The auxiliary losses' terms (`aux.add_losses`: aux_ownership, aux_unit_count, ...).
    out.update({f"losses/{k}": float(np.mean(np.asarray(v))) for k, v in metrics.items()
                if k.startswith("aux_")})
    episodes = np.asarray(metrics["episodes"]).sum(0)
    wins = np.asarray(metrics["wins"]).sum(0)
    draws = np.asarray(metrics["draws"]).sum(0)
    rets = np.asarray(metrics["return_sum"]).sum(0)
    lens = np.asarray(metrics["length_sum"]).sum(0)
    raw = np.asarray(metrics["raw_return_sum"]).sum(0)  # (K, 9)
    total = episodes.sum()
    out["charts/episodes"] = float(total)
    if total > 0:
        out["charts/episodic_return"] = float(rets.sum() / total)
        out["charts/episodic_length"] = float(lens.sum() / total)
        for c, name in enumerate(COMPONENT_NAMES):
            out[f"returns/{name}"] = float(raw[:, c].sum() / total)
    for k, name in enumerate(group_names):
        if episodes[k] > 0:
            out[f"win_rate/{name}"] = float(wins[k] / episodes[k])
            out[f"draw_rate/{name}"] = float(draws[k] / episodes[k])
    return out


class RunLogger:
    """TensorBoard writer (tensorboardX) + console line. `log(step, scalars)` at env step `step`."""

    def __init__(self, run_dir: str | Path, total_steps: int, enabled: bool = True, stream=sys.stdout):
        self.total_steps = total_steps
        self.stream = stream
        self.writer = None
        if enabled:
            from tensorboardX import SummaryWriter  # noqa: PLC0415

            self.writer = SummaryWriter(str(Path(run_dir) / "tb"))
        self._t0 = time.time()
        self._last = (self._t0, None)

    def log(self, step: int, scalars: dict[str, float], sps_steps: int | None = None, elapsed: float | None = None):
        if sps_steps is not None and elapsed:
            scalars = dict(scalars, **{"charts/SPS": sps_steps / elapsed})
        if self.writer is not None:
            for k, v in scalars.items():
                self.writer.add_scalar(k, v, step)
            self.writer.flush()
        if self.stream is not None:
            self.stream.write(self.progress_line(step, scalars) + "\n")
            self.stream.flush()

    def progress_line(self, step: int, scalars: dict[str, float]) -> str:
        frac = min(step / max(self.total_steps, 1), 1.0)
        bar = "#" * int(frac * 20) + "." * (20 - int(frac * 20))
        sps = scalars.get("charts/SPS")
        eta = (self.total_steps - step) / sps if sps else float("nan")
        wr = " ".join(f"{k.split('/', 1)[1]}={v:.2f}" for k, v in scalars.items() if k.startswith(("win_rate/", "eval/")))
        sps_s = f"{sps:,.0f}" if sps else "-"
        return (f"[{bar}] {step:,}/{self.total_steps:,} SPS {sps_s} ETA {_fmt(eta)} "
                f"loss {scalars.get('losses/loss', float('nan')):.3f} "
                f"ent {scalars.get('losses/entropy', float('nan')):.2f} {wr}")

    def close(self):
        if self.writer is not None:
            self.writer.close()


def _fmt(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "-"
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}"

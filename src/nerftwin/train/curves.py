"""Training curves (003 Figs. 14–15): loss and PSNR against step and against time, as one PNG."""

from __future__ import annotations

import json
import os
from pathlib import Path

from nerftwin.io.atomic import atomic_path


def read_log(path: str | os.PathLike[str]) -> list[dict]:
    """The records of a ``train_log.jsonl`` (torn or malformed lines are skipped)."""
    path = Path(path)
    if not path.is_file():
        return []
    records = []
    for line in path.read_text().splitlines():
        try:
            record = json.loads(line)
        except ValueError:
            continue
        if isinstance(record, dict) and "step" in record:
            records.append(record)
    return records


def plot_curves(log: str | os.PathLike[str], out: str | os.PathLike[str]) -> Path | None:
    """Plot a 2×2 grid (loss / PSNR × step / time) from ``log`` into ``out``; None for an empty log."""
    records = read_log(log)
    if not records:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in records]
    times = [r.get("time", float("nan")) for r in records]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), constrained_layout=True)
    for col, (x, xlabel) in enumerate(((steps, "step"), (times, "time (s)"))):
        axes[0, col].plot(x, [r["loss"] for r in records], lw=1)
        axes[0, col].set_yscale("log")
        axes[0, col].set_ylabel("training loss (Σ MSE of the renderings)")
        axes[1, col].plot(x, [r["psnr"] for r in records], lw=1, color="tab:orange")
        axes[1, col].set_ylabel("training PSNR (dB)")
        for row in range(2):
            axes[row, col].set_xlabel(xlabel)
            axes[row, col].grid(alpha=0.3)
    fig.suptitle(f"training: {steps[-1]} steps, {times[-1]:.0f} s, last PSNR {records[-1]['psnr']:.2f} dB")
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    return out

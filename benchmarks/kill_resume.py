"""`nerftwin train` with its defaults, killed with SIGKILL after a few minutes, then `--resume`: how old the checkpoint
left behind was at the kill, how many steps were lost, and whether the resumed run says from which step; prints JSON.

Goal (issue 28): killed after 3 minutes, the run resumes from a checkpoint at most 2 minutes old
(``--checkpoint-minutes`` defaults to 2) and says so ("resumed from checkpoint.pt at step N").

Usage: python benchmarks/kill_resume.py [--kill-after 180] [--size 100] [--views 48] [--scene tabletop]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from nerftwin.synthetic import write_synthetic
from nerftwin.train.checkpoint import load_checkpoint
from table import recorded


def nerftwin(*args: str) -> list[str]:
    return [sys.executable, "-m", "nerftwin", *args]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--kill-after", type=float, default=180.0, help="seconds after the start")
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--views", type=int, default=48)
    parser.add_argument("--scene", default="tabletop")
    parser.add_argument("--extra-steps", type=int, default=20, help="steps the resumed run trains")
    parser.add_argument("--record", action="store_true", help="replace this script's row of the table")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="nerftwin-kill-") as tmp:
        data, run = Path(tmp) / "data", Path(tmp) / "run"
        write_synthetic(args.scene, data, size=args.size, views=args.views)
        start = time.time()
        proc = subprocess.Popen(
            nerftwin("train", str(data), "-o", str(run)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=os.environ | {"COLUMNS": "120"},
        )
        writes: list[float] = []  # when checkpoint.pt changed, polled every 0.2 s
        while time.time() - start < args.kill_after:
            time.sleep(0.2)
            try:
                mtime = (run / "checkpoint.pt").stat().st_mtime
            except OSError:
                continue
            if not writes or mtime != writes[-1]:
                writes.append(mtime)
        killed_at = time.time()
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        log = [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines() if line.strip()]
        ckpt = load_checkpoint(run)
        written = (run / "checkpoint.pt").stat().st_mtime
        last = log[-1]
        resumed = subprocess.run(
            nerftwin("train", str(data), "-o", str(run), "--resume", "--max-steps", str(ckpt.step + args.extra_steps)),
            capture_output=True,
            text=True,
            env=os.environ | {"COLUMNS": "200"},
        )
        said = " ".join((resumed.stdout + resumed.stderr).split())
        age = killed_at - written
        report = {
            "script": "kill_resume.py",
            "scene": f"{args.scene} {args.size}² × {args.views} views",
            "killed_after_s": round(killed_at - start, 1),
            "checkpoint_step": ckpt.step,
            "last_logged_step": last["step"],
            "steps_lost": last["step"] - ckpt.step,
            "checkpoint_age_at_kill_s": round(age, 1),
            "resume_exit_code": resumed.returncode,
            "checkpoint_writes_s": [round(w - start, 1) for w in writes],
            "longest_gap_between_checkpoints_s": round(max(np.diff([start, *writes, killed_at])), 1),
            "resume_says_step": f"resumed from checkpoint.pt at step {ckpt.step:,}" in said,
            "resume_said": (re.findall(r"resumed from \S+ at step [\d,]+ \([^)]*\)", said) or [said[-300:]])[0],
            "goal": "checkpoint_age_at_kill_s <= 120 and the resumed run names the step",
            "note": "the first gap runs from the start of the command (imports, data loading) to the first write",
        }
        report["passed"] = bool(age <= 120 and report["resume_says_step"] and resumed.returncode == 0)
    print(json.dumps(report, indent=1))
    figure = (
        f"{report['scene']}: checkpoints written at {', '.join(f'{t:.0f}' for t in report['checkpoint_writes_s'])} s "
        f"(step {report['checkpoint_step']} the last), killed at {report['killed_after_s']:.0f} s: checkpoint "
        f"**{report['checkpoint_age_at_kill_s']:.0f} s old**, {report['steps_lost']} steps lost; `--resume` printed "
        f'"{report["resume_said"]}"' + (" ✓" if report["passed"] else " ✗")
    )
    goal = "`train` (defaults) killed by SIGKILL after 3 min resumes from a checkpoint ≤ 2 min old, naming its step"
    recorded(args, "kill_resume", "`kill_resume.py`", goal, figure)


if __name__ == "__main__":
    main()

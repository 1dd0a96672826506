"""Fuzz nerftwin's parsers (PLY, transforms.json, COLMAP text, pose CSV) with hypothesis and print JSON.

For each parser: examples run, failures (any exception other than NerftwinError, or an example
slower than the deadline), the slowest example and the seconds taken. The strategies are the test
suite's (``tests/helpers/fuzz_targets.py``); the suite runs 150 examples each, this 2,000.

    python benchmarks/fuzz_parsers.py [--examples 2000] [--deadline-ms 10000] [--seed 0] [--record]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "helpers"))

from table import add_record_option, recorded, row_id, span, tick  # noqa: E402

PARSERS = {"ply": "PLY", "transforms": "transforms.json", "colmap_text": "COLMAP text", "pose_csv": "pose CSV"}
"""Parser name → what the table calls it."""
ROWS = {"fuzz_parsers": {"parsers": tuple(sorted(PARSERS))}}
"""Row id → the configuration it measured (the examples, deadline and seed are part of its goal and figure)."""


def figure_text(result: dict) -> str:
    """The table's figure: the parsers, examples run, failures, seconds per parser and the slowest example."""
    parsers = result["parsers"]
    runs = sorted({p["examples_run"] for p in parsers})
    each = f"{runs[0]} each" if len(runs) == 1 else ", ".join(f"{p['parser']} {p['examples_run']}" for p in parsers)
    seconds = span([p["seconds"] for p in parsers], "{:.0f}".format, "–")
    return (
        f"{', '.join(PARSERS.get(p['parser'], p['parser']) for p in parsers)}: {each}, "
        f"{result['total_failures']} failures ({seconds} s per parser; slowest example "
        f"{max(p['slowest_example_s'] for p in parsers):.2f} s){tick(result['total_failures'] == 0)}"
    )


def fuzz(name: str, examples: int, deadline_ms: int, seed: int) -> dict:
    from fuzz_targets import TARGETS, run_target
    from hypothesis import HealthCheck, given, settings
    from hypothesis import seed as hseed

    stats = {"examples_run": 0, "slowest_example_s": 0.0}

    @hseed(seed)
    @settings(max_examples=examples, deadline=deadline_ms, database=None, suppress_health_check=list(HealthCheck))
    @given(TARGETS[name][0])
    def check(value: object) -> None:
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run_target(name, value)
        stats["examples_run"] += 1
        stats["slowest_example_s"] = max(stats["slowest_example_s"], time.perf_counter() - start)

    start = time.perf_counter()
    failures = []
    try:
        check()
    except Exception as exc:  # hypothesis re-raises the (shrunk) failing example's exception
        failures.append(f"{type(exc).__name__}: {str(exc)[:300]}")
    return {
        "parser": name,
        **stats,
        "slowest_example_s": round(stats["slowest_example_s"], 3),
        "failures": len(failures),
        "failure_messages": failures,
        "seconds": round(time.perf_counter() - start, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=2000)
    parser.add_argument("--deadline-ms", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--parsers", default=",".join(PARSERS))
    add_record_option(parser)
    args = parser.parse_args()
    results = [fuzz(name, args.examples, args.deadline_ms, args.seed) for name in args.parsers.split(",")]
    result = {
        "benchmark": "fuzz_parsers",
        "examples_per_parser": args.examples,
        "deadline_ms": args.deadline_ms,
        "load_average_1min": round(os.getloadavg()[0], 1),
        "parsers": results,
        "total_failures": sum(r["failures"] for r in results),
    }
    print(json.dumps(result, indent=2))
    row = row_id("fuzz_parsers", {"parsers": tuple(sorted(args.parsers.split(",")))}, ROWS)
    goal = f"{args.examples:,} examples per parser: only `NerftwinError` escapes"
    recorded(args, row, "`fuzz_parsers.py`", goal, figure_text(result))


if __name__ == "__main__":
    main()

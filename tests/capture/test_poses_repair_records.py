"""The repair's records (issue 24) without COLMAP: attempt phrases and JSON, the verdicts, the --mapper option."""

from pathlib import Path

import pytest

from nerftwin.capture.repair import REPAIR_ORDER, Attempt, RepairResult, first_attempt
from nerftwin.capture.sfm import MAPPERS, SfmConfig, SfmResult, check_config, resolve_mapper
from nerftwin.capture.verify import Check, Verification
from nerftwin.errors import InputError


def _attempt(name: str, verdict: str, failed: list[str] | None = None, message: str = "") -> Attempt:
    return Attempt(name, "sequential", "incremental", verdict, failed or [], 1.23456, 0.5, [40], message)


def test_attempt_phrase_and_record():
    assert (
        _attempt("first", "failed", ["path_rotation", "plane_side"]).phrase()
        == "first: failed (path_rotation, plane_side)"
    )
    assert (
        _attempt("global", "failed", message="registered only 2 of 40 images").phrase()
        == "global: failed (registered only 2 of 40 images)"
    )
    assert _attempt("sequential", "ok").phrase() == "sequential: ok"
    record = Attempt(
        "initial_pair", "sequential", "incremental", "ok", [], 1.23456, 0.5, [40], "", {"init_pair": ["a.png", "b.png"]}
    ).to_json()
    assert record == {
        "name": "initial_pair",
        "matcher": "sequential",
        "mapper": "incremental",
        "verdict": "ok",
        "failed_checks": [],
        "seconds": 1.235,
        "map_s": 0.5,
        "model_sizes": [40],
        "message": "",
        "init_pair": ["a.png", "b.png"],
    }


def test_repair_result_verdicts():
    first, kept = _attempt("first", "failed", ["path_rotation"]), _attempt("sequential", "ok")
    repaired = RepairResult(kept, [first, kept], [{"name": "verified_loops", "reason": "why"}])
    assert repaired.repaired and repaired.verified and repaired.seconds() == pytest.approx(1.23456)
    record = repaired.to_json()
    assert record["attempt"] == "sequential" and record["order"] == ["first", *REPAIR_ORDER]
    assert [a["name"] for a in record["attempts"]] == ["first", "sequential"] and record["skipped"][0][
        "reason"
    ] == "why"
    only = _attempt("first", "ok")
    alone = RepairResult(only, [only])
    assert not alone.repaired and alone.verified and alone.seconds() == 0
    none = RepairResult(first, [first, _attempt("sequential", "failed", ["plane_side"])])
    assert not none.verified and not none.repaired and none.to_json()["attempt"] is None


def test_first_attempt_names_what_ran():
    check = Check("path_rotation", False, 180.0, 30.0, ["images/a.png"], "2 jump(s)")
    verification = Verification("failed", ["path_rotation: 2 jump(s)"], [check], seconds=0.25)
    result = SfmResult(
        Path("m"),
        Path("d.db"),
        [3, 40],
        40,
        "sequential",
        "cpu",
        500.0,
        {"extract": 1.0, "match": 2.0, "map": 3.0},
        mapper="global",
        loop_detection=True,
    )
    first = first_attempt(result, verification)
    assert (first.name, first.matcher, first.mapper, first.verdict) == ("first", "sequential+loops", "global", "failed")
    assert (
        first.failed_checks == ["path_rotation"] and first.seconds == pytest.approx(6.25) and first.map_seconds == 3.0
    )


def test_mapper_option():
    assert MAPPERS == ("auto", "incremental", "global") and resolve_mapper("auto") == "incremental"
    assert resolve_mapper("global") == "global"
    check_config(SfmConfig(mapper="global"))
    with pytest.raises(InputError, match="--mapper must be one of auto, incremental, global, got 'glomap'"):
        check_config(SfmConfig(mapper="glomap"))

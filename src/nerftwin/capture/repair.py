"""Repair of a reconstruction that did not verify (issue 24): retry in a stated order, keep the first that verifies.

The first attempt is the SfM as configured (:func:`nerftwin.capture.sfm.run_sfm`). When its model
does not verify (:mod:`nerftwin.capture.verify`), the features and matches are reused and the
mapping is retried, in ``REPAIR_ORDER``:

1. ``sequential``: the sequential pairs only (no loop-detection, no other non-sequential pairs:
   the pairs COLMAP's sequential pairing makes with loop detection off);
2. ``verified_loops``: the sequential pairs plus the non-sequential pairs that verify: those within
   the sequence window (``overlap`` frames; pycolmap's sequential pairing makes only the pairs
   2^k frames apart, loop detection adds near ones) and those beyond it whose two-view geometry
   agrees with the ``sequential`` model (the ``loop_closure`` check against it); the others, and
   those it cannot check, are left out;
3. ``focal``: the cleanest matches so far, mapped from another focal length
   (:func:`nerftwin.capture.focal.alternative_focal_start`: COLMAP's own start after one the image pairs
   gave, else the one the pairs' homographies or fundamental matrices point to, when it is 15 % away);
4. ``initial_pair``: the incremental mapper from another initial pair (the sequential pair with the
   most inlier matches, neither frame flagged by an earlier attempt) on the cleanest matches so far;
5. ``global``: pycolmap's global mapper (GLOMAP) on the same matches. Its model is not taken as a
   repair even when every check passes: it only stands for matches the incremental mapper could not
   map, and on those it was wrong in every benchmark capture where it was the repair (1.6–163° off,
   all checks passing). It gets the ``global_fallback`` check, failed (verdict ``suspect``), and the
   repair goes on; kept only as the best of the attempts, for ``--accept-suspect``;
6. ``exhaustive``: every image pair matched (the pairs not matched yet), then mapped again.

An attempt that would repeat an earlier one (no non-sequential pair to leave out, the mapper or
the matcher already the one it tries) is skipped and the reason recorded. The first attempt
whose model verifies is kept, verdict ``repaired``; when none does, the best of them (verdict
``suspect`` before ``failed``, then the fewest failed checks, then the earliest) is returned
for the caller to refuse or accept.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from nerftwin.capture import sfm
from nerftwin.capture.focal import alternative_focal_start, apply_focal_start
from nerftwin.capture.sfm import SfmConfig, SfmResult
from nerftwin.capture.verify import Check, Verification
from nerftwin.errors import PoseError

REPAIR_ORDER = ("sequential", "verified_loops", "focal", "initial_pair", "global", "exhaustive")
"""The repair attempts, in the order they are tried (after the first, ``first``)."""
_RANK = {"ok": 0, "repaired": 0, "suspect": 1, "failed": 2}

Verifier = Callable[[Path, Path], Verification]
"""Verifies the model at a path against the matches of a COLMAP database: (model path, database path)."""


@dataclass
class Attempt:
    """One reconstruction attempt and its verification.

    Attributes:
        name: "first" or one of ``REPAIR_ORDER``.
        matcher: the pairs mapped ("sequential+loops", "sequential", "sequential+verified loops", "exhaustive").
        mapper: "incremental" or "global".
        verdict: the model's verdict ("ok", "suspect", "failed"); "failed" when no model came out.
        failed_checks: names of the checks that failed.
        seconds: time of the attempt (matching it needed, mapping, verification).
        map_seconds: time of its mapping.
        model_sizes: registered images per model (empty when mapping failed).
        message: one line: the failed checks' reasons, or the mapping's error.
        details: what the attempt changed (pairs left out, the initial pair).
        model_path, database_path: its model and database (None when mapping failed).
        verification: its verification (None when mapping failed).
    """

    name: str
    matcher: str
    mapper: str
    verdict: str
    failed_checks: list[str]
    seconds: float
    map_seconds: float = 0.0
    model_sizes: list[int] = field(default_factory=list)
    message: str = ""
    details: dict[str, Any] = field(default_factory=dict)
    model_path: Path | None = None
    database_path: Path | None = None
    verification: Verification | None = None

    @property
    def verified(self) -> bool:
        return self.verdict == "ok"

    def to_json(self) -> dict[str, Any]:
        """The record in ``transforms.json``'s ``nerftwin_poses.repair.attempts``."""
        return {
            "name": self.name,
            "matcher": self.matcher,
            "mapper": self.mapper,
            "verdict": self.verdict,
            "failed_checks": list(self.failed_checks),
            "seconds": round(self.seconds, 3),
            "map_s": round(self.map_seconds, 3),
            "model_sizes": list(self.model_sizes),
            "message": self.message,
            **self.details,
        }

    def phrase(self) -> str:
        """``name: verdict (checks)`` for a one-line summary of the attempts."""
        why = ", ".join(self.failed_checks) if self.failed_checks else self.message
        return f"{self.name}: {self.verdict}" + (f" ({why})" if why and not self.verified else "")


@dataclass
class RepairResult:
    """The attempts made and the model kept.

    Attributes:
        kept: the attempt whose model is kept (the first that verified, else the best).
        attempts: every attempt made, in order (the first included).
        skipped: ``{"name", "reason"}`` per attempt not made.
    """

    kept: Attempt
    attempts: list[Attempt]
    skipped: list[dict[str, str]] = field(default_factory=list)

    @property
    def verified(self) -> bool:
        return self.kept.verified

    @property
    def repaired(self) -> bool:
        return self.kept.verified and self.kept is not self.attempts[0]

    def seconds(self) -> float:
        """Time of the repair attempts (the first excluded)."""
        return sum(a.seconds for a in self.attempts[1:])

    def to_json(self) -> dict[str, Any]:
        """``nerftwin_poses.repair``: the attempt kept (None when none verified), every attempt, the skipped ones."""
        return {
            "attempt": self.kept.name if self.verified else None,
            "order": ["first", *REPAIR_ORDER],
            "attempts": [a.to_json() for a in self.attempts],
            "skipped": list(self.skipped),
        }


def _verified_attempt(
    name: str,
    matcher: str,
    mapper: str,
    start: float,
    mapped: sfm.MapResult,
    database: Path,
    verify: Verifier,
    details: dict[str, Any] | None = None,
) -> Attempt:
    verification = verify(mapped.model_path, database)
    failed = verification.failed_checks
    return Attempt(
        name,
        matcher,
        mapper,
        verification.verdict,
        [c.name for c in failed],
        time.perf_counter() - start,
        mapped.seconds,
        list(mapped.model_sizes),
        "; ".join(verification.reasons),
        dict(details or {}),
        mapped.model_path,
        database,
        verification,
    )


def first_attempt(result: SfmResult, verification: Verification | None) -> Attempt:
    """The record of the SfM as configured (``verification`` None: its mapping made no model)."""
    matcher = "sequential+loops" if result.loop_detection else result.matcher
    seconds = sum(result.timings.get(k, 0.0) for k in ("extract", "match", "map"))
    if verification is None:
        return Attempt(
            "first",
            matcher,
            result.mapper,
            "failed",
            [],
            seconds,
            result.timings.get("map", 0.0),
            message=result.map_error or "the mapping made no model",
            database_path=result.database_path,
        )
    return Attempt(
        "first",
        matcher,
        result.mapper,
        verification.verdict,
        [c.name for c in verification.failed_checks],
        seconds + verification.seconds,
        result.timings.get("map", 0.0),
        list(result.model_sizes),
        "; ".join(verification.reasons),
        {},
        result.model_path,
        result.database_path,
        verification,
    )


def _unconfirmed(made: Attempt) -> None:
    """Mark a ``global`` repair's model that passed every check ``suspect`` (see the module docstring), in place."""
    if not made.verified or made.verification is None:
        return
    check = Check(
        "global_fallback",
        False,
        None,
        None,
        [],
        "the global mapper's model of matches the incremental mapper could not map passed every check, but such "
        "models were wrong in every benchmark capture where one was the repair; rerun with --mapper global to "
        "trust it, or --accept-suspect to write it marked suspect",
    )
    made.verification.checks.append(check)
    made.verification.verdict = "suspect"
    made.verification.reasons.append(check.line())
    made.verdict, made.failed_checks, made.message = "suspect", [check.name], check.line()


def _positions(ids: dict[str, int]) -> dict[int, int]:
    """Place of each database image id in name (filming) order."""
    return {image_id: k for k, image_id in enumerate(ids[n] for n in sorted(ids))}


def _gap(pair_id: int, position: dict[int, int]) -> int:
    import pycolmap

    a, b = pycolmap.pair_id_to_image_pair(pair_id)
    return abs(position[int(a)] - position[int(b)])


def choose_initial_pair(database_path: Path, flagged: set[str], window: int) -> tuple[int, int, str, str] | None:
    """The sequential pair (1–``window`` frames apart in name order, 2 or more when possible) with the most inlier
    matches, neither image in ``flagged`` (bare image names) when possible: (image id 1, image id 2, name 1, name 2)."""
    import pycolmap

    ids = sfm.database_image_ids(database_path)
    names = {image_id: name for name, image_id in ids.items()}
    position = _positions(ids)
    inliers = sfm.verified_pairs(database_path)
    candidates = []
    for pair_id, count in inliers.items():
        a, b = (int(k) for k in pycolmap.pair_id_to_image_pair(pair_id))
        gap = abs(position[a] - position[b])
        if 1 <= gap <= window:
            clean = names[a] not in flagged and names[b] not in flagged
            candidates.append((clean, gap >= 2, count, -pair_id, a, b))
    if not candidates:
        return None
    *_, a, b = max(candidates)
    return a, b, names[a], names[b]


def repair_reconstruction(
    image_dir: str | Path,
    work: str | Path,
    config: SfmConfig,
    result: SfmResult,
    verification: Verification | None,
    verify: Verifier,
    on_attempt: Callable[[str], None] | None = None,
) -> RepairResult:
    """Retry the mapping in ``REPAIR_ORDER`` until a model verifies (see the module docstring); also when the
    first mapping made no model (``result.map_error``).

    Args:
        image_dir: the images' folder.
        work: a work folder (each attempt writes ``work/<name>/``).
        config: the SfM options of the first attempt (its mapper is the one the attempts use unless
            they name theirs).
        result: the first attempt's SfM result (its database is reused).
        verification: the first attempt's verification (None: its mapping made no model).
        verify: verifies a model against a database's matches.
        on_attempt: called with each attempt's name as it starts.

    Returns:
        The attempts; ``kept`` is the first attempt when it verified (nothing else runs).

    Raises:
        PoseError: no attempt made a model of ``sfm.MIN_REGISTERED`` images; the message names each attempt.
    """
    import pycolmap

    first = first_attempt(result, verification)
    attempts, skipped = [first], []
    if first.verified:
        return RepairResult(first, attempts)
    work = Path(work)
    mapper = sfm.resolve_mapper(config.mapper)
    window = config.overlap
    sequential = sfm.sequential_pairs(result.database_path, config)
    loops = set(sfm.verified_pairs(result.database_path)) - sequential
    ids = sfm.database_image_ids(result.database_path)

    def pair_id(name1: str, name2: str) -> int:
        id1, id2 = ids.get(Path(name1).name), ids.get(Path(name2).name)
        return -1 if id1 is None or id2 is None or id1 == id2 else int(pycolmap.image_pair_to_pair_id(id1, id2))

    base = result.database_path  # the cleanest matches so far
    seq_attempt: Attempt | None = None

    def attempt(
        name: str,
        matcher: str,
        database: Path,
        use_mapper: str,
        init: tuple[int, int] | None = None,
        details: dict[str, Any] | None = None,
        extra_seconds: float = 0.0,
        announce: bool = True,
    ) -> Attempt:
        if on_attempt and announce:
            on_attempt(name)
        start = time.perf_counter() - extra_seconds
        try:
            mapped = sfm.map_images(database, image_dir, work / name / "sparse", config, use_mapper, init_pair=init)
        except (PoseError, RuntimeError) as error:  # too few registered, or COLMAP gave up (its RuntimeError)
            made = Attempt(
                name,
                matcher,
                use_mapper,
                "failed",
                [],
                time.perf_counter() - start,
                message=str(error),
                details=dict(details or {}),
                database_path=database,
            )
        else:
            made = _verified_attempt(name, matcher, use_mapper, start, mapped, database, verify, details)
        attempts.append(made)
        return made

    def skip(name: str, reason: str) -> None:
        skipped.append({"name": name, "reason": reason})

    for name in REPAIR_ORDER:
        if name == "sequential":
            if not loops:
                skip(name, "every verified pair is a sequential one: the first attempt's matches")
                continue
            database = sfm.copy_without_pairs(result.database_path, work / name / "database.db", loops)
            seq_attempt = attempt(name, "sequential", database, mapper, details={"pairs_left_out": len(loops)})
            base = database
        elif name == "verified_loops":
            if not loops:
                skip(name, "no non-sequential pair was matched")
                continue
            if seq_attempt is None or seq_attempt.model_path is None:
                skip(name, "no sequential model to check the non-sequential pairs against")
                continue
            check = next(
                c for c in verify(seq_attempt.model_path, result.database_path).checks if c.name == "loop_closure"
            )
            agree = {pair_id(a, b) for a, b in check.pairs.get("agree", [])}
            disagree = {pair_id(a, b) for a, b in check.pairs.get("disagree", [])}
            position = _positions(ids)
            near = {p for p in loops if _gap(p, position) <= window}
            drop = loops - near - agree
            if not drop:
                skip(
                    name,
                    f"all {len(loops)} non-sequential pairs verify against the sequential model: the first "
                    "attempt's matches",
                )
                continue
            if drop == loops:
                skip(
                    name,
                    f"none of the {len(loops)} non-sequential pairs verifies against the sequential model: "
                    "the sequential attempt's matches",
                )
                continue
            database = sfm.copy_without_pairs(result.database_path, work / name / "database.db", drop)
            details = {
                "loop_pairs": len(loops),
                "loop_pairs_near": len(near),
                "loop_pairs_agree": len((loops - near) & agree),
                "loop_pairs_rejected": len(loops & disagree),
                "pairs_left_out": len(drop),
            }
            attempt(name, "sequential+verified loops", database, mapper, details=details)
            base = database
        elif name == "focal":
            other = alternative_focal_start(base, result.focal_start)
            if other is None:
                used = result.focal_start.source if result.focal_start is not None else ""
                known = {
                    "given": "the focal length was given (--focal-px / --fov-deg)",
                    "exif": "the images' EXIF gives it",
                }
                skip(name, known.get(used, "no other focal length to start from (none the pairs give lies 15 % away)"))
                continue
            database = sfm.copy_without_pairs(base, work / name / "database.db", set())
            apply_focal_start(database, other)
            matcher = next(a.matcher for a in reversed(attempts) if a.database_path == base)
            attempt(name, matcher, database, mapper, details={"focal_start": other.to_json()})
        elif name == "initial_pair":
            flagged = {Path(f).name for a in attempts if a.verification is not None for f in a.verification.flagged}
            chosen = choose_initial_pair(base, flagged, window)
            if chosen is None:
                skip(name, "no sequential pair with verified matches to start from")
                continue
            id1, id2, name1, name2 = chosen
            matcher = next(a.matcher for a in reversed(attempts) if a.database_path == base)
            attempt(name, matcher, base, "incremental", init=(id1, id2), details={"init_pair": [name1, name2]})
        elif name == "global":
            if mapper == "global":
                skip(name, "the mapper was global already")
                continue
            matcher = next(a.matcher for a in reversed(attempts) if a.database_path == base)
            _unconfirmed(attempt(name, matcher, base, "global"))
        elif name == "exhaustive":
            if result.matcher == "exhaustive":
                skip(name, "the first attempt matched every pair already")
                continue
            database = sfm.copy_without_pairs(result.database_path, work / name / "database.db", set())
            if on_attempt:
                on_attempt(name)
            seconds = sfm.match_exhaustive_rest(database, config)
            attempt(
                name,
                "exhaustive",
                database,
                mapper,
                details={"match_s": round(seconds, 3)},
                extra_seconds=seconds,
                announce=False,
            )
        if attempts[-1].verified:
            kept = attempts[-1]
            assert kept.verification is not None
            kept.verification.verdict = "repaired"
            return RepairResult(kept, attempts, skipped)
    made = [a for a in attempts if a.verification is not None]
    if not made:
        tried = "; ".join(a.phrase() for a in attempts)
        untried = [] if any(a.matcher == "exhaustive" for a in attempts) else ["--matcher exhaustive"]
        advice = ", ".join(untried + ["more --max-features", "more overlap between frames", "a textured scene"])
        raise PoseError(
            f"structure from motion made no model of {sfm.MIN_REGISTERED} images or more after {len(attempts)} "
            f"attempt(s) ({tried}); try {advice}, or known poses (--from-csv)"
        )
    best = min(made, key=lambda a: (_RANK.get(a.verdict, 3), len(a.failed_checks), attempts.index(a)))
    return RepairResult(best, attempts, skipped)

"""Fuzzing the parsers with hypothesis: whatever the bytes, PLY, transforms.json, COLMAP text and
pose CSV reading raise nothing but NerftwinError, and no input takes long (hypothesis' deadline).
CI runs a modest number of examples; ``benchmarks/fuzz_parsers.py`` runs 2,000 per parser."""

import warnings

import pytest
from fuzz_targets import TARGETS, run_target
from hypothesis import HealthCheck, given, settings

FUZZ = settings(
    max_examples=150,
    deadline=5000,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_parser_raises_only_nerftwin_errors(name):
    @FUZZ
    @given(TARGETS[name][0])
    def check(value):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # downsampling warnings are expected
            run_target(name, value)

    check()

"""``hierbal analyze``: the theory of Sec. II checked numerically on the real model."""

from .checks import (
    MAX_SAMPLES,
    AnalysisReport,
    Check,
    analyze,
    decoupling_in_motion,
    local_stability,
    passivity,
    samples,
    structural_checks,
)

__all__ = [
    "MAX_SAMPLES",
    "AnalysisReport",
    "Check",
    "analyze",
    "decoupling_in_motion",
    "local_stability",
    "passivity",
    "samples",
    "structural_checks",
]

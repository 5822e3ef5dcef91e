"""The command line's default output folders, in one place, relative to the working
directory.

A light module on purpose: every command's parser reads its default from here when
``python -m cosim`` starts, before (and without) importing the command's implementation.
"""
from __future__ import annotations

from pathlib import Path

RESULTS = Path("results")
"""``run`` and the default job: ``<RESULTS>/<scenario>/``."""
STUDY_OUT = RESULTS / "studies"
"""``study``: ``<STUDY_OUT>/<study name>/``."""
MARGINS_OUT = RESULTS / "margins"
TUNE_OUT = RESULTS / "tuning"
"""``tune``: ``<TUNE_OUT>/<tune name>/``."""
COMPARE_OUT = RESULTS / "compare"
COMPARE_SCENARIOS = ("undisturbed", "disturbed", "mismatch")
"""``compare``'s cases."""
COMPARE_EXTRA_SCENARIOS = ("strong_disturbance", "passivity")
"""``compare``'s other cases: the lab case whose noise is comparable to gamma, and the one
where the passivity term acts most (fast pitch while yawing)."""
CLAIMS_OUT = RESULTS / "claims"
GAP_OUT = RESULTS / "gap"
LINEAR_OUT = RESULTS / "linear"
"""``linear``: ``<LINEAR_OUT>/<scenario>/``."""
REPLAY_OUT = RESULTS / "replay"
"""``replay``: ``<REPLAY_OUT>/<log name>/``."""
IDENTIFY_OUT = RESULTS / "identify"
"""``identify``: ``<IDENTIFY_OUT>/<log name>/``."""

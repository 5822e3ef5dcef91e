"""What the gap study finds, for its report: each configuration's row and the whole result."""
from __future__ import annotations

from dataclasses import dataclass, field

from .figures import Figures
from .paper import Target
from .plan import GapPlan
from .search import Search
from .terms import GapSpec, Term


@dataclass
class Row:
    """One configuration's results: its figures per case, distance, and each figure's change
    from the twin (None: none we can tell)."""

    label: str
    kind: str
    """``twin``, ``term`` (one term at one end), ``all`` (every term at its nearer end) or
    ``closest`` (the optimiser's)."""
    point: dict[str, float]
    figures: dict[str, Figures]
    distance: float
    changes: dict[str, dict[str, float | None]] = field(default_factory=dict)


@dataclass
class GapResult:
    """Everything the report shows."""

    spec: GapSpec
    targets: tuple[Target, ...]
    plan: GapPlan
    floors: dict[str, dict[str, float]]
    twin: Row
    ends: dict[str, dict[str, Row]]
    """term name -> ``low`` / ``high`` -> its row."""
    nearer: dict[str, str]
    """term name -> the end nearer the paper (``low`` or ``high``)."""
    all_at_ends: Row
    searched: tuple[Term, ...]
    search: Search | None
    closest: Row
    runs: int = 0
    """Runs in runs.csv at the end."""

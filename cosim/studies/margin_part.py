"""One part of a study run by several controllers: the study, one controller, what its
runs share, and the folder its runs go to (``<out>/<controller>/``)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .file import Study
from .study import Prepared


@dataclass
class Part:
    """One study run by one controller."""

    study: Study
    controller: str
    prepared: Prepared
    out_dir: Path

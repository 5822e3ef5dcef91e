"""Where the project keeps files between runs on this machine: the compiled step loop, the
emulator's session secrets."""
from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """``$COSIM_CACHE_DIR``, else ``$XDG_CACHE_HOME/ipbsmc-aero2``, else
    ``~/.cache/ipbsmc-aero2`` (``Path.home()`` may raise RuntimeError without a home)."""
    configured = os.environ.get("COSIM_CACHE_DIR")
    if configured:
        return Path(configured)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "ipbsmc-aero2"

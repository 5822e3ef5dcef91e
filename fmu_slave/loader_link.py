"""A slave's offer of itself to the FMU's native loader (``cosim/fmus/loader.c``), which then
calls its ``set_real`` and ``get_real`` without pythonfmu's wrapper (see the loader's
"the step loop's calls"; docs/performance.md has what that saves).

The loader is the FMU's ``binaries/linux64/<model identifier>.so``, already loaded by the
host when pythonfmu constructs the slave: it is opened again without loading anything
(``RTLD_NOLOAD``), its ``aero2_loader_offer`` takes the slave, and the handle is closed so
that the host can unload the FMU as before. Without that library (in-process use, another
platform, an FMU built without the loader) nothing happens.
"""
from __future__ import annotations

import _ctypes
import ctypes
import os
import sys
from pathlib import Path

OFFER = "aero2_loader_offer"


def offer_to_loader(slave: object, resources: str | None) -> None:
    """Hand ``slave`` to the loader of the FMU whose resources folder is ``resources``."""
    if not resources or not sys.platform.startswith("linux"):
        return
    library = Path(resources).parent / "binaries" / "linux64" / f"{type(slave).__name__}.so"
    try:
        loader = ctypes.PyDLL(str(library), mode=os.RTLD_NOLOAD | os.RTLD_NOW)
    except OSError:  # not loaded: the slave is not running under its loader
        return
    try:
        offer = getattr(loader, OFFER, None)
        if offer is not None:
            offer.argtypes, offer.restype = [ctypes.py_object], None
            offer(slave)
    finally:
        _ctypes.dlclose(loader._handle)

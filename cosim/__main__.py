"""``python -m cosim``: see :mod:`cosim.cli`."""
import sys

from .cli import main

if __name__ == "__main__":  # spawned study workers import this module as __mp_main__
    sys.exit(main())

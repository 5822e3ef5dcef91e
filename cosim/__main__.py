"""``python -m cosim``: see :mod:`cosim.cli`."""
from .cli import console_main

if __name__ == "__main__":  # spawned study workers import this module as __mp_main__
    console_main()

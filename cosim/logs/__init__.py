"""The twin against the hardware: logs of runs on a unit (or of the project's own runs), the
twin driven by them, and the plant's parameters fitted to them.

``format.py`` reads and writes the log format; ``provenance.py`` the comments that say what
produced a log; ``sink.py`` streams a run into a log (``run --log``); ``twin.py`` drives the
twin with a log's voltages; ``replay.py`` compares the twin with a log, open and closed
loop (``python -m cosim replay``), ``replay_plots.py`` draws it; ``identify.py`` fits the
plant's parameters to a log (``python -m cosim identify``), ``identify_file.py`` writes the
result as a parameter set. Only :mod:`cosim.cli` imports this package.
"""

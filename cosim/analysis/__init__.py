"""Linear analysis of the sampled closed loop (``python -m cosim linear``): the loop of a
scenario as one-step maps of the project's own code (``loop.py``, its parts built from the
scenario by ``parts.py``), their finite-difference linearisation into discrete-time
state-space blocks (``linearise.py``), the margins of each axis' loop (``margins.py``), the
Bode and Nyquist plots (``plots.py``) and the summary that ``linear.json`` holds
(``summary.py``)."""

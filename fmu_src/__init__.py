"""The Aero 2 model and the IPBSMC law as a plain Python library (no FMI in it).

Modules: :mod:`parameters` (parameter sets), :mod:`dynamics` (equations of motion),
:mod:`plant` (sampled plant), :mod:`control` (the law), :mod:`reference` (sinusoids),
:mod:`noise` (band-limited white noise, needs numpy), :mod:`simulation` (direct closed loop,
needs numpy). The FMUs bundle a copy of this package and import only the math-only modules.
"""

__version__ = "0.1.0"

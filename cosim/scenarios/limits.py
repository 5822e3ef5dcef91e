"""What a scenario file may ask for: the steps a run may have, how exactly its step must
divide its duration, how far its pitch reference may reach, and the controllers its
``gains_for`` may name."""
from __future__ import annotations

import difflib
import functools
import math
import os
from typing import Any

from cosim.exceptions import ConfigError
from cosim.tomlfile import Fields
from fmu_src.reference import Reference, Sinusoid

DEFAULT_MAX_STEPS = 1_000_000
"""Steps a run may have (2,000 s at 2 ms, about 350 MB of recorded values)."""


def max_steps() -> int:
    """The steps a run may have: ``$COSIM_MAX_STEPS`` (a positive integer), else
    :data:`DEFAULT_MAX_STEPS`; read when a scenario is checked, so that a bad value is one
    line naming the variable, not an error at import."""
    text = os.environ.get("COSIM_MAX_STEPS")
    if text is None:
        return DEFAULT_MAX_STEPS
    try:
        value = int(text.strip())
    except ValueError:
        value = 0
    if not 0 < value < 10 ** 12:
        raise ConfigError(f"$COSIM_MAX_STEPS {text[:40]!r}: must be a whole number of steps "
                          f"from 1 to 10^12 (default {DEFAULT_MAX_STEPS:,})")
    return value


STEP_FIT = 1e-9
"""How far, relative to their number, ``duration / step`` may be from whole steps (the
rounding of the two decimal numbers; 30 / 0.002 is 15000.000000000002)."""
CONTROLLER_FMUS = ("IPBSMC", "PID", "LQR", "SMC")
"""The project's controller FMUs: what a scenario's ``gains_for`` may name."""


def gains_for(f: Fields) -> str:
    """``gains_for``: a controller of :data:`CONTROLLER_FMUS` (another name would drop the
    ``[controller]`` gains from every run without a word)."""
    name = f.get("gains_for", str, "IPBSMC")
    if name not in CONTROLLER_FMUS:
        nearest = difflib.get_close_matches(name.upper(), CONTROLLER_FMUS, n=1, cutoff=0.0)
        raise ConfigError(f"{f.source}: field 'gains_for' = {name!r} is not a controller of "
                          f"the project ({', '.join(CONTROLLER_FMUS)}); the nearest is "
                          f"{nearest[0]!r}")
    return name


@functools.lru_cache(maxsize=256)
def reference_peak(reference, step: float, steps: int) -> tuple[float, float]:
    """(max |r| rad, the first time s it is reached) of ``reference`` (a
    :class:`fmu_src.reference.Reference`) at the run's samples k ``step``, k = 0..``steps``:
    what the controller is asked to track. Cached: a study's runs share their references."""
    times = [k * step for k in range(steps + 1)]
    angles = [abs(r) for r in reference.evaluate_many(times)[0]]
    peak = max(angles)
    return peak, times[angles.index(peak)]


def check_pitch_reach(scenario: Any, where: str) -> None:
    """ConfigError, naming ``where``, if a pitch reference of ``scenario`` (a
    :class:`cosim.scenarios.scenario.Scenario`) reaches the plant's end-stops: its
    ``reference.theta``, or the controller's internal one when it turns that on. The unit
    cannot do it: the plant would rest on its stop (a 5 rad reference drove the beam through
    the table before there were stops)."""
    try:
        stop = scenario.plant_parameters().theta_stop
    except ConfigError:
        return  # a plant parameter load_scenario reports itself
    references = [("reference.theta", scenario.reference_theta)]
    internal = _internal_pitch_reference(scenario.controller_values)
    if internal is not None:
        references.append(("controller.theta_ref_* (internal_reference)", internal))
    set_by = scenario.source_of("plant", "theta_stop")
    stop_from = f", set in {set_by}" if "theta_stop" in scenario.plant_values \
        and set_by != scenario.source else ""  # a gains file's, a study's
    for field_name, reference in references:
        peak, t = reference_peak(reference, scenario.step, scenario.steps)
        if peak >= stop:
            raise ConfigError(f"{where}: field '{field_name}' reaches {peak:.4g} rad (at "
                              f"t = {t:g} s), beyond the Aero 2's pitch end-stops at "
                              f"+-{stop:.4g} rad (plant.theta_stop{stop_from})")


def _internal_pitch_reference(values: dict[str, Any]) -> Reference | None:
    """The controller's own pitch sinusoid when ``values`` (a ``[controller]`` table) turn
    it on (its FMU start values for the fields they leave out), or None."""
    if values.get("internal_reference") is not True:
        return None
    defaults = Sinusoid()  # the FMU's start values are its fields' defaults
    fields = [values.get(f"theta_ref_{name}", getattr(defaults, name))
              for name in ("amplitude", "frequency", "phase", "offset")]
    if not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
               for v in fields):
        return None  # a value of the wrong type is refused with the FMU's types
    amplitude, frequency, phase, offset = (float(v) for v in fields)
    return Reference(offset=offset, sinusoids=(Sinusoid(amplitude, frequency, phase),))

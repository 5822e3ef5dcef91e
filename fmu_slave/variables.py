"""Declarations of FMU variables: one table per slave is the single source of the interface.

The slave registers its variables from the table, and the table writes the parts of the model
description pythonfmu leaves out (units, descriptions, min/max, ModelStructure).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, ScalarVariable, String

UNIT_BASE = {
    # unit name: SI base-unit exponents of FMI 2.0 <BaseUnit>
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "rad.s": {"rad": 1, "s": 1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "s": {"s": 1},
    "Hz": {"s": -1},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "kg": {"kg": 1},
    "m": {"m": 1},
    "m/s2": {"m": 1, "s": -2},
    "kg.m2": {"kg": 1, "m": 2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m/rad.s": {"kg": 1, "m": 2, "s": -3, "rad": -1},
    "N/V": {"s": 1, "A": 1, "m": -1},
    "J": {"kg": 1, "m": 2, "s": -2},  # 1/2 s'Ms with rad counted as 1, as SI does
    "W": {"kg": 1, "m": 2, "s": -3},
    "1": {},
}

Check = tuple[Callable[[Any], bool], str]
FINITE: Check = (math.isfinite, "finite")
POSITIVE: Check = (lambda v: math.isfinite(v) and v > 0, "> 0")
NON_NEGATIVE: Check = (lambda v: math.isfinite(v) and v >= 0, ">= 0")
ANY: Check = (lambda v: True, "any value")


@dataclass(frozen=True)
class Var:
    """One FMU variable.

    Attributes
    ----------
    name : str
        FMU name, also the slave attribute that holds the value.
    kind : str
        ``Real``, ``Integer``, ``Boolean`` or ``String``.
    causality : str
        ``input``, ``output``, ``parameter`` or ``local``.
    variability : str
        ``continuous``, ``discrete``, ``fixed`` or ``tunable``.
    start : Any
        Start value (None for outputs and locals: the slave computes them).
    unit : str or None
        Key of :data:`UNIT_BASE`.
    description : str
        Shown by every FMI tool.
    check : Check
        Test a value must pass to be accepted, and its wording for error messages.
    minimum, maximum : float or None
        Written to the model description (inclusive bounds, for the tools' information).
    choices : tuple of str
        For an Integer that picks one of named options (:func:`choice_parameter`): the
        names of codes 1, 2, ... Empty for any other variable.
    """

    name: str
    kind: str
    causality: str
    variability: str
    start: Any
    unit: str | None
    description: str
    check: Check = FINITE
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = ()

    def name_of(self, code: int) -> str:
        """The option a choice parameter's ``code`` stands for (codes count from 1)."""
        return self.choices[code - 1]

    def code_of(self, choice: str) -> int:
        """A choice parameter's code for the option ``choice``."""
        return self.choices.index(choice) + 1

    def to_pythonfmu(self) -> ScalarVariable:
        """The pythonfmu variable that registers this one."""
        cls = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}[self.kind]
        initial = None
        if self.causality == "output":
            initial = Fmi2Initial.calculated
        return cls(self.name, causality=Fmi2Causality[self.causality],
                   variability=Fmi2Variability[self.variability],
                   initial=initial, description=self.description)


def real_input(name: str, unit: str, description: str, start: float = 0.0) -> Var:
    """A continuous Real input."""
    return Var(name, "Real", "input", "continuous", start, unit, description)


def real_output(name: str, unit: str, description: str) -> Var:
    """A continuous Real output."""
    return Var(name, "Real", "output", "continuous", 0.0, unit, description, ANY)


def real_local(name: str, unit: str, description: str) -> Var:
    """A Real internal state, registered so that FMU state get/set/serialize restore it."""
    return Var(name, "Real", "local", "continuous", 0.0, unit, description, ANY)


def local(name: str, kind: str, unit: str | None, description: str) -> Var:
    """An internal variable of any kind that tools may read (counters, diagnostics)."""
    return Var(name, kind, "local", "discrete" if kind != "Real" else "continuous",
               0 if kind == "Integer" else 0.0, unit, description, ANY)


def choice_parameter(name: str, start: str, choices: tuple[str, ...], description: str) -> Var:
    """A fixed parameter that picks one of ``choices``: an Integer, code 1 for the first.

    An Integer, not a String, because SSP tools set Integers and not all of them set
    Strings (``fmpy.ssp`` sets none; OMSimulator dropped a String start value) nor
    Enumerations (libcosim has no such type). The names are in the description, for a user
    of any tool, and in the model description's vendor annotation (``CHOICES_TOOL``), where
    the project's master finds them to take a name in a scenario file.
    """
    codes = ", ".join(f"{code} = {choice}" for code, choice in enumerate(choices, start=1))
    return Var(name, "Integer", "parameter", "fixed", choices.index(start) + 1, None,
               f"{description} ({codes})",
               (lambda v: isinstance(v, int) and 1 <= v <= len(choices),
                f"a code from 1 to {len(choices)} ({codes})"),
               minimum=1, maximum=len(choices), choices=choices)


def string_parameter(name: str, start: str, description: str) -> Var:
    """A fixed String parameter (any text)."""
    return Var(name, "String", "parameter", "fixed", start, None, description,
               (lambda v: isinstance(v, str), "a string"))


def parameter(name: str, start: Any, unit: str | None, description: str,
              check: Check = FINITE, tunable: bool = False, kind: str = "Real",
              minimum: float | None = None) -> Var:
    """A parameter (fixed unless ``tunable``)."""
    return Var(name, kind, "parameter", "tunable" if tunable else "fixed", start, unit,
               description, check, minimum)

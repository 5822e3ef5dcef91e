"""Whose a saved FMU state is and whether its values can be taken: what a slave writes into
the states it saves, and the checks that refuse another FMU's state, another layout's, bytes
that are no state at all, or values the slave would never hold, before anything changes."""
from __future__ import annotations

import hashlib
import json
import math
from typing import Any

from pythonfmu.enums import Fmi2Status

STATE_TAG = "__fmu_state_of__"
"""Key of a saved FMU state that says whose it is (:func:`state_tag`)."""
KINDS = {"Real": (int, float), "Integer": (int,), "Boolean": (bool,), "String": (str,)}
STATE_BOUND = 1e12
"""Largest magnitude of a computed value (output, local, extra state) a state may carry. No
angle, rate, voltage, integral or time of an Aero 2 run comes within orders of magnitude of
it, and its square is still finite: a state with 1e300 in it is corrupt, not extreme."""
MAX_NESTING = 4
"""Depth of the lists an extra state entry may have (the plant's delay histories: 2)."""


class RefusedState:
    """What deserialisation gives for bytes that cannot be restored: pythonfmu keeps it as
    the host's FMU state, and setFMUstate refuses it with :attr:`problem`.

    Parameters
    ----------
    problem : str
        Why the bytes are no state of the FMU.
    """

    __slots__ = ("problem",)

    def __init__(self, problem: str) -> None:
        self.problem = problem


def state_tag(slave: Any) -> str:
    """What a saved state must carry to be restored into ``slave`` (a
    :class:`fmu_slave.guarded.GuardedSlave`): its FMU, its version and the names of what it
    saves."""
    names = ",".join(sorted(v.name for v in slave.VARIABLES) + sorted(slave.EXTRA_STATE))
    digest = hashlib.sha256(names.encode()).hexdigest()[:16]
    return f"{type(slave).__name__} {slave.version} {digest}"


def decode_state(data: Any) -> dict[str, Any] | RefusedState:
    """The state serialised in ``data`` (pythonfmu's JSON), or a :class:`RefusedState`
    saying why there is none; raises nothing (random bytes, a truncated copy, a nesting
    deep enough to exhaust the parser)."""
    try:
        state = json.loads(bytes(data).decode("utf-8"))
    except Exception as exc:  # noqa: BLE001 - UnicodeDecodeError, JSONDecodeError, RecursionError...
        return RefusedState(f"the bytes are not a serialised FMU state ({type(exc).__name__}: "
                            f"{str(exc)[:120]})")
    if not isinstance(state, dict):
        return RefusedState(f"the bytes hold a JSON {type(state).__name__}, not a saved state")
    return state


def _computed(value: Any, depth: int = 0) -> bool:
    # A computed value: a finite number within STATE_BOUND, or lists of them.
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float)):
        return math.isfinite(value) and abs(value) <= STATE_BOUND
    if isinstance(value, (list, tuple)) and depth < MAX_NESTING:
        return all(_computed(item, depth + 1) for item in value)
    return False


def _value_problem(var: Any, value: Any) -> str | None:
    if not isinstance(value, KINDS[var.kind]) or (var.kind != "Boolean" and isinstance(value, bool)):
        return f"{var.name} = {value!r:.60} is not a {var.kind}"
    if var.causality in ("parameter", "input"):
        # What set would accept: the variable's own check.
        test, requirement = var.check
        try:
            accepted = bool(test(value))
        except Exception:  # noqa: BLE001 - a check that cannot run rejects the value
            accepted = False
        return None if accepted else f"{var.name} = {value!r} rejected: must be {requirement}"
    if var.kind in ("Real", "Integer") and not _computed(value):
        return f"{var.name} = {value!r} is not a finite value within +-{STATE_BOUND:g}"
    return None


def state_problem(slave: Any, state: Any) -> str | None:
    """Why ``state`` cannot be restored into ``slave``, or None."""
    if isinstance(state, RefusedState):
        return state.problem
    if not isinstance(state, dict):
        return "not a saved state of this FMU"
    if state.get(STATE_TAG) != state_tag(slave):
        return f"saved by {str(state.get(STATE_TAG))[:80]!r}, not by {state_tag(slave)!r}"
    known = {var.name for var in slave.VARIABLES} | set(slave.EXTRA_STATE) | {STATE_TAG}
    unknown = sorted(str(name) for name in state if name not in known)
    if unknown:  # pythonfmu would set any attribute a state names
        return f"{unknown[0][:60]!r} is no variable of this FMU"
    for var in slave.VARIABLES:
        if var.name not in state:
            return f"{var.name} is missing"
        problem = _value_problem(var, state[var.name])
        if problem:
            return problem
    for name in slave.EXTRA_STATE:
        if name not in state:
            return f"{name} is missing"
        if not _computed(state[name]):
            return f"{name} = {state[name]!r:.60} is not finite numbers within +-{STATE_BOUND:g}"
    return None


class SavedStates:
    """GuardedSlave's FMU state calls (a mixin before pythonfmu's ``Fmi2Slave``): a saved
    state carries the slave's :attr:`EXTRA_STATE` and its :func:`state_tag`; restoring or
    deserialising one checks it first (:func:`state_problem`) and never raises."""

    def _get_fmu_state(self) -> dict[str, Any]:
        state = super()._get_fmu_state()
        for name in self.EXTRA_STATE:
            state[name] = getattr(self, name)
        state[STATE_TAG] = state_tag(self)
        return state

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        # A state that is not this FMU's is refused before anything changes: the instance
        # keeps its own state and stays usable (no fault is recorded).
        problem = state_problem(self, state)
        if problem:
            self.log(f"{self.instance_name}: setFMUstate refused, the state is unchanged: "
                     f"{problem}", Fmi2Status.error)
            return
        before = self._get_fmu_state()
        try:
            self._restore(state)
        except Exception as exc:  # noqa: BLE001
            self._report_exception("setFMUstate", exc)
            try:  # the instance stays usable: back to the state it had
                self._restore(before)
            except Exception as again:  # noqa: BLE001
                self._report_exception("setFMUstate, restoring the previous state", again)

    def _restore(self, state: dict[str, Any]) -> None:
        super()._set_fmu_state({k: v for k, v in state.items() if k != STATE_TAG})
        self.refresh()

    @classmethod
    def _fmu_state_from_bytes(cls, data: bytes) -> dict[str, Any] | RefusedState:
        # pythonfmu calls this on the class, not on an instance, and turns an exception into
        # fmi2Fatal (the instance is gone). Bytes that are no state of this FMU give a
        # RefusedState, which setFMUstate refuses; the instance that asked hears it now if
        # it is the only one of its FMU in the process (the call does not say which it is;
        # a caller that knows, as the native loader could, calls deserialize_state).
        instances = list(cls._instances)
        if len(instances) != 1:
            return decode_state(data)
        return instances[0].deserialize_state(data)

    def deserialize_state(self, data: bytes) -> dict[str, Any] | RefusedState:
        """The state serialised in ``data``, checked for this instance; what is no state of
        it is logged (fmi2Error) and given back as a :class:`RefusedState`. Raises nothing.

        Parameters
        ----------
        data : bytes
            What ``fmi2SerializeFMUstate`` wrote, or anything a host passes instead.
        """
        state = decode_state(data)
        problem = state_problem(self, state)
        if problem is None:
            return state
        self.log(f"{self.instance_name}: fmi2DeSerializeFMUstate: {problem}", Fmi2Status.error)
        return RefusedState(problem)


"""Whose a saved FMU state is: what a slave writes into the states it saves, and the check
that refuses another FMU's state (or another layout's) before anything changes."""
from __future__ import annotations

import hashlib
from typing import Any

STATE_TAG = "__fmu_state_of__"
"""Key of a saved FMU state that says whose it is (:func:`state_tag`)."""
KINDS = {"Real": (int, float), "Integer": (int,), "Boolean": (bool,), "String": (str,)}


def state_tag(slave: Any) -> str:
    """What a saved state must carry to be restored into ``slave`` (a
    :class:`fmu_slave.guarded.GuardedSlave`): its FMU, its version and the names of what it
    saves."""
    names = ",".join(sorted(v.name for v in slave.VARIABLES) + sorted(slave.EXTRA_STATE))
    digest = hashlib.sha256(names.encode()).hexdigest()[:16]
    return f"{type(slave).__name__} {slave.version} {digest}"


def state_problem(slave: Any, state: Any) -> str | None:
    """Why ``state`` cannot be restored into ``slave``, or None."""
    if not isinstance(state, dict):
        return "not a saved state of this FMU"
    if state.get(STATE_TAG) != state_tag(slave):
        return f"saved by {state.get(STATE_TAG)!r}, not by {state_tag(slave)!r}"
    for var in slave.VARIABLES:
        if var.name not in state:
            return f"{var.name} is missing"
        value = state[var.name]
        if not isinstance(value, KINDS[var.kind]) or (var.kind != "Boolean" and isinstance(value, bool)):
            return f"{var.name} = {value!r} is not a {var.kind}"
    missing = [name for name in slave.EXTRA_STATE if name not in state]
    return f"{missing[0]} is missing" if missing else None

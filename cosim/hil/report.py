"""The HIL report: the device's timing and counters, as text and as ``hil_report.json``."""
from __future__ import annotations

import json
from typing import Any

from .device import COUNTERS

WARN_SHARE = 0.01
"""A HIL run warns when more than this share of its steps missed the deadline or lost
their reply (1 %: the loop then ran on stale samples often enough to matter)."""
COUNTER_MEANING = {
    "missed_deadlines": "steps whose exchange started more than a quarter period late",
    "lost_packets": "exchanges with no reply within half a period (the previous sample used)",
    "late_packets": "replies that came after their exchange had given up (dropped)",
}


def hil_warnings(report: dict[str, Any]) -> list[str]:
    """One line for each counter of missed deadlines and lost packets over WARN_SHARE."""
    steps = report.get("steps") or 0
    warnings = []
    for name in ("missed_deadlines", "lost_packets"):
        count = report.get(name)
        if steps and isinstance(count, int) and count > WARN_SHARE * steps:
            warnings.append(f"{count} of {steps} steps ({count / steps:.1%}) had "
                            f"{name.replace('_', ' ')}, over the {WARN_SHARE:.0%} this run "
                            f"tolerates without a warning: {COUNTER_MEANING[name]}")
    return warnings


def format_hil_report(report: dict[str, Any]) -> str:
    """The report as a few lines of text."""
    def stats(name: str) -> str:
        s = report.get(name)
        if not s:
            return f"{name}: n/a"
        return (f"{name}: median {s['median_s'] * 1e3:.3f} ms, p99 {s['p99_s'] * 1e3:.3f} ms, "
                f"max {s['max_s'] * 1e3:.3f} ms")
    counts = "\n".join(f"  {name.replace('_', ' ')} {report.get(name, 'n/a')}: "
                       f"{COUNTER_MEANING[name]}" for name in COUNTERS)
    return (f"HIL report: {report['steps']} steps of {report['step_s'] * 1e3:g} ms\n"
            f"  {stats('lateness')}\n  {stats('round_trip')}\n{counts}")


def hil_report_json(report: dict[str, Any]) -> str:
    """The text of hil_report.json."""
    return json.dumps(report, indent=2) + "\n"

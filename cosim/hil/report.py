"""The HIL report: the device's timing and counters, as text and as ``hil_report.json``."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .device import COUNTERS


def format_hil_report(report: dict[str, Any]) -> str:
    """The report as a few lines of text."""
    def stats(name: str) -> str:
        s = report.get(name)
        if not s:
            return f"{name}: n/a"
        return (f"{name}: median {s['median_s'] * 1e3:.3f} ms, p99 {s['p99_s'] * 1e3:.3f} ms, "
                f"max {s['max_s'] * 1e3:.3f} ms")
    counts = ", ".join(f"{name.replace('_', ' ')} {report.get(name, 'n/a')}" for name in COUNTERS)
    return (f"HIL report: {report['steps']} steps of {report['step_s'] * 1e3:g} ms\n"
            f"  {stats('lateness')}\n  {stats('round_trip')}\n  {counts}")


def write_hil_report(report: dict[str, Any], out_dir: Path) -> Path:
    """hil_report.json in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "hil_report.json"
    path.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return path

"""The HIL loop in real time: IPBSMC.fmu and Aero2HIL.fmu against the emulator process, at
500 Hz and 1 kHz, with the lateness of every step against its deadline, missed deadlines and
the round-trip latency of the UDP exchange.

    python benchmarks/hil_loop.py [--seconds 60] [--rates 500 1000]

Each rate runs the undisturbed scenario for ``--seconds`` of real time, with the emulator
ticking at the same rate. Prints figures; asserts nothing.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from cosim.fmus.build import build_all
from cosim.hil.options import HILOptions
from cosim.hil.process import EmulatorProcess
from cosim.master.runner import run_scenario
from cosim.master.system import load_system
from cosim.scenarios.scenario import load_scenario


def measure(rate: float, seconds: float, fmu_dir: Path) -> dict:
    """One real-time run at ``rate`` Hz; the HIL report with the run's status."""
    scenario = load_scenario("undisturbed").with_changes(duration=seconds, step=1.0 / rate)
    spec = load_system()
    spec.replace_fmu("plant", "Aero2HIL")
    with EmulatorProcess("aero2_hifi", 0.1, ("--rate", f"{rate:g}")) as emulator:
        result = run_scenario(scenario, spec, fmu_dir, progress=False,
                              hil=HILOptions(address=emulator.address, token=emulator.token.hex()))
    return {"status": result.status, **result.hil}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="real time per rate, s")
    parser.add_argument("--rates", type=float, nargs="+", default=[500.0, 1000.0], help="Hz")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        build_all(Path(tmp), ("IPBSMC", "Aero2HIL"))
        rows = [(rate, measure(rate, args.seconds, Path(tmp))) for rate in args.rates]
    print(f"HIL loop against the emulator, {args.seconds:g} s per rate (ms unless stated)")
    header = ("rate", "steps", "late med", "late p99", "late max", "missed", "rtt med",
              "rtt p99", "rtt max", "lost", "late pkts", "status")
    print(" | ".join(header))
    print(" | ".join("---" for _ in header))
    for rate, r in rows:
        late, rtt = r["lateness"], r["round_trip"]
        print(" | ".join([f"{rate:g} Hz", str(r["steps"]),
                          *(f"{late[k] * 1e3:.3f}" for k in ("median_s", "p99_s", "max_s")),
                          str(r["missed_deadlines"]),
                          *(f"{rtt[k] * 1e3:.3f}" for k in ("median_s", "p99_s", "max_s")),
                          str(r["lost_packets"]), str(r["late_packets"]), r["status"]]))


if __name__ == "__main__":
    main()

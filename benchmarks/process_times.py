"""What a user waits for: the wall time of whole commands, each from a fresh process,
median of several, optionally side by side with another checkout of the project.

    python benchmarks/process_times.py [--repeat 5] [--against DIR] [--studies]

Times ``python -m cosim --help``, ``run --scenario undisturbed`` with and without its
plots, and with ``--studies`` also ``study lambda_gamma_grid`` and a short ``compare``;
each in a fresh interpreter, in a fresh output folder, with the FMUs built beforehand
(their build is not timed). With ``--against DIR`` (a checkout of another commit, e.g.
``git worktree add /tmp/before HEAD~3``) every command also runs on that checkout's code,
interleaved with this one's, so that both meet the same load on a shared machine. Prints
figures; asserts nothing.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
COMMANDS = {
    "--help": ["--help"],
    "run undisturbed": ["run", "--scenario", "undisturbed", "--no-progress"],
    "run undisturbed --no-plots": ["run", "--scenario", "undisturbed", "--no-progress",
                                   "--no-plots"],
}
STUDIES = {
    "study lambda_gamma_grid": ["study", "lambda_gamma_grid", "--no-progress"],
    "compare (1 tuning, 2 seeds)": ["compare", "--tunings", "1", "--seeds", "2", "--no-progress"],
}


def timed(checkout: Path, arguments: list[str], work: Path) -> float:
    """s of wall time of ``python -m cosim ARGUMENTS`` on ``checkout``'s code, in ``work``."""
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    options = [] if arguments == ["--help"] else ["--out", str(work / "out"),
                                                  "--fmu-dir", str(work / "fmus")]
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "cosim", *arguments, *options], cwd=work,
                          env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{checkout}: {' '.join(arguments)} failed: "
                         f"{done.stderr.strip().splitlines()[-1:]}")
    return elapsed


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--against", type=Path, help="another checkout, timed alongside")
    parser.add_argument("--studies", action="store_true", help="also a study and a compare")
    args = parser.parse_args(argv)
    checkouts = {"this": HERE, **({"against": args.against.resolve()} if args.against else {})}
    commands = {**COMMANDS, **(STUDIES if args.studies else {})}
    with tempfile.TemporaryDirectory() as tmp:
        folders = {}
        for label, checkout in checkouts.items():
            folders[label] = Path(tmp) / label
            folders[label].mkdir()
            subprocess.run([sys.executable, "-m", "cosim", "build", "--out",
                            str(folders[label] / "fmus")], cwd=folders[label], check=True,
                           env={**os.environ, "PYTHONPATH": str(checkout)},
                           stdout=subprocess.DEVNULL)
        times = {(c, label): [] for c in commands for label in checkouts}
        for _ in range(args.repeat):
            for command, arguments in commands.items():
                for label, checkout in checkouts.items():
                    times[command, label].append(timed(checkout, arguments, folders[label]))
    print(f"wall time of the whole process, s: median (min-max) of {args.repeat}, "
          f"python {sys.version.split()[0]}, {os.cpu_count()} cores")
    header = ["command", *(f"{label} ({checkouts[label].name})" for label in checkouts)]
    if args.against:
        header.append("this / against")
    print(" | ".join(header))
    print(" | ".join("---" for _ in header))
    for command in commands:
        cells = [command]
        for label in checkouts:
            t = times[command, label]
            cells.append(f"{statistics.median(t):.2f} ({min(t):.2f}-{max(t):.2f})")
        if args.against:
            cells.append(f"{statistics.median(times[command, 'this']) / statistics.median(times[command, 'against']):.2f}")
        print(" | ".join(cells))


if __name__ == "__main__":
    main()

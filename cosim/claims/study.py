"""``python -m cosim claims``: which of the paper's claims hold on an Aero 2, and how sure we
are, from a study that could have said no.

Order of work: the claims file and the weakenings are read and checked; every run is planned
(the claims' arms, then the power's), the noise calibrated once per scenario; the runs go to
one engine per controller FMU, each appended to ``runs.csv`` as it finishes (``--resume``
runs what is missing); then the excitation of each claim's term (one run each, in process),
the verdicts, the power table, and the files.
"""
from __future__ import annotations

import argparse
import sys

from cosim.exceptions import StudyInterrupted

from .excitation import measure
from .figures import shown
from .plan import Planner
from .power import judge_power, plan_power, power_scenarios
from .report import write_claims, write_power
from .run import open_table, run_plan
from .spec import load_claims
from .verdicts import judge
from .weakenings import load_weakenings



def run_claims(args: argparse.Namespace) -> int:
    """Run (or resume) the claims study into ``args.out``; the exit status."""
    weakenings = load_weakenings(args.weakenings)
    claims = load_claims(args.claims, weakenings)
    planner = Planner(args.seeds, args.tunings, args.system, args.fmu_dir)
    roles = {c.id: planner.claim_arms(c) for c in claims}
    scenarios = power_scenarios(claims)
    if args.power:
        plan_power(planner, scenarios, weakenings)
    plan = planner.plan()
    table, done = open_table(plan, args.out, args.resume)
    total = len(plan.tasks())
    print(f"claims: {len(claims)} claims, {len(plan.arms)} arms, {total} runs, {len(done)} "
          f"already done -> {args.out}")
    try:
        records = run_plan(plan, table, done, args.workers, args.dask, not args.no_progress)
    except StudyInterrupted as exc:
        return _interrupted(str(exc), table, total, 1)
    except KeyboardInterrupt:
        return _interrupted("interrupted", table, total, 130)
    finally:
        table.close()
    excitation = measure(planner, {cid: arms["claimed"][0] for cid, arms in roles.items()},
                         {c.id: c.term for c in claims if c.term}, args.fmu_dir)
    verdicts = judge(claims, planner, records, excitation)
    budget = {"seeds": args.seeds, "tunings": args.tunings, "runs": total}
    write_claims(verdicts, excitation, args.out, budget)
    for v in verdicts:
        fig, d = v.claim.figure, v.decision
        print(f"  {v.claim.id:<30} {v.verdict:<27} {shown(fig, d.mean):+.3g} "
              f"[{shown(fig, d.low):+.3g}, {shown(fig, d.high):+.3g}] {fig.unit}")
    if args.power:
        cells, bounds = judge_power(planner, records, scenarios, weakenings)
        write_power(cells, bounds, scenarios, weakenings, args.out)
        detected = sum(b["detected"] for name, b in bounds.items() if name != "shipped")
        print(f"power: the default study's bounds detect {detected} of {len(weakenings)} "
              f"weakenings (power.md has every scenario's figures)")
    print(f"-> {args.out / 'claims.md'}")
    return 0


def _interrupted(reason: str, table, total: int, status: int) -> int:
    print(f"error: {reason}; {len(table.done_ids())} of {total} runs are in {table.path}: run "
          f"again with --resume for the rest", file=sys.stderr)
    return status

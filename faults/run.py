"""Run the fault-injection suite and write ``docs/reliability.md``.

    python faults/run.py [--quick] [--case NAME ...] [--out docs/reliability.md] [--json results.json]
    python faults/run.py --from-json results.json --out docs/reliability.md   # re-render only

``--quick`` runs the handful of most important faults (what ``test/test_faults.py`` asserts);
the default runs them all (about 5 min on 2 cores) and writes ``docs/reliability.md``. Exit code 1 if
any case failed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

if __package__ in (None, ""):  # `python faults/run.py`: make the checkout importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="faults_log_"))

from coupled_ds_ros.tools.domains import claim_domain
from faults.cases import Case, Outcome, catalogue


def select(quick: bool, names: list[str] | None) -> list[Case]:
    cases = catalogue()
    if names:
        known = {c.name for c in cases}
        unknown = sorted(set(names) - known)
        if unknown:
            raise SystemExit(f"unknown case(s) {unknown}; known: {sorted(known)}")
        return [c for c in cases if c.name in names]
    return [c for c in cases if c.quick] if quick else cases


def run_cases(cases: list[Case], progress: bool = True) -> list[Outcome]:
    """Run ``cases`` (each on a fresh rclpy context); a case that raises is a failed outcome."""
    import rclpy
    from rclpy.context import Context

    from coupled_ds_ros.core.coupled_ds import CoupledDS
    from coupled_ds_ros.core.demonstration import load_demonstration
    from coupled_ds_ros.paths import config_file

    ds = CoupledDS.fit(load_demonstration(config_file("default_demo.csv")))
    outcomes = []
    for case in cases:
        t0 = time.monotonic()
        # a domain of the case's own (its processes inherit it): nothing of another run or an earlier case's
        # killed processes on it (tools/domains.py; 2 min of rest: a case's in-process nodes may outlive it)
        domain = claim_domain(cool_down_s=120.0)
        os.environ["ROS_DOMAIN_ID"] = str(domain.domain_id)
        ctx = None
        if case.in_process:
            ctx = Context()
            rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
        try:
            outcome = case.run(ctx, ds)
        except Exception as exc:
            outcome = Outcome(case.name, case.group, failures=[f"raised {type(exc).__name__}: {exc}"],
                              notes=traceback.format_exc(limit=3).replace("\n", " "))
        finally:
            if ctx is not None:
                rclpy.try_shutdown(context=ctx)
            domain.release()
        outcome.measured["wall_s"] = round(time.monotonic() - t0, 1)
        outcomes.append(outcome)
        if progress:
            verdict = "ok  " if outcome.passed else "FAIL"
            print(f"{verdict} {case.name:32s} {outcome.measured['wall_s']:5.1f} s  {'; '.join(outcome.failures)}",
                  flush=True)
    return outcomes


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="faults/run.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="only the most important faults")
    parser.add_argument("--case", action="append", help="run only this case (repeatable)")
    parser.add_argument("--out", type=Path,
                        help="write the Markdown report here (default for a full run: docs/reliability.md)")
    parser.add_argument("--json", type=Path, help="write the raw outcomes as JSON here")
    parser.add_argument("--from-json", type=Path, help="do not run: rebuild the report from a --json file")
    args = parser.parse_args(argv)
    if args.from_json:
        from faults.report import outcome_from_dict, write_report

        outcomes = [outcome_from_dict(d) for d in json.loads(args.from_json.read_text())]
        elapsed_s = sum(float(o.measured.get("wall_s", 0.0)) for o in outcomes)
        write_report(args.out or Path("docs/reliability.md"), outcomes, quick=False, elapsed_s=elapsed_s)
        return 0
    if args.out is None and not (args.quick or args.case or args.from_json):
        args.out = Path(__file__).resolve().parent.parent / "docs" / "reliability.md"
    cases = select(args.quick, args.case)
    t0 = time.monotonic()
    outcomes = run_cases(cases)
    elapsed_s = time.monotonic() - t0
    from faults.report import outcome_dict, write_report

    if args.out:
        shown = (" --quick" if args.quick else "") + "".join(f" --case {c}" for c in args.case or [])
        write_report(args.out, outcomes, quick=args.quick or bool(args.case), elapsed_s=elapsed_s, args=shown)
        print(f"wrote {args.out}")
    if args.json:
        args.json.write_text(json.dumps([outcome_dict(o) for o in outcomes], indent=2, default=str) + "\n")
    failed = [o.name for o in outcomes if not o.passed]
    print(f"{len(outcomes) - len(failed)}/{len(outcomes)} cases passed in {elapsed_s:.0f} s"
          + (f"; failed: {failed}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

"""Validation and stability report: runs the validation studies (scripts/validation/), compares
them with references nobody here wrote, and writes docs/validation.md with its figures
(docs/validation/*.png) and numbers (docs/validation/results.json).

    python scripts/validate.py            # the full report
    python scripts/validate.py --quick    # a coarse version
    python scripts/validate.py --analyse-only   # rewrite the report from the runs already there
    python scripts/validate.py --list     # the runs, one a line

Every run is one HDF5 file in the work folder (default build/validation, or build/validation-quick),
named from what it varies. A run whose file is there, finished (completed or diverged: divergence is
a result here) and holds the same resolved case is not run again, so the command resumes. Runs go on
a pool of `-j` processes with one Numba thread each, so their wall times are comparable.

Methods are compared by `method.preset`: consistent (the default), zhang-wan-2012 (the paper's
improved MPS) and koshizuka-oka-1996 (the standard MPS). References: p = rho g (h - y)
(hydrostatics); Martin & Moyce (1952) surge front; the linear natural period omega^2 = g k tanh(k h);
the paper's P1 features (Zhang & Wan 2012).
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from validation.convergence import Convergence  # noqa: E402
from validation.dam_break import DamBreak  # noqa: E402
from validation.hydrostatics import Hydrostatics  # noqa: E402
from validation.natural_period import NaturalPeriod  # noqa: E402
from validation.paper_cases import PaperCases  # noqa: E402
from validation.runner import FULL, QUICK, ROOT, Context, Plan, Run, Study, code_version, execute, unique  # noqa: E402
from validation.seismic import Seismic  # noqa: E402
from validation.shapes import Shapes  # noqa: E402
from validation.speed_accuracy import SpeedAccuracy  # noqa: E402
from validation.stability import Gamma, Stability  # noqa: E402
from validation.stability_map import StabilityMap  # noqa: E402
from validation.still_water import StillWater  # noqa: E402


def studies() -> list[Study]:
    """The report's sections, in order (a study may read the results of those before it)."""
    return [
        Hydrostatics(),
        DamBreak(),
        NaturalPeriod(),
        PaperCases(),
        Stability(),
        Gamma(),
        StillWater(),
        StabilityMap(),
        SpeedAccuracy(),
        Convergence(),
        Shapes(),
        Seismic(),
    ]


def all_runs(plan: Plan, chosen: Sequence[Study]) -> list[Run]:
    return unique([run for study in chosen for run in study.runs(plan)])


def report(plan: Plan, chosen: Sequence[Study], folder: Path, docs: Path, command: str) -> dict:
    """Write the report. A study whose runs are not all finished yet (or that needs the results of
    one of those) gets a section saying what it waits for, so a long plan can be reported as it
    goes and completed by running the same command again."""
    figures = docs / "validation"
    figures.mkdir(parents=True, exist_ok=True)
    ctx = Context(plan=plan, folder=folder, figures=figures)
    ctx.results.update(version=code_version(), date=datetime.date.today().isoformat(), quick=plan.quick)
    md = [
        "# Validation and stability report\n",
        f"Made with {ctx.results['version']} on {ctx.results['date']} by `{command}`"
        f"{' (quick mode: coarse, short runs; not the published numbers)' if plan.quick else ''}. "
        "Every run used one Numba thread, several runs at a time on a 2-core machine, so wall times "
        "compare with each other but are not a benchmark (see `scripts/bench.py`). Numbers: "
        "`docs/validation/results.json`.\n",
    ]
    pending: list[str] = []
    for number, study in enumerate(chosen, start=1):
        waiting = [r.name for r in study.runs(plan) if not ctx.finished(r)]
        section = None
        if not waiting or (study.partial and len(waiting) < len(study.runs(plan))):
            try:
                section = study.analyse(ctx)
            except KeyError as error:  # the results of a study that is itself waiting
                waiting = [f"the results of study {error}"]
        if section is None:
            pending.append(study.name)
            section = (
                f"## {study.name.replace('_', ' ').capitalize()}\n\n"
                f"Not in this report yet: {len(waiting)} of its runs are not finished "
                f"({', '.join(f'`{w}`' for w in waiting[:6])}{', ...' if len(waiting) > 6 else ''}). "
                f"`{command}` runs them and completes the section.\n"
            )
        md.append(section.replace("## ", f"## {number}. ", 1))
    ctx.results["pending"] = pending
    (docs / "validation.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    (figures / "results.json").write_text(json.dumps(ctx.results, indent=1, default=float) + "\n", encoding="utf-8")
    return ctx.results


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a coarse version")
    parser.add_argument("-j", "--jobs", type=int, default=2, help="runs at a time (one Numba thread each)")
    parser.add_argument("--work", type=Path, default=None, help="folder of the run files")
    parser.add_argument("--docs", type=Path, default=ROOT / "docs", help="where validation.md goes")
    parser.add_argument("--analyse-only", action="store_true", help="write the report from the runs already there")
    parser.add_argument("--list", action="store_true", help="list the runs and exit")
    parser.add_argument(
        "--study", action="append", default=[], metavar="NAME", help="run only these studies (repeatable)"
    )
    args = parser.parse_args(argv)
    plan = QUICK if args.quick else FULL
    folder = args.work or ROOT / "build" / ("validation-quick" if args.quick else "validation")
    known = {study.name: study for study in studies()}
    unknown = [name for name in args.study if name not in known]
    if unknown:
        parser.error(f"unknown study {unknown[0]!r}; the studies are: {', '.join(known)}")
    selected = [known[name] for name in args.study] if args.study else list(known.values())
    runs = all_runs(plan, selected)
    if args.list:
        for run in runs:
            print(run.name, run.case_file, "(file dt removed)" if run.adaptive else "", " ".join(run.overrides))
        return 0
    if not args.analyse_only:
        execute(runs, folder, max(1, args.jobs))
    command = "python scripts/validate.py" + (" --quick" if args.quick else "")
    docs = args.docs if not args.quick or args.docs != ROOT / "docs" else folder / "docs"
    results = report(plan, list(known.values()), folder, docs, command)
    if results["pending"]:
        print(f"validate: sections still waiting for runs: {', '.join(results['pending'])}")
    print(f"validate: wrote {docs / 'validation.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

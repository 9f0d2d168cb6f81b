"""Speed of this version of mps-cli against another, both in one process, in alternate blocks of steps.

    python scripts/compare_versions.py REF [CASE] [--from RUN.h5 --at 4.0] [--set key=value ...]
                                       [--block 20] [--blocks 30] [--warmup 30]

REF is a git revision of this repository (its `mps_cli/` is taken with `git archive`) or a folder
that holds an `mps_cli` package. The reference package is copied, its imports renamed, to
`mps_cli_reference` in a folder of the system's temporary directory named after REF's content
(so its compiled Numba kernels are cached there for the next comparison), and one solver of each
version is made for the case (default: the paper's case 1). Both start from the same state (from
rest, or the frame of `--from RUN.h5` nearest `--at`), take `--warmup` steps, then `--blocks`
blocks of `--block` steps each, the reference first in each pair. Prints the median ms per step of
each version, the median and quartiles of the ratio this / reference over the pairs of blocks,
and whether the two solvers still hold the same positions to the last bit.

Why: on the shared 2-core development machine the speed changes by tens of percent from minute
to minute, so two versions timed in processes one after the other differ by more than most
changes do (case 1 in eight alternated pairs of runs: ratios from 0.82 to 1.28). Blocks of 20
steps alternated in one process share the machine's drift; their ratio's quartiles lie within a
few percent. The Numba thread count is NUMBA_NUM_THREADS (all cores when unset).
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import io
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from mps_cli.case import CaseError, load_case
from mps_cli.run import make_solver

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = "mps_cli_reference"


def reference_package(ref: str) -> Path:
    """A folder holding `mps_cli_reference`: REF's `mps_cli` package with every import of
    `mps_cli` renamed. Files keep their content and so their cache: a second comparison with the
    same REF compiles nothing."""
    sources = _sources(ref)
    digest = hashlib.sha256(b"".join(name.encode() + data for name, data in sorted(sources.items()))).hexdigest()[:16]
    folder = Path(tempfile.gettempdir()) / f"mps-cli-reference-{digest}"
    package = folder / REFERENCE
    for name, data in sources.items():
        target = package / name
        if name.endswith(".py"):
            data = re.sub(rb"\bmps_cli\b", REFERENCE.encode(), data)
        if not target.exists() or target.read_bytes() != data:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
    return folder


def _sources(ref: str) -> dict[str, bytes]:
    """The files of REF's `mps_cli` package, by path inside it."""
    folder = Path(ref)
    if (folder / "mps_cli" / "__init__.py").is_file():
        root = folder / "mps_cli"
        return {
            str(path.relative_to(root)): path.read_bytes()
            for path in root.rglob("*")
            if path.is_file() and "__pycache__" not in path.parts
        }
    try:
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", "--format=tar", ref, "mps_cli"],
            check=True,
            capture_output=True,
        ).stdout
    except (subprocess.CalledProcessError, FileNotFoundError) as error:
        raise ValueError(
            f"REF {ref!r} is neither a folder with an mps_cli package nor a git revision of {ROOT}"
        ) from error
    files = {}
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        for member in tar.getmembers():
            if member.isfile():
                files[member.name.removeprefix("mps_cli/")] = tar.extractfile(member).read()
    return files


def _blocks(solvers: list, block: int, blocks: int) -> list[list[float]]:
    """Seconds per step of each solver in each block, the solvers taking turns."""
    times: list[list[float]] = [[] for _ in solvers]
    for _ in range(blocks):
        for k, solver in enumerate(solvers):
            start = time.perf_counter()
            for _ in range(block):
                solver.step()
            times[k].append((time.perf_counter() - start) / block)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("ref", help="a git revision, or a folder holding an mps_cli package")
    parser.add_argument("case", nargs="?", default=str(ROOT / "cases" / "case1.toml"))
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--from", dest="start_run", type=Path, default=None, help="start from a frame of this run")
    parser.add_argument("--at", type=float, default=0.0, help="with --from: the frame nearest this time (s)")
    parser.add_argument("--block", type=int, default=20, help="steps per block")
    parser.add_argument("--blocks", type=int, default=30, help="blocks of each version")
    parser.add_argument("--warmup", type=int, default=30, help="untimed steps of each version first")
    args = parser.parse_args()
    if min(args.block, args.blocks) < 1 or args.warmup < 0:
        parser.exit(2, "compare_versions.py: --block and --blocks must be at least 1 and --warmup at least 0.\n")
    try:
        case = load_case(args.case, args.overrides)
        folder = reference_package(args.ref)
    except (CaseError, ValueError) as error:
        parser.exit(2, f"compare_versions.py: {error}\n")
    sys.path.insert(0, str(folder))
    reference_case = importlib.import_module(f"{REFERENCE}.case")
    reference_run = importlib.import_module(f"{REFERENCE}.run")
    from bench import start_from_frame  # scripts/ is this script's folder

    reference = reference_run.make_solver(reference_case.load_case(args.case, args.overrides))
    this = make_solver(case)
    solvers = [reference, this]
    if args.start_run is not None:
        for solver in solvers:
            try:
                start_from_frame(solver, args.start_run, args.at)
            except ValueError as error:
                parser.exit(2, f"compare_versions.py: {error}\n")
    for solver in solvers:
        for _ in range(args.warmup):
            solver.step()
    old, new = _blocks(solvers, args.block, args.blocks)
    ratios = [b / a for a, b in zip(old, new, strict=True)]
    low, high = np.percentile(ratios, [25, 75])
    same = np.array_equal(reference.particles.position, this.particles.position)
    print(f"case: {case.title}; Numba threads: {numba.get_num_threads()}; {args.blocks} blocks of {args.block} steps")
    print(f"reference {args.ref}: median {1e3 * statistics.median(old):.3f} ms per step")
    print(f"this version: median {1e3 * statistics.median(new):.3f} ms per step")
    median = statistics.median(ratios)
    print(f"this / reference, per pair of blocks: median {median:.3f}, quartiles {low:.3f}-{high:.3f}")
    print(f"same positions to the last bit after {solvers[0].steps} steps: {'yes' if same else 'no'}")


if __name__ == "__main__":
    main()

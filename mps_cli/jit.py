"""The Numba options every kernel shares, in one place with the reasons.

- `cache`: compiled code is kept on disk, so a run starts in seconds rather than a minute.
- `error_model="numpy"`: a float division by zero gives inf or NaN, as in NumPy, instead of a
  ZeroDivisionError raised from inside a kernel (a traceback, not a diagnosis); the solver's check
  after each step then stops the run with a message. (Measured on the density kernel, it does
  not change the speed.)
- `reorder_sums`: LLVM may reassociate sums (round-off only) to split them into vector lanes.
  Unlike full fastmath it keeps NaN and infinity, which the CG's stopping test must see.
- `fused`: LLVM may fuse a * b + c into one instruction with one rounding (round-off only). The
  order of every sum stays as written, so a pair sum skips a pair beyond r_e and adds nothing
  for it, bit for bit: the sums on a list filtered to r_e equal those on the longer list, which
  reassociated sums (their vector lanes fall differently) do not. (A pair within one rounding of
  r_e may be tested otherwise by the unfused filter; its weight there is zero to round-off.)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba import njit

REORDER_SUMS = {"reassoc", "contract"}
FUSED = {"contract"}


def compiled(
    parallel: bool = False, reorder_sums: bool = False, fused: bool = False
) -> Callable[[Callable[..., Any]], Any]:
    """Decorator: compile a function that takes arrays and scalars only."""
    fastmath = REORDER_SUMS if reorder_sums else FUSED if fused else False
    return njit(cache=True, error_model="numpy", parallel=parallel, fastmath=fastmath)

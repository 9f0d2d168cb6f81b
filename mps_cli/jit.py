"""The Numba options every kernel shares, in one place with the reasons.

- `cache`: compiled code is kept on disk, so a run starts in seconds rather than a minute.
- `error_model="numpy"`: a float division by zero gives inf or NaN, as in NumPy, instead of a
  ZeroDivisionError raised from inside a kernel (a traceback, not a diagnosis); the solver's check
  after each step then stops the run with a message. (Measured on the density kernel, it does
  not change the speed.)
- `reorder_sums`: LLVM may reassociate sums (round-off only) to split them into vector lanes.
  Unlike full fastmath it keeps NaN and infinity, which the CG's stopping test must see.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba import njit

REORDER_SUMS = {"reassoc", "contract"}


def compiled(parallel: bool = False, reorder_sums: bool = False) -> Callable[[Callable[..., Any]], Any]:
    """Decorator: compile a function that takes arrays and scalars only."""
    return njit(cache=True, error_model="numpy", parallel=parallel, fastmath=REORDER_SUMS if reorder_sums else False)

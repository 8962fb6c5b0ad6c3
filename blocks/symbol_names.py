"""Symbol names of compiled functions that differ between processes (numba issue #10486).

numba names the machine code of a compiled function ``<qualname>$<uid>``, with
``uid`` from a counter that starts at 1 in every process, and its disk cache keeps
those names. Two processes that compile two different functions of one qualname (the
per-block closures of ``ODE``, ``Function``, ``StateMachine``; a kernel factory's
``output``) at the same point of their compile order give both the same symbol. A
process that then has both in memory (one loaded from a cache, the other compiled
afresh, or both loaded) gets one body for the two: LLVM keeps the first definition
of a name, so a loop calls another block's kernel, with that block's offsets. The
result is wrong without an error, or memory is overwritten and the process crashes
later, anywhere.

Importing this module gives every function numba compiles from then on a uid of 63
random bits instead, so names from different processes differ (two of a million
functions share one with probability 5e-8). palpate's loops and kernel copies
record :data:`SCHEME` in their cache identities, so code cached under counter names
is never loaded beside it.
"""

from __future__ import annotations

import secrets
import warnings

import numba
from numba.core import bytecode

__all__ = ["SCHEME", "RandomUids"]

SCHEME = "random-uid-63"
"""Part of every cache identity palpate writes: code compiled under another naming scheme is not reused."""


class RandomUids:
    """An endless iterator of random 63-bit integers: numba's ``FunctionIdentity`` uids."""

    def __iter__(self) -> RandomUids:
        return self

    def __next__(self) -> int:
        return secrets.randbits(63)


if not hasattr(bytecode.FunctionIdentity, "_unique_ids"):
    warnings.warn(f"palpate: numba {numba.__version__} has no FunctionIdentity._unique_ids, so compiled functions "
                  "keep its per-process counter names, which can collide between cached and fresh code "
                  "(numba issue #10486): clear the caches (palpate cache dir, __pycache__) after each upgrade",
                  RuntimeWarning, stacklevel=2)
elif not isinstance(bytecode.FunctionIdentity._unique_ids, RandomUids):
    bytecode.FunctionIdentity._unique_ids = RandomUids()

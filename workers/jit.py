"""Compiled (numba) kernels' shared settings: cached on disk, parallel over the cores.

The threading layer is chosen from OpenMP, then numba's own work queue: the TBB that Debian
ships is older than numba accepts (it warns on every process start). OpenMP's threads wait
passively between kernels (unless ``OMP_WAIT_POLICY`` says otherwise, and if this process has
not started OpenMP before): spinning, they would take the cores the API, Redis and the other
workers share with them.
"""
from __future__ import annotations

import functools
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba  # noqa: E402

numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]

#: ``@parallel_kernel`` compiles a function whose ``numba.prange`` loops run on all cores.
parallel_kernel = functools.partial(numba.njit, parallel=True, cache=True)
#: ``@serial_kernel`` compiles a function that runs on one core (a loop with a carried state).
serial_kernel = functools.partial(numba.njit, cache=True)
#: ``@inline_kernel`` compiles a scalar helper inlined into its callers.
inline_kernel = functools.partial(numba.njit, cache=True, inline="always")

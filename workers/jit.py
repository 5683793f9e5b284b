"""Compiled (numba) kernels' shared settings: cached on disk, parallel over the cores.

The threading layer is chosen from OpenMP, then numba's own work queue: the TBB that Debian
ships is older than numba accepts (it warns on every process start).
"""
from __future__ import annotations

import functools

import numba

numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]

#: ``@parallel_kernel`` compiles a function whose ``numba.prange`` loops run on all cores.
parallel_kernel = functools.partial(numba.njit, parallel=True, cache=True)
#: ``@inline_kernel`` compiles a scalar helper inlined into its callers.
inline_kernel = functools.partial(numba.njit, cache=True, inline="always")

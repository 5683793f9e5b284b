"""One native thread inside a call, the previous pool size after it."""
from __future__ import annotations

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from workers.shared.threads import one_thread


def blas_threads() -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_blas_runs_on_one_thread_inside_and_as_before_after():
    np.ones((4, 4)) @ np.ones((4, 4))  # BLAS is loaded
    before = blas_threads()
    if not before:
        pytest.skip("numpy reports no BLAS pool")
    with one_thread("blas"):
        assert blas_threads() == [1] * len(before)
    assert blas_threads() == before

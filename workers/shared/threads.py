"""One thread for a native library inside a call: small array work runs faster without a pool."""
from __future__ import annotations

from functools import cache

from threadpoolctl import ThreadpoolController


@cache
def _threadpools() -> ThreadpoolController:
    """The process's thread pools, inspected once (each inspection scans the loaded libraries,
    which would dominate a call of a few milliseconds)."""
    return ThreadpoolController()


def one_thread(user_api: str):
    """Context in which ``user_api`` (``"openmp"`` or ``"blas"``) runs on one thread."""
    return _threadpools().limit(limits=1, user_api=user_api)

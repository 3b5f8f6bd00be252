"""One compute thread for OpenCV and the BLAS under numpy / scipy, wherever vision runs.

Each camera's vision runs on a thread of its own. OpenCV's and BLAS's worker pools on top of that
oversubscribe the SBC's cores: on the shared 2-core machine a rimmed frame's small dense factorisations took
~28 ms each with BLAS at two threads against 0.1–0.3 ms at one (notes in host/vision/README.md, "In the
daemon"). One thread also keeps the arithmetic's order, and so the results, the same on every machine.
The issue's speed figures (`make bench`) are for one thread too.
"""

from __future__ import annotations

from typing import Any


def one_thread() -> Any:
    """Pin OpenCV and BLAS to one thread from now on, process-wide (idempotent).

    Returns threadpoolctl's limiter; `with one_thread(): ...` restores the previous BLAS limits on exit
    (OpenCV's stays at one)."""
    import cv2
    from threadpoolctl import threadpool_limits

    cv2.setNumThreads(1)
    return threadpool_limits(1)

"""BLAS threads for calibkit's small dense problems.

Identification, PRESS selection and the closed-form starts work on matrices of a few hundred
rows by a few dozen columns. A multi-threaded BLAS (OpenBLAS, as numpy and scipy ship it) spends
longer waking and synchronising its threads than computing such products, and far longer when
another process holds a core: on a 2-core machine with one core busy, a TIAGo ``full``
identification took 443 ms with the default threads and 80 ms with one. So the hot entry points
run with one BLAS thread (through threadpoolctl, the maintained way to set it at run time), and
restore the caller's setting on return.

``CALIBKIT_BLAS_THREADS`` overrides the number (``0``: leave the BLAS alone).
"""

from __future__ import annotations

import functools
import os

_controller = None


def _limit():
    global _controller
    n = int(os.environ.get("CALIBKIT_BLAS_THREADS", "1") or 0)
    if n <= 0:
        return None
    if _controller is None:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    return _controller.limit(limits=n, user_api="blas")


def small_problem(func):
    """Decorator: run ``func`` with ``CALIBKIT_BLAS_THREADS`` (default 1) BLAS threads."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        ctx = _limit()
        if ctx is None:
            return func(*args, **kwargs)
        with ctx:
            return func(*args, **kwargs)

    return wrapper

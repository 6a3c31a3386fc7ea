"""Ctrl-C held while a parallel compiled kernel runs, and taken as soon as it returns.

A SIGINT that lands while numba's worker threads are inside a ``parallel=True`` kernel can
unwind the main thread (and free the kernel's arrays) while the workers still write to them: the
process then crashes (SIGSEGV) instead of exiting 130. :func:`deferred_interrupt` holds the
signal for the duration of such a call and raises the interrupt right after it, through the
handler that was in place.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

__all__ = ["deferred_interrupt"]


@contextmanager
def deferred_interrupt():
    """Run the block with SIGINT held; a Ctrl-C received meanwhile is raised when it ends.

    Outside the main thread (where Python cannot set signal handlers) the block runs as it is.
    The previous handler is put back and, after a held Ctrl-C, called (Python's default raises
    KeyboardInterrupt); with the signal ignored (``SIG_IGN``) nothing is raised.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = []
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if held and callable(previous):
            previous(signal.SIGINT, None)
        elif held and previous == signal.SIG_DFL:
            raise KeyboardInterrupt

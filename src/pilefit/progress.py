"""Progress of a long command on stderr, in the style of ``pilefit fit``.

``label: DONE/TOTAL texels, ELAPSED s, RATE texels/s``. On a terminal one line that updates in
place (``\\r``, at most every :data:`TTY_EVERY` seconds, and a newline at the end); otherwise
(a log file, a pipe) a full line at most every :data:`LOG_EVERY` seconds, and the last one.
Nothing at all when ``quiet``.
"""

from __future__ import annotations

import sys
import time

__all__ = ["Progress", "LOG_EVERY", "TTY_EVERY"]

#: Seconds between two lines when stderr is not a terminal.
LOG_EVERY = 5.0
#: Seconds between two updates of the line on a terminal.
TTY_EVERY = 0.2


class Progress:
    """A callable ``progress(done, total)`` that prints as the module says; :meth:`close` ends it.

    ``stream`` defaults to ``sys.stderr`` (looked up when printing, so a redirected stderr is
    used); ``clock`` is the time source (tests).
    """

    def __init__(self, label, quiet=False, stream=None, unit="texels", clock=time.perf_counter):
        self.label, self.quiet, self.unit, self.clock = label, bool(quiet), unit, clock
        self._stream = stream
        self.t0 = clock()
        self._last = None  # time of the last print
        self._pending = None  # (done, total) not printed yet
        self._open = False  # a \r line is on the terminal

    @property
    def stream(self):
        return sys.stderr if self._stream is None else self._stream

    def _tty(self):
        try:
            return self.stream.isatty()
        except (AttributeError, ValueError):
            return False

    def text(self, done, total):
        el = self.clock() - self.t0
        return (f"{self.label}: {done}/{total} {self.unit}, {el:.1f} s, "
                f"{done / max(el, 1e-9):.0f} {self.unit}/s")

    def _print(self, done, total):
        if self._tty():
            print(f"\r{self.text(done, total)}", end="", file=self.stream, flush=True)
            self._open = True
        else:
            print(self.text(done, total), file=self.stream, flush=True)
        self._last = self.clock()
        self._pending = None

    def __call__(self, done, total):
        if self.quiet:
            return
        now = self.clock()
        every = TTY_EVERY if self._tty() else LOG_EVERY
        if self._last is None or now - self._last >= every or done >= total:
            self._print(done, total)
        else:
            self._pending = (done, total)

    def close(self):
        """Print the last state if it was held back, and end the terminal line."""
        if self.quiet:
            return
        if self._pending is not None:
            self._print(*self._pending)
        if self._open:
            print(file=self.stream, flush=True)
            self._open = False

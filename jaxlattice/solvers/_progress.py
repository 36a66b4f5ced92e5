"""Progress of long iterative solves: iteration, residual and an estimate of the time left,
printed on the terminal from inside the compiled loop.

The loops (:func:`~jaxlattice.solvers._cg.conjugate_gradient`, the L-BFGS minimisers) call
:func:`report` every :data:`EVERY` iterations through ``jax.debug.callback`` when a solve
was compiled with progress on (``jl.solve(..., progress=True)``, ``jaxlattice run``); the
host side prints one line, rewritten in place, once the solve has run longer than its delay
(a few seconds: short solves stay silent), and ends it when the solve returns. The line
is rewritten in place on a terminal and in a Jupyter notebook, which render the carriage
return; any other stream (a log file, a pipe, a script's redirected stderr) gets plain
lines instead, one every :data:`PLAIN_EVERY` seconds: a log keeps one line per report and
no carriage returns (:func:`jaxlattice._files.plain_lines`, the one rule for the command
line and Python).

The estimate assumes the residual keeps falling at its average logarithmic rate so far:
``t_left = t (log r - log tol) / (log r_0 - log r)``.

What it prints never decides an answer; the one piece of process state here is the open
report of the solve that is running (:class:`Report`, a context manager).
"""

from __future__ import annotations

import math
import sys
import threading
import time

from .._files import plain_lines

__all__ = ["EVERY", "DELAY", "PLAIN_EVERY", "Report", "report"]

#: iterations between two reports from inside the loop
EVERY = 25
#: seconds a solve runs before its progress is shown (``progress=True``)
DELAY = 3.0
#: seconds between two plain lines (a stream that is neither a terminal nor a notebook)
PLAIN_EVERY = 10.0

_LOCK = threading.Lock()
_OPEN: list = []  # the reports of the solves running now (innermost last)


class Report:
    """The progress line of one solve (a context manager): ``tol`` is the solve's target,
    ``delay`` the seconds before anything is printed, ``stream`` where (stderr). ``plain``:
    newline-terminated lines, one every :data:`PLAIN_EVERY` seconds, instead of one line
    rewritten in place; ``None``: :func:`jaxlattice._files.plain_lines` of ``stream``.
    ``batched``: the reports come from the entries of a vmapped solve (a sweep), each
    entry calling on its own: the line shows the highest iteration and the largest
    residual of the entries at it (the entries that have stopped are left out)."""

    def __init__(self, tol: float, delay: float = DELAY, stream=None, label: str = "",
                 plain: bool | None = None, batched: bool = False):
        self.tol, self.delay, self.label = float(tol), float(delay), label
        self.batched = bool(batched)
        self.top = (-1, 0.0)  # batched: the highest iteration reported, its worst residual
        self.stream = sys.stderr if stream is None else stream
        self.plain = plain_lines(self.stream) if plain is None else bool(plain)
        self.start = time.perf_counter()
        self.first = None
        self.started = False  # whether the loop has reported yet
        self.shown = False
        self.last = None  # when the last plain line was written

    def __enter__(self) -> Report:
        with _LOCK:
            _OPEN.append(self)
        return self

    def __exit__(self, *exc) -> None:
        with _LOCK:
            if self in _OPEN:
                _OPEN.remove(self)
        if self.shown and not self.plain:  # close the line rewritten in place
            self.stream.write("\n")
            self.stream.flush()

    def line(self, iteration: int, residual: float) -> str:
        """The text of one report."""
        t = time.perf_counter() - self.start
        text = (f"{self.label}iteration {iteration}, residual {residual:.2e} (tol "
                f"{self.tol:.0e}), {t:.0f} s")
        r0 = self.first
        if r0 is not None and 0 < residual < r0 and residual > self.tol and iteration > 0:
            rate = math.log(r0 / residual)
            left = t * math.log(residual / self.tol) / rate
            text += f", about {left:.0f} s left"
        return text

    def show(self, iteration: int, residual: float) -> None:
        if self.batched:
            top, worst = self.top
            if iteration < top:  # an entry that has stopped (its count is frozen)
                return
            residual = max(residual, worst) if iteration == top else residual
            self.top = (iteration, residual)
        now = time.perf_counter()
        if not self.started:  # the clock starts with the loop (a compile before it is
            self.started, self.start = True, now  # not the solve's time)
        if self.first is None and math.isfinite(residual) and residual > 0:
            self.first = residual
        if now - self.start < self.delay:
            return
        if self.plain:
            if self.last is not None and now - self.last < PLAIN_EVERY:
                return
            self.last = now
            self.stream.write(self.line(iteration, residual) + "\n")
        else:
            self.stream.write("\r" + self.line(iteration, residual).ljust(72))
        self.shown = True
        self.stream.flush()


def report(iteration, residual) -> None:
    """Host side of the loops' callback: show the numbers on the running solve's line
    (nothing when no solve with progress is open, e.g. a batch entry of a sweep)."""
    with _LOCK:
        rep = _OPEN[-1] if _OPEN else None
    if rep is None:
        return
    it = int(getattr(iteration, "item", lambda: iteration)())
    res = float(getattr(residual, "item", lambda: residual)())
    rep.show(it, res)


def monitor_in_loop(iteration, residual) -> None:
    """Inside a compiled loop: call :func:`report` every :data:`EVERY` iterations."""
    import jax

    def cb(_):
        jax.debug.callback(report, iteration, residual)
        return 0

    jax.lax.cond(iteration % EVERY == 0, cb, lambda _: 0, 0)

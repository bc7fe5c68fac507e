"""Progress of long work, so that nothing a user starts is silent for more than a few seconds.

Long-running core functions take ``progress``: a callable ``progress(done, total=None)`` called
as work advances (total None when it is open-ended, e.g. a least-squares search). This module
makes such callables:

* :func:`bar`: on a terminal a tqdm bar with rate and ETA; under CI or when the stream is not a
  terminal, a plain line at most every ``every_s`` seconds (and at the end);
* :func:`log_reporter`: for ROS nodes and other loggers, a line through ``log`` every
  ``every_s`` seconds with what is being done, the fraction done and the ETA.
"""
import os
import sys
import time

__all__ = ["bar", "log_reporter", "eta_text", "interactive"]


def interactive(stream=None):
    """True when progress may redraw a bar: a terminal, and not CI."""
    stream = stream or sys.stderr
    if os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no"):
        return False
    return bool(getattr(stream, "isatty", lambda: False)())


def eta_text(done, total, elapsed):
    """'3/10 (30 %), ETA 12 s' (or '3 done, 4.1 s' when total is unknown)."""
    if total:
        frac = min(max(done / total, 0.0), 1.0)
        eta = elapsed * (1.0 - frac) / frac if frac > 0 else float("nan")
        eta_s = f"ETA {eta:.0f} s" if eta == eta else "ETA unknown"
        return f"{done:g}/{total:g} ({100.0 * frac:.0f} %), {eta_s}"
    return f"{done:g} done, {elapsed:.1f} s"


class _Reporter:
    """progress(done, total=None) that emits a line at most every every_s seconds."""

    def __init__(self, emit, what, total, every_s):
        self.emit, self.what, self.total, self.every_s = emit, what, total, every_s
        self.t0 = time.monotonic()
        self.last = -float("inf")

    def __call__(self, done, total=None):
        total = self.total if total is None else total
        now = time.monotonic()
        finished = total is not None and done >= total
        if finished or now - self.last >= self.every_s:
            self.last = now
            self.emit(f"{self.what}: {eta_text(done, total, now - self.t0)}")

    def close(self):
        pass


class _Bar:
    """progress(done, total=None) drawing a tqdm bar (total may arrive with the first call)."""

    def __init__(self, what, total, stream):
        from tqdm import tqdm
        self._bar = tqdm(total=total, desc=what, file=stream, dynamic_ncols=True, leave=True)

    def __call__(self, done, total=None):
        if total is not None and total != self._bar.total:
            self._bar.total = total
        self._bar.n = done
        self._bar.refresh()
        if self._bar.total is not None and done >= self._bar.total:
            self.close()

    def close(self):
        self._bar.close()


def bar(what, total=None, stream=None, every_s=2.0):
    """A progress callable for command-line work: a tqdm bar on a terminal, plain lines
    (``what: 3/10 (30 %), ETA 12 s``) elsewhere. Call ``.close()`` when the work ends early."""
    stream = stream or sys.stderr
    if interactive(stream):
        return _Bar(what, total, stream)
    return _Reporter(lambda line: print(line, file=stream, flush=True), what, total, every_s)


def log_reporter(log, what, total=None, every_s=3.0):
    """A progress callable for nodes: ``log(line)`` every ``every_s`` seconds (and at the end)."""
    return _Reporter(log, what, total, every_s)

"""A small progress display for long command-line runs (no third-party package).

On a terminal it redraws one line in place: a bar, rows done of the total,
failures, the rate (rows/s) and the remaining time.  When the stream is not a
terminal (a log file, CI, a pipe) it prints plain lines instead, at most one
every ``interval`` seconds plus the final one, so logs stay readable.  Output
goes to the stream given (stderr for ``batch``) and never to stdout.
"""

from __future__ import annotations

import sys
import time


def format_duration(seconds: float) -> str:
    """'42s', '3m05s', '2h07m' for a duration in seconds (negative or unknown -> '?')."""
    if seconds is None or seconds != seconds or seconds < 0 or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


class Progress:
    """Rows done of ``total``; call :meth:`update` as rows finish and :meth:`close` at the end.

    total: number of rows; label: text in front; stream: where to write
    (default ``sys.stderr``); tty: force the terminal (True) or plain-line (False)
    style, default ``stream.isatty()``; interval: seconds between plain lines;
    width: bar characters.  The rate counts only rows finished in this run
    (``skipped`` rows, e.g. already done by an earlier run, are shown but not timed).
    """

    def __init__(
        self,
        total: int,
        label: str = "",
        stream=None,
        tty: bool | None = None,
        interval: float = 5.0,
        width: int = 28,
        skipped: int = 0,
    ):
        self.total = int(total)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        if tty is None:
            isatty = getattr(self.stream, "isatty", None)
            tty = bool(isatty and isatty())
        self.tty = tty
        self.interval = float(interval)
        self.width = int(width)
        self.skipped = int(skipped)
        self.done = int(skipped)
        self.failed = 0
        self.t0 = time.monotonic()
        self._last = None  # time of the last plain line / redraw
        self._shown = None  # (done, failed) last drawn
        self._closed = False

    def update(self, done: int = 0, failed: int = 0) -> None:
        """Add ``done`` finished rows, ``failed`` of which failed, and redraw if due."""
        self.done += int(done)
        self.failed += int(failed)
        now = time.monotonic()
        due = self._last is None or now - self._last >= (0.2 if self.tty else self.interval)
        if due or self.done >= self.total:
            self._draw(now)

    def line(self, now: float | None = None) -> str:
        """The status text: 'label 12/100 (1 failed) 3.4 rows/s ETA 26s'."""
        now = time.monotonic() if now is None else now
        elapsed = now - self.t0
        timed = self.done - self.skipped
        rate = timed / elapsed if elapsed > 0 and timed > 0 else 0.0
        left = self.total - self.done
        eta = left / rate if rate > 0 else None
        parts = [f"{self.label} " if self.label else "", f"{self.done}/{self.total}"]
        if self.failed:
            parts.append(f" ({self.failed} failed)")
        parts.append(f" {rate:.2f} rows/s" if rate else " -- rows/s")
        parts.append(f" ETA {format_duration(eta)}" if left else f" in {format_duration(elapsed)}")
        return "".join(parts)

    def _draw(self, now: float) -> None:
        self._last = now
        self._shown = (self.done, self.failed)
        text = self.line(now)
        if self.tty:
            frac = self.done / self.total if self.total else 1.0
            full = int(round(frac * self.width))
            bar = "#" * full + "-" * (self.width - full)
            self.stream.write(f"\r[{bar}] {text}\x1b[K")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        """Draw the final state (once) and end the terminal line."""
        if self._closed:
            return
        self._closed = True
        if self._shown != (self.done, self.failed):
            self._draw(time.monotonic())
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()

"""Progress on stderr: :class:`Progress`, a minimal bar shown only on a terminal and only once
the work has taken longer than a second; :class:`StderrProgress`, timestamped lines for
long symbolic stages (derive, analyze, compare)."""

from __future__ import annotations

import math
import sys
import threading
import time
from typing import TextIO


class Progress:
    """``done`` of ``total`` units of work: on a terminal (``enabled``) a bar redrawn in
    place once ``delay`` seconds have passed; elsewhere (a pipe, a log file) one line
    ``label: done/total (p%) [t s, eta s]`` once ``line_delay`` seconds have passed and
    then at most every ``interval`` seconds, so a long loop is never silent."""

    def __init__(
        self,
        total: int,
        label: str = "",
        *,
        stream: TextIO | None = None,
        delay: float = 1.0,
        line_delay: float = 5.0,
        interval: float = 10.0,
    ) -> None:
        self.total = max(total, 1)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()
        self.delay = delay
        self.line_delay, self.interval = line_delay, interval
        self._next_line = self.start + line_delay
        self.shown = False

    def _line(self, done: int) -> None:
        now = time.perf_counter()
        if now < self._next_line or done >= self.total:
            return
        self._next_line = now + self.interval
        elapsed = now - self.start
        frac = done / self.total
        eta = f", eta {elapsed / frac - elapsed:.0f} s" if frac > 0 else ""
        self.stream.write(f"{self.label}: {done}/{self.total} ({100 * frac:.0f}%) [{elapsed:.1f} s{eta}]\n")
        self.stream.flush()

    def __call__(self, done: int) -> None:
        if not self.enabled:
            self._line(done)
            return
        elapsed = time.perf_counter() - self.start
        if elapsed < self.delay and done < self.total:
            return
        frac = done / self.total
        width = 30
        bar = "#" * int(frac * width)
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        self.stream.write(f"\r{self.label} [{bar:<{width}}] {done}/{self.total}  {elapsed:5.1f}s  eta {eta:4.1f}s")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


class StderrProgress:
    """Progress lines ``derive [12.3 s] message`` on stderr, once ``delay`` seconds have passed
    (a derivation that finishes quickly prints nothing). The stage in progress when the delay
    runs out is shown then, by a timer, so a long single stage is announced while it runs."""

    def __init__(self, label: str = "derive", *, delay: float = 2.0, stream=None) -> None:
        self.label, self.delay = label, delay
        self.stream = stream
        self.start = time.perf_counter()
        self._pending: str | None = None
        self._timer: threading.Timer | None = None
        self._lock = threading.Lock()

    def _write(self, message: str) -> None:
        elapsed = time.perf_counter() - self.start
        stream = self.stream if self.stream is not None else sys.stderr
        stream.write(f"{self.label} [{elapsed:6.1f} s] {message}\n")
        stream.flush()

    def _flush_pending(self) -> None:
        with self._lock:
            if self._pending is not None:
                self._write(self._pending)
                self._pending = None

    def __call__(self, message: str) -> None:
        with self._lock:
            elapsed = time.perf_counter() - self.start
            if elapsed >= self.delay:
                self._pending = None
                self._write(message)
                return
            self._pending = message
            if self._timer is None and math.isfinite(self.delay):  # delay = inf: never shown, no timer
                self._timer = threading.Timer(self.delay - elapsed, self._flush_pending)
                self._timer.daemon = True
                self._timer.start()

    def close(self) -> None:
        """Drop a line not shown yet (the work finished before the delay)."""
        with self._lock:
            self._pending = None
            if self._timer is not None:
                self._timer.cancel()

    def __enter__(self) -> StderrProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

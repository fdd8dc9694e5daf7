"""Progress of long work on stderr (every command with ``--quiet``: the CLI and the studies)."""

from __future__ import annotations

import math
import re
import sys
import time


class Progress:
    """Progress of long work on stderr: on a terminal one line rewritten in place (with a bar for
    "[k/n ..." messages); otherwise (a log file, a pipe) one time-stamped line per message, at most
    one every :attr:`interval_s` seconds, so a redirected run still shows it is alive."""

    interval_s = 5.0

    def __init__(self) -> None:
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self.last_line = -math.inf
        self.pending = ""

    def __call__(self, msg: str) -> None:
        now = time.perf_counter()
        if not self.tty:
            self.pending = msg
            if now - self.last_line >= self.interval_s:
                self._line(now)
            return
        counted = re.match(r"\[(\d+)/(\d+)", msg)  # "[k/n ...]": draw a bar in front
        bar = ""
        if counted and int(counted.group(2)) > 0:
            filled = int(24 * int(counted.group(1)) / int(counted.group(2)))
            bar = "|" + "#" * filled + "-" * (24 - filled) + "| "
        print(f"\r\x1b[2K{bar}{msg}", end="", file=sys.stderr, flush=True)
        self.pending = msg

    def _line(self, now: float) -> None:
        print(f"[{now - self.t0:7.1f} s] {self.pending}", file=sys.stderr, flush=True)
        self.last_line, self.pending = now, ""

    def done(self) -> None:
        """End the display: the terminal line is closed; a throttled last message is printed."""
        if self.tty:
            print(file=sys.stderr, flush=True)
        elif self.pending:
            self._line(time.perf_counter())


def progress(quiet: bool) -> Progress | None:
    """The progress display of a command; None with ``--quiet``."""
    return None if quiet else Progress()


def done(display: Progress | None) -> None:
    """End ``display`` (nothing with ``--quiet``)."""
    if display is not None:
        display.done()

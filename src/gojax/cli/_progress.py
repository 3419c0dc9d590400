"""A one-line progress bar on stderr for the commands that solve many trials."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """A minimal progress bar on stderr (one line, redrawn on a terminal)."""

    def __init__(self, total: int, quiet: bool = False):
        self.total, self.done, self.quiet = total, 0, quiet
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def show(self, what: str, final: bool = False):
        if self.quiet or not (self.tty or final):
            return
        width = 24
        filled = int(round(width * self.done / max(self.total, 1)))
        bar = "#" * filled + "-" * (width - filled)
        line = f"[{bar}] {self.done}/{self.total} {what} ({time.perf_counter() - self.t0:.0f} s)"
        if self.tty:
            print("\r" + line[:150].ljust(150), end="", file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)

    def step(self, what: str):
        self.done += 1
        self.show(what, final=True)

    def close(self):
        if not self.quiet and self.tty:
            print(file=sys.stderr)

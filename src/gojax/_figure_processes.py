"""The processes that draw a command's angles figures (:class:`FigureWorker`, :class:`FigurePool`):
each runs :mod:`gojax._drawing` as a script, fed the figures' data through a pipe, so that their
matplotlib import and drawing take another core while the command goes on."""

from __future__ import annotations

import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np

from . import _drawing
from ._drawing import ANGLE_LAYOUTS, plot_panels

__all__ = ["FigureWorker", "FigurePool"]


class FigureWorker:
    """A process that draws angles figures while the command goes on (on another core: its
    matplotlib import and drawing overlap the command's JAX import and solving).

    ``render(time, rows, curves, title, size)`` (the arguments of :func:`plot_panels` after its
    path) sends a figure to be drawn and returns its ticket; ``save(ticket, path)`` has it written
    into ``path`` once the command's folder is ready (it is drawn meanwhile), ``discard(ticket)``
    drops it, and ``draw(path, ...)`` renders and saves at once. ``close()`` waits for every
    figure saved and returns ``{path: error message}`` of those that could not be drawn or
    written. When the process cannot be started (or dies), the figures are drawn in this process
    instead, so a figure is never lost without a message."""

    def __init__(self, prepare=()):
        """``prepare``: ``(rows, size, titled)`` of the figures to come, whose panels the process
        builds and draws once as soon as it has started, before the first figure is sent."""
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-I", str(Path(_drawing.__file__).resolve())],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,  # its errors come back as answers (or, if it dies, from here)
            )
        except OSError:
            self._proc = None
        self._jobs = {}  # ticket -> the figure's arguments: drawn here if the process cannot
        self._saved = []  # (ticket, path) sent to the process, in order: one answer each
        self._failed = {}
        self._tickets = 0
        for rows, size, titled in prepare:
            self._send(("prepare", (tuple(rows), tuple(size), bool(titled))))

    def _send(self, message) -> bool:
        """Send ``message`` to the process; False when it is not running (any more)."""
        if self._proc is None:
            return False
        try:
            pickle.dump(message, self._proc.stdin)
            self._proc.stdin.flush()
            return True
        except OSError:  # the process died: this one draws from here on (the figures it left too)
            self._collect(self._stop())
            return False

    def render(self, time, rows, curves, title, size) -> int:
        """Start drawing the figure of :func:`plot_panels` (in the worker process: numpy arrays only
        cross over); returns its ticket for :meth:`save` or :meth:`discard`."""
        curves = [
            (label, colour, {k: None if v is None else np.asarray(v, float) for k, v in angles.items()})
            for label, colour, angles in curves
        ]
        job = (np.asarray(time, float), tuple(rows), curves, title, tuple(size))
        ticket = self._tickets
        self._tickets += 1
        self._jobs[ticket] = job
        self._send(("render", (ticket, job)))  # not sent: drawn here when saved
        return ticket

    def save(self, ticket: int, path) -> None:
        """Write the figure of ``ticket`` into ``path`` (after it is drawn)."""
        path = str(path)
        if self._send(("save", (ticket, path))):
            self._saved.append((ticket, path))
        else:
            self._draw_here(path, self._jobs.pop(ticket))

    def discard(self, ticket: int) -> None:
        """Drop the figure of ``ticket`` (its trial's results were not written)."""
        self._jobs.pop(ticket, None)
        self._send(("discard", ticket))

    def draw(self, path, time, rows, curves, title, size) -> None:
        """Draw the figure of :func:`plot_panels` into ``path``: :meth:`render` and :meth:`save`."""
        self.save(self.render(time, rows, curves, title, size), path)

    def _draw_here(self, path, job) -> None:
        try:
            plot_panels(path, *job)
        except Exception as e:  # noqa: BLE001 - reported by close()
            self._failed[path] = f"{type(e).__name__}: {e}"

    def _stop(self) -> dict:
        """End the process after its last figure: ``{path: None or error}`` of its answers."""
        proc, self._proc = self._proc, None
        answered = {}
        if proc is None:
            return answered
        try:
            proc.stdin.close()
        except OSError:
            pass
        try:
            for _ in self._saved:  # one answer per figure saved, in order
                path, error = pickle.load(proc.stdout)
                answered[path] = error
        except (EOFError, pickle.UnpicklingError, OSError):
            pass
        proc.kill()  # every figure answered: its exit is not waited for (a third of a second)
        proc.wait()
        proc.stdout.close()
        return answered

    def _collect(self, answered: dict) -> None:
        """The figures saved, after the process's ``answered``: its errors kept, those it did not
        answer (it ended before them) drawn here."""
        for ticket, path in self._saved:
            job = self._jobs.pop(ticket, None)
            if path not in answered:
                self._draw_here(path, job)
            elif answered[path] is not None:
                self._failed[path] = answered[path]
        self._saved = []

    def close(self) -> dict:
        """Wait for every figure saved; ``{path: message}`` of those that could not be drawn or written."""
        self._collect(self._stop())
        return dict(self._failed)


class FigurePool:
    """Figure processes (:class:`FigureWorker`), the figures dealt out to them in turn, with the
    same ``render``, ``save``, ``discard``, ``draw`` and ``close``: a command with many figures
    (a session of trials x models) draws them on more than one core. Each process costs its
    start (matplotlib's import, its panels: about 1 s of a core), so one more is worth it only
    for many figures (:meth:`add_process`)."""

    def __init__(self, prepare=()):
        """One process (:meth:`add_process` for more); ``prepare`` as for :class:`FigureWorker`."""
        self._prepare = list(prepare)
        self._workers = [FigureWorker(self._prepare)]
        self._turn = 0

    @classmethod
    def for_angles(cls, bilateral: bool) -> FigurePool:
        """One process for titled angles figures of both limbs (``bilateral``) or of one, their
        panels prepared (those of ``gojax solve``)."""
        return cls(prepare=[(*ANGLE_LAYOUTS[bool(bilateral)], True)])

    @classmethod
    def for_side(cls, side: str | None) -> FigurePool:
        """:meth:`for_angles` for ``gojax solve --side side``: one limb's figures for "right" or
        "left", both limbs' for "both" or None (the default)."""
        return cls.for_angles(side in (None, "both"))

    @property
    def processes(self) -> int:
        return len(self._workers)

    def add_process(self) -> None:
        """Start one more process (its panels prepared as the first's)."""
        self._workers.append(FigureWorker(self._prepare))

    def render(self, time, rows, curves, title, size) -> tuple[int, int]:
        """:meth:`FigureWorker.render` on the next process in turn; the ticket says which."""
        k = self._turn % len(self._workers)
        self._turn += 1
        return k, self._workers[k].render(time, rows, curves, title, size)

    def save(self, ticket: tuple[int, int], path) -> None:
        self._workers[ticket[0]].save(ticket[1], path)

    def discard(self, ticket: tuple[int, int]) -> None:
        self._workers[ticket[0]].discard(ticket[1])

    def draw(self, path, time, rows, curves, title, size) -> None:
        self.save(self.render(time, rows, curves, title, size), path)

    def close(self) -> dict:
        """Wait for every figure saved; ``{path: message}`` of those that could not be drawn or written."""
        failed = {}
        for w in self._workers:
            failed.update(w.close())
        return failed

"""What ``gojax solve`` leaves behind: result folders that are never a mix of two runs, and an
exit status that says whether everything, something or nothing was solved."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .._errors import CommandLineError
from ..solver import TOO_FEW_MARKERS
from ._exit import EXIT_ERROR, EXIT_NOTHING, EXIT_OK, EXIT_PARTIAL, EXIT_STATUS_HELP

__all__ = ["EXIT_ERROR", "EXIT_NOTHING", "EXIT_OK", "EXIT_PARTIAL", "EXIT_STATUS_HELP"]

#: The files gojax solve writes in a result folder; a new run removes a previous run's copies.
RESULT_FILES = (
    "angles.csv",
    "displacements.csv",
    "frames.csv",
    "q.npz",
    "kinematics.mot",
    "angles.png",
    "summary.json",
    "scene.npz",
    "vendor_comparison.png",
    "report.pdf",
    "report.png",
    "vendor_comparison_right.png",
    "vendor_comparison_left.png",
)


def check_writable(out: Path) -> None:
    """Create the output folder and write a probe file in it; CommandLineError if either fails."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".gojax-write-test-", dir=out)
        os.close(fd)
        os.remove(probe)
    except OSError as e:
        raise CommandLineError(
            f"the output folder {out} is not writable ({e.strerror or e}); choose another with --out"
        ) from None


def remove_previous(folder: Path) -> list[str]:
    """Delete the result files a previous run left in ``folder``; the names removed."""
    gone = []
    for name in RESULT_FILES:
        p = folder / name
        if p.is_file() or p.is_symlink():
            p.unlink()
            gone.append(name)
    return gone


def write_in_place(folder: Path, write, *args, **kwargs) -> None:
    """Call ``write(tmp, *args, **kwargs)`` on a fresh temporary folder beside ``folder``, then replace the
    previous run's result files in ``folder`` with the new ones. If ``write`` fails, the
    temporary folder is deleted and ``folder``'s previous results are removed too (so that
    they are not taken for this run's), and the error propagates."""
    folder.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".gojax-partial-", dir=folder))
    try:
        write(tmp, *args, **kwargs)
        remove_previous(folder)
        for p in sorted(tmp.iterdir()):
            os.replace(p, folder / p.name)
    except BaseException:
        remove_previous(folder)
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def edge_frames(sol) -> tuple[int, int]:
    """``(leading, trailing)``: the frames at the start and the end of a trial that have too few
    markers to be solved (the subject entering or leaving the capture volume, as in uncropped
    trials). They are outside the trial's solvable interval: reported, not counted unsolved."""
    short = np.asarray(sol.result) == TOO_FEW_MARKERS
    if short.all():
        return int(short.size), 0
    first, last = int(np.argmax(~short)), int(np.argmax(~short[::-1]))
    return first, last


def unsolved_frames(sol) -> int:
    """Frames inside the trial's solvable interval (between :func:`edge_frames`) that did not
    converge: a gap that left a segment with too few markers, or a frame that failed."""
    lead, trail = edge_frames(sol)
    ok = np.asarray(sol.converged, bool)
    inside = ok[lead : ok.size - trail]
    return int(np.sum(~inside))


def exit_status(solved_frames: int, incomplete: int) -> int:
    """:data:`EXIT_OK`, :data:`EXIT_PARTIAL` or :data:`EXIT_NOTHING` when, of the requested
    trial-model runs, ``incomplete`` failed or left frames unsolved, with
    ``solved_frames`` converged frames in all."""
    if solved_frames == 0:
        return EXIT_NOTHING
    return EXIT_PARTIAL if incomplete else EXIT_OK


def mm(x) -> str:
    """A marker RMS for the console: ``"12.34 mm"``, or ``"n/a"`` (never ``"nan mm"``)."""
    return f"{x:7.2f} mm" if x is not None and np.isfinite(x) else "    n/a   "

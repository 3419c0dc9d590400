"""Tiered compilation of the solver's programs: quick first, optimised once it pays.

A solver program compiles in seconds on a CPU, most of it LLVM's code generation. Compiled
without LLVM's optimisations (:data:`QUICK_OPTIONS`) it compiles about 40 % faster and solves
5-6x slower: the better choice for a program that will solve few frames (one short trial, the
first call in a session), the worse one for a program that solves many. So a program is
compiled *quick* while the frames solved with it stay under :data:`TIER_FRAMES`, counted over
processes in the program folder (:data:`TIERS_INDEX`), and *optimised* from then on, or at once
where its optimised program is ready: compiled in this process, or by an earlier one (noted in
the same file; JAX's persistent compilation cache holds the executable). This is renting before
buying: the time lost to the quick program never exceeds by much the compilation it saved.
:attr:`gojax.Solver.compilation` chooses ("tiered", the default; "optimised"; "quick"; a tiered
solve compiles the fallback methods' programs optimised at once, since their quick builds save
little: ``gojax.solver._solve._fallback_chunks``), and :mod:`gojax._cache` keeps the programs of
both levels, which compile the same exported program.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
from pathlib import Path

__all__ = ["QUICK_OPTIONS", "TIER_FRAMES", "TIERS_INDEX", "QUICK_SLOT", "take_quick", "under_limit", "optimised_ready"]

#: XLA options of a quick program, beside the program cache's own: XLA's CPU backend without
#: LLVM's optimisations (``-O0``). Measured on 1000 hard synthetic frames in a fresh process
#: (jaxlib 0.10.2, 2 cores): the first ``gj.solve`` 3.9 -> 2.7 s for SSS and 6.7 -> 4.2 s for PPS,
#: each later solve 27 -> 165 ms and 40 -> 196 ms; the same solutions, q to 1e-12 where the step
#: counts agree (``tests/test_compilation_tiers.py``; the augmented Lagrangian's can differ by a
#: few steps, within its tolerances).
QUICK_OPTIONS = {"xla_backend_optimization_level": "0"}

#: Frames (a chunk counts all its frames, padding included) solved with a program's quick build
#: before its optimised one is compiled. The quick build saves 1.3-5 s of compilation and costs
#: about 0.14-0.5 ms more per frame (one limb to both, SSS to PPS), so the saving is paid back
#: after about 9,000-16,000 frames.
TIER_FRAMES = 8192

#: The file, in the program folder, of ``{"quick_frames": {label: frames solved quick},
#: "optimised": [key, ...]}``: the keys whose optimised program a process compiled.
TIERS_INDEX = "tiers.json"

#: The suffix of a quick program's entry among the programs kept in memory (the key's own entry
#: is the optimised program).
QUICK_SLOT = ":quick"

QUICK_FRAMES: dict[str, int] = {}  # label -> frames solved quick, when there is no program folder
OPTIMISED: set[str] = set()  # keys compiled optimised in this process
_NOTE_LOCK = threading.Lock()  # held while a thread reads and writes the state (TIERS_INDEX)
LABELS_OPTIMISED: set[str] = set()  # labels whose programs this process has run optimised


def take_quick(label: str, frames: int, folder: Path | None, stored_key: str | None = None) -> bool:
    """Whether a call that solves ``frames`` frames with the program of ``label`` takes the quick
    build: while the frames counted for the label (in ``folder``, else in this process), these
    included, stay under :data:`TIER_FRAMES`, and the label's program is not known to be optimised
    (run optimised in this process, or ``stored_key``, the key stored under the label, compiled
    optimised). If so, the frames are counted."""
    if label in LABELS_OPTIMISED:
        return False
    with _NOTE_LOCK:
        tiers = read(folder) if folder is not None else {"quick_frames": QUICK_FRAMES, "optimised": []}
        if stored_key is not None and stored_key in tiers["optimised"]:
            return False
        if not under_limit(tiers, label, frames):
            return False
        tiers["quick_frames"][label] = tiers["quick_frames"].get(label, 0) + int(frames)
        if folder is not None:
            write(folder, tiers)
    return True


def under_limit(tiers: dict, label: str, frames: int = 0) -> bool:
    """Whether the frames counted for ``label`` in ``tiers`` (:func:`read`), plus ``frames``, stay
    under :data:`TIER_FRAMES` (an unreadable count: not)."""
    done = tiers["quick_frames"].get(label, 0)
    return isinstance(done, int) and done + frames < TIER_FRAMES


def optimised_ready(key: str, in_memory: bool, folder: Path | None, tiers: dict | None = None) -> bool:
    """Whether the optimised program of ``key`` is ready: ``in_memory``, compiled in this process,
    or noted in ``folder`` as compiled by an earlier one (``tiers``: its state, when already
    :func:`read`)."""
    if in_memory or key in OPTIMISED:
        return True
    if tiers is None:
        tiers = read(folder) if folder is not None else {"optimised": []}
    return key in tiers["optimised"]


def note_optimised(folder: Path, key: str) -> None:
    """Note that the optimised program of ``key`` has been compiled (JAX's cache holds it); one
    thread at a time reads and writes the note (a command loads its programs on several)."""
    OPTIMISED.add(key)
    with _NOTE_LOCK:
        tiers = read(folder)
        if key not in tiers["optimised"]:
            tiers["optimised"].append(key)
            write(folder, tiers)


def read(folder: Path) -> dict:
    """The state in ``folder`` (:data:`TIERS_INDEX`; empty when absent or unreadable)."""
    try:
        tiers = json.loads((folder / TIERS_INDEX).read_text())
    except (OSError, ValueError):
        tiers = {}
    if not isinstance(tiers, dict):
        tiers = {}
    frames, keys = tiers.get("quick_frames"), tiers.get("optimised")
    return {
        "quick_frames": frames if isinstance(frames, dict) else {},
        "optimised": [k for k in keys if isinstance(k, str)] if isinstance(keys, list) else [],
    }


def write(folder: Path, tiers: dict) -> None:
    """Write the state (a write lost to another process costs a quick solve or an early
    compilation, never a result)."""
    write_json(folder / TIERS_INDEX, tiers)


def write_json(path: Path, data: dict) -> None:
    """Write a small JSON index of the program folder atomically (another process reads the whole
    old file or the whole new one); a folder that cannot be written is left as it is."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=0, sort_keys=True)
        os.replace(tmp, path)
    except OSError:
        pass

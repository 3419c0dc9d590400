"""Which files the readers take: the supported extensions and the check of a path."""

from __future__ import annotations

from pathlib import Path

from .._errors import TrialFileError

__all__ = ["FORCE_EXTENSIONS", "TRIAL_EXTENSIONS"]

#: File extensions :func:`load_trial` reads (case-insensitive).
TRIAL_EXTENSIONS = (".c3d", ".trc")
#: File extensions :func:`load_force_plates` reads (case-insensitive).
FORCE_EXTENSIONS = (".c3d", ".mot", ".sto")


def _check_path(path, extensions: tuple[str, ...], what: str) -> Path:
    """The path as a Path, FileNotFoundError if absent, TrialFileError for an unsupported extension."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{what} file not found: {p} (absolute: {p.absolute()})")
    if p.is_dir():
        raise TrialFileError(f"{p} is a folder; give the path of a {what} file ({', '.join(extensions)})")
    if p.suffix.lower() not in extensions:
        raise TrialFileError(
            f"{p}: unsupported file type {p.suffix or '(no extension)'!r} for a {what}; "
            f"supported: {', '.join(extensions)}. Export the trial in one of these formats."
        )
    return p

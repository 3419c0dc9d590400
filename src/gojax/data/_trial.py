"""Marker trajectories of one recorded (or synthetic) trial."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._errors import InputError, UnknownNameError

__all__ = ["Trial"]


@dataclass(frozen=True)
class Trial:
    """Marker trajectories of a trial, in metres, in the laboratory frame.

    Attributes:
        markers: ``[F, M, 3]`` positions in metres, NaN where a marker is missing.
        labels: the ``M`` marker labels.
        rate: sampling rate in Hz.
        time: ``[F]`` seconds, on the file's own time base.
        events: event name -> times in seconds (e.g. ``"Right Foot Strike"``).
        name: a name for reports.
    """

    markers: np.ndarray
    labels: tuple[str, ...]
    rate: float
    time: np.ndarray = None  # type: ignore[assignment]
    events: dict = field(default_factory=dict)
    name: str = "trial"

    def __post_init__(self):
        markers = np.asarray(self.markers, dtype=float)
        if markers.ndim != 3 or markers.shape[-1] != 3:
            raise InputError(f"Trial markers must have shape [frames, markers, 3], got {markers.shape}")
        labels = tuple(str(x) for x in self.labels)
        if len(labels) != markers.shape[1]:
            raise InputError(f"{len(labels)} labels for {markers.shape[1]} markers")
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise InputError(f"duplicate marker labels {dup}")
        if not (np.isfinite(self.rate) and self.rate > 0):
            raise InputError(f"rate must be a positive number of Hz, got {self.rate}")
        object.__setattr__(self, "markers", markers)
        object.__setattr__(self, "labels", labels)
        if self.time is None:
            object.__setattr__(self, "time", np.arange(markers.shape[0]) / float(self.rate))
        else:
            t = np.asarray(self.time, dtype=float)
            if t.shape != (markers.shape[0],):
                raise InputError(f"time must have shape ({markers.shape[0]},), got {t.shape}")
            object.__setattr__(self, "time", t)

    @property
    def n_frames(self) -> int:
        return self.markers.shape[0]

    def select(self, labels) -> np.ndarray:
        """Markers ``[F, len(labels), 3]`` in the given label order; KeyError naming the missing ones."""
        missing = [x for x in labels if x not in self.labels]
        if missing:
            raise UnknownNameError(
                f"trial {self.name!r} lacks the marker labels {missing}; it has {list(self.labels)}. "
                "Rename them in the file, map them with a marker set, or drop them from the model."
            )
        idx = [self.labels.index(x) for x in labels]
        return self.markers[:, idx, :]

    def frames(self, start: int, stop: int | None = None) -> Trial:
        """A copy holding frames ``start:stop``."""
        sl = slice(start, stop)
        return Trial(self.markers[sl], self.labels, self.rate, self.time[sl], dict(self.events), self.name)

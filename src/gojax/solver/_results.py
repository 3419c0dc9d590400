"""Per-frame result codes and :class:`Solution`, the result of :func:`gojax.solve`."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import numpy as np
from jaxtyping import Array, Bool, Float, Int

__all__ = [
    "Solution",
    "Timing",
    "RESULT_NAMES",
    "SUCCESS",
    "NOT_CONVERGED",
    "NONFINITE",
    "TOO_FEW_MARKERS",
    "IMPLAUSIBLE",
]

SUCCESS, NOT_CONVERGED, NONFINITE, TOO_FEW_MARKERS = 0, 1, 2, 3
#: Set by :func:`gojax.check_fit`, never by the solver: converged, but the markers are beyond the static calibration.
IMPLAUSIBLE = 4
#: Meaning of the per-frame result codes of :class:`Solution`.
RESULT_NAMES = {
    SUCCESS: "converged",
    NOT_CONVERGED: "not converged within the step limit (constraint or stationarity tolerance not met)",
    NONFINITE: "non-finite iterate (singular system or divergence)",
    TOO_FEW_MARKERS: "a segment had fewer than 3 non-collinear visible markers in this frame (q is NaN)",
    IMPLAUSIBLE: "converged, implausible fit (the markers do not match the static calibration; see gojax.check_fit)",
}


@dataclasses.dataclass(frozen=True)
class Timing:
    """Wall-clock seconds of one :func:`gojax.solve` call.

    Attributes:
        seconds: the whole call, from its start until the solution was ready.
        compile_seconds: of which tracing, compiling and loading programs (close to 0 when
            every program was in memory already; a fraction of a second when loaded from the
            persistent caches), as reported by JAX's monitoring events and gojax's program cache.
        staged: whether the spherical first stage ran (models with a parallel mechanism).
        fallback_frames: frames re-solved by the fallback methods.
    """

    seconds: float
    compile_seconds: float
    staged: bool
    fallback_frames: int

    @property
    def solve_seconds(self) -> float:
        """``seconds - compile_seconds``: the time spent solving (and moving data)."""
        return max(self.seconds - self.compile_seconds, 0.0)


class Solution(eqx.Module):
    """Result of :func:`gojax.solve` for a trial of ``F`` frames.

    Attributes:
        q: ``[F, S, 12]`` natural coordinates (metres / unitless) in the trial's frame; NaN
            where ``result == TOO_FEW_MARKERS``.
        converged: ``[F]`` bool, ``result == SUCCESS``.
        result: ``[F]`` int result code (:data:`RESULT_NAMES`).
        steps: ``[F]`` iterations taken, over all the methods that ran on the frame (0 where
            ``result == TOO_FEW_MARKERS``: such a frame is not solved).
        constraint_residual: ``[F]`` max ``|Phi|`` over all constraints (mixed units: m, m^2, 1).
        marker_residual: ``[F, M]`` measured-to-model distance (metres), NaN where missing.
        multipliers: ``[F, C]`` Lagrange multipliers of the constraints (NaN where
            ``result == TOO_FEW_MARKERS``).
        used_fallback: ``[F]`` bool, frames that the main method did not converge on and that
            the fallback methods (:attr:`gojax.Solver.fallback`) solved again.
        timing: :class:`Timing` of the call (None inside ``jax.jit``).
    """

    q: Float[Array, "F S 12"]
    converged: Bool[Array, " F"]
    result: Int[Array, " F"]
    steps: Int[Array, " F"]
    constraint_residual: Float[Array, " F"]
    marker_residual: Float[Array, "F M"]
    multipliers: Float[Array, "F C"]
    used_fallback: Bool[Array, " F"]
    timing: Timing | None = eqx.field(static=True, default=None)

    @property
    def n_frames(self) -> int:
        return int(self.q.shape[0])

    def report(self) -> str:
        """A one-paragraph human summary of the outcome of every frame."""
        res = np.asarray(self.result)
        lines = [f"{self.n_frames} frames: {int(np.sum(res == SUCCESS))} converged"]
        for code, name in RESULT_NAMES.items():
            if code == SUCCESS:
                continue
            frames = np.flatnonzero(res == code)
            if frames.size:
                shown = ", ".join(map(str, frames[:10])) + (" ..." if frames.size > 10 else "")
                lines.append(f"{frames.size} frames {name}: {shown}")
        ok = res == SUCCESS
        cr = np.asarray(self.constraint_residual)[ok]
        if cr.size:
            lines.append(f"max constraint residual {np.max(cr):.2e} (converged frames)")
        mr = np.asarray(self.marker_residual)[ok]
        if np.any(np.isfinite(mr)):
            lines.append(f"marker RMS {1e3 * np.sqrt(np.nanmean(mr**2)):.2f} mm (converged frames)")
        return "; ".join(lines)


#: The per-frame array fields of :class:`Solution` (all but ``timing``), in their order.
_SOLUTION_ARRAYS = tuple(f.name for f in dataclasses.fields(Solution) if f.name != "timing")

"""What a fit did: :class:`FitHistory`, and the per-trial residual summaries it reports."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._identifiability import Identifiability
from ._parametrisation import Parametrisation

__all__ = ["FitHistory", "residual_summary"]


def residual_summary(kind: str, aux: dict, use, names, bounds) -> dict:
    """Per trial (or path), the residuals of the diagnostics ``aux`` of the frames ``use``d
    (and converged): marker RMS (mm) and mean loss (mm^2), or the path's RMS and largest
    angle (deg) and displacement (mm) errors; frame counts."""
    conv = np.asarray(aux["converged"])
    out = {}
    for name, (a, b) in zip(names, bounds):
        u = use[a:b]
        c = conv[a:b] & u
        counts = {"n_frames": int(b - a), "n_used": int(u.sum()), "n_converged": int(c.sum())}
        if kind == "markers":
            sq = np.asarray(aux["frame_sq"])[a:b][c]
            nv = np.asarray(aux["n_visible"])[a:b][c]
            out[name] = {
                "rms_mm": float(np.sqrt(sq.sum() / max(nv.sum(), 1))),
                "loss_mm2": float(sq.mean()) if sq.size else float("nan"),
                **counts,
            }
        else:
            ae = np.asarray(aux["angle_error"])[a:b][c][:, 1:]
            de = np.asarray(aux["displacement_error"])[a:b][c]
            out[name] = {
                "angle_rms_deg": float(np.sqrt(np.mean(ae**2))),
                "displacement_rms_mm": float(np.sqrt(np.mean(de**2))),
                "angle_max_deg": float(np.max(np.abs(ae))),
                "displacement_max_mm": float(np.max(np.abs(de))),
                **counts,
            }
    return out


@dataclass
class FitHistory:
    """What :func:`fit_mechanism` did.

    Attributes:
        params: the fitted constants (``"joint.constant"`` keys).
        loss, data_loss, reg_loss: ``[steps]`` after every optimiser step (at the last
            accepted point): total, data term (mm^2, or deg^2 + mm^2 for a path) and
            regularisation.
        accepted: ``[steps]`` whether the step was accepted.
        initial, final, prior: constants ``{key: value}`` (mm; unit normals).
        initial_loss, final_loss: data term before and after.
        before, after: per-trial (or path) residual summaries (see ``summary``).
        excluded_frames: ``{trial: [frames]}`` frames the solver could not solve with the
            starting constants, left out of the loss (or path targets not converged).
        failed_frames: frames that converged at the start but not with the final constants.
        identifiability: an :class:`Identifiability` (None when not computed).
        valid: ``{check: bool}``, whether the final constants are physically valid.
        converged: the optimiser's stopping rule was met before ``steps``.
        n_steps, seconds, optimizer, regularisation, loss_kind ("markers" or "path").
        layout: the :class:`Parametrisation` of the fit.
    """

    params: tuple
    loss: np.ndarray
    data_loss: np.ndarray
    reg_loss: np.ndarray
    accepted: np.ndarray
    initial: dict
    final: dict
    prior: dict
    initial_loss: float
    final_loss: float
    before: dict
    after: dict
    excluded_frames: dict
    failed_frames: dict
    identifiability: Identifiability | None
    valid: dict
    converged: bool
    n_steps: int
    seconds: float
    optimizer: str
    regularisation: float
    loss_kind: str
    layout: Parametrisation | None = field(default=None, repr=False)

    def to_scaled(self, constants: dict) -> np.ndarray:
        """The scaled parameters (0 at the starting constants) of ``constants`` (``{key: value}``,
        mm; e.g. the true constants of a synthetic subject): see :meth:`Parametrisation.scaled`."""
        return self.layout.scaled(constants)

    def changes(self) -> dict:
        """``{key: final - initial}`` (mm; normals: angle in degrees)."""
        out = {}
        for k, a in self.initial.items():
            b = self.final[k]
            if k.endswith("_normal"):
                out[k] = float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))
            else:
                out[k] = np.asarray(b) - np.asarray(a)
        return out

    def summary(self) -> str:
        lines = [
            f"fitted {len(self.params)} constants ({self.loss_kind} loss, {self.optimizer}, regularisation "
            f"{self.regularisation:g}) in {self.n_steps} steps, {self.seconds:.1f} s"
            + ("" if self.converged else " (step limit reached)"),
            f"data loss {self.initial_loss:.4g} -> {self.final_loss:.4g}",
        ]
        for name in self.before:
            b, a = self.before[name], self.after[name]
            if "rms_mm" in b:
                lines.append(
                    f"  {name}: marker RMS {b['rms_mm']:.3f} -> {a['rms_mm']:.3f} mm "
                    f"({a['n_converged']}/{a['n_frames']} frames converged)"
                )
            else:
                lines.append(
                    f"  {name}: path RMS {b['angle_rms_deg']:.3f} -> {a['angle_rms_deg']:.3f} deg, "
                    f"{b['displacement_rms_mm']:.3f} -> {a['displacement_rms_mm']:.3f} mm"
                )
        ex = {k: v for k, v in self.excluded_frames.items() if v}
        if ex:
            lines.append(
                "  excluded (not solvable with the starting constants): "
                + "; ".join(f"{k}: {len(v)} frames {v[:8]}" for k, v in ex.items())
            )
        fa = {k: v for k, v in self.failed_frames.items() if v}
        if fa:
            lines.append("  failing with the final constants: " + "; ".join(f"{k}: {v[:8]}" for k, v in fa.items()))
        bad = [k for k, v in self.valid.items() if not v]
        lines.append("  mechanism valid" if not bad else f"  INVALID: {bad}")
        for k, d in self.changes().items():
            if k.endswith("_normal"):
                lines.append(f"  {k}: tilted {d:.2f} deg")
            else:
                d = np.atleast_1d(d)
                lines.append(
                    f"  {k}: {np.round(np.atleast_1d(self.initial[k]), 2).tolist()} -> "
                    f"{np.round(np.atleast_1d(self.final[k]), 2).tolist()} (change {np.linalg.norm(d):.2f} mm)"
                )
        if self.identifiability is not None:
            lines.append(self.identifiability.summary())
        return "\n".join(lines)

    def to_dict(self) -> dict:
        tolist = lambda d: {k: np.asarray(v).tolist() for k, v in d.items()}  # noqa: E731
        return {
            "params": list(self.params),
            "loss_kind": self.loss_kind,
            "optimizer": self.optimizer,
            "regularisation": self.regularisation,
            "steps": self.n_steps,
            "converged": self.converged,
            "seconds": self.seconds,
            "loss": [float(x) for x in self.loss],
            "data_loss": [float(x) for x in self.data_loss],
            "reg_loss": [float(x) for x in self.reg_loss],
            "accepted": [bool(x) for x in self.accepted],
            "initial_loss": self.initial_loss,
            "final_loss": self.final_loss,
            "constants_mm": {"initial": tolist(self.initial), "final": tolist(self.final), "prior": tolist(self.prior)},
            "before": self.before,
            "after": self.after,
            "excluded_frames": self.excluded_frames,
            "failed_frames": self.failed_frames,
            "valid": self.valid,
            "identifiability": None if self.identifiability is None else self.identifiability.to_dict(),
        }

    def plot(self, path=None):
        """Figure of the loss history (saved to ``path`` when given); returns the figure."""
        import matplotlib

        if path is not None:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.5))
        k = np.arange(1, len(self.loss) + 1)
        ax.semilogy(k, self.loss, "-", color="0.6", lw=1)
        ax.semilogy(k[self.accepted], self.loss[self.accepted], "o", ms=4, label="total (accepted steps)")
        pos = lambda x: np.where(np.asarray(x) > 0, x, np.nan)  # noqa: E731 - log axis: zeros left out
        ax.semilogy(k, pos(self.data_loss), "--", lw=1, label="data term")
        if np.nanmax(self.reg_loss) > 0:
            ax.semilogy(k, pos(self.reg_loss), ":", lw=1, label="regularisation")
        ax.xaxis.get_major_locator().set_params(integer=True)
        ax.set_xlabel("optimiser step")
        ax.set_ylabel("loss (mm$^2$)" if self.loss_kind == "markers" else "loss (deg$^2$ + mm$^2$)")
        ax.set_title(f"fit of {len(self.params)} constants ({self.optimizer})", fontsize=10)
        ax.legend(fontsize=8)
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=120)
            plt.close(fig)
        return fig

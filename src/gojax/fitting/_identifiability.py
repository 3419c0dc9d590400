"""Which mechanism constants the data determine: eigen-analysis at the optimum of a fit.

The Gauss-Newton Hessian ``2 J^T J`` of the data loss at the optimum, in the scaled
parameters (about 1 mm each, see :mod:`gojax.fitting`), is eigen-decomposed; a direction
along which moving the constants one scaled unit changes the RMS residual by less than
``null_tol`` (default 0.01 mm) is not determined by the data. Among those, the exact
gauges of the sphere-on-plane contacts (the plane point within its plane, and along the
normal against the radius) are told apart from what the observed 1-DoF motion leaves
undetermined, and the constants dominated by these directions are named.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._parametrisation import Parametrisation, tangents

__all__ = ["Identifiability", "identifiability"]


@dataclass(frozen=True)
class Identifiability:
    """Eigen-analysis of the Gauss-Newton Hessian ``2 J^T J`` of the data loss at the optimum,
    in the scaled parameters (about 1 mm each).

    Attributes:
        labels: the scalar parameters (``"knee.ACL_origin[x]"``: components in the segment's
            anatomical frame, X anterior, Y proximal, Z lateral; normals as two tilts).
        eigenvalues: ``[P]`` descending (loss units per scaled unit^2).
        eigenvectors: ``[P, P]``, column k for eigenvalue k.
        sensitivity_mm: ``[P]`` RMS marker residual (mm; for a path, RMS of the deg and mm
            components) caused by moving the constants one scaled unit along each
            eigenvector from a perfect fit.
        null: ``[P]`` bool, the eigen-directions the data do not determine
            (``sensitivity_mm < null_tol``). With ~1 mm of marker noise over a few hundred
            frames, such a direction is uncertain by several millimetres.
        null_fraction: per scalar parameter, its share in the undetermined directions
            (0: determined; 1: not at all).
        gauge_fraction: per scalar parameter, its share in the *exact* gauges of
            sphere-on-plane contacts (see ``explanations``), a part of ``null_fraction``.
        alone_sensitivity_mm: per constant, the sensitivity of its least sensitive
            component when it alone is fitted (the others fixed).
        not_identifiable: constants with a component whose null fraction >= 0.5.
        partly_identifiable: constants with a component whose null fraction is in [0.05, 0.5).
        identifiable: the others.
        n_gauge: how many undetermined directions are exact contact gauges.
        explanations: why the undetermined directions are undetermined.
        null_tol: the threshold (mm per scaled unit).
    """

    labels: tuple
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    sensitivity_mm: np.ndarray
    null: np.ndarray
    null_fraction: dict
    gauge_fraction: dict
    alone_sensitivity_mm: dict
    not_identifiable: tuple
    partly_identifiable: tuple
    identifiable: tuple
    n_gauge: int
    explanations: tuple
    null_tol: float

    @property
    def n_null(self) -> int:
        return int(np.sum(self.null))

    def split(self, delta) -> tuple[float, float]:
        """Norms of a scaled-parameter vector ``delta`` (e.g. estimate minus truth, see
        :meth:`FitHistory.to_scaled`) in the determined and in the undetermined
        directions."""
        c = self.eigenvectors.T @ np.asarray(delta, float)
        return float(np.linalg.norm(c[~self.null])), float(np.linalg.norm(c[self.null]))

    def summary(self) -> str:
        s = self.sensitivity_mm
        lines = [
            f"identifiability: {len(s)} parameters, {len(s) - self.n_null} determined, {self.n_null} not determined by "
            f"the data (RMS change < {self.null_tol:g} per unit; {self.n_gauge} of them exact contact gauges); "
            f"sensitivities {s[0]:.3g} ... {s[-1]:.2g} per unit"
        ]
        if self.identifiable:
            lines.append("  identifiable: " + ", ".join(self.identifiable))
        if self.partly_identifiable:
            lines.append("  partly identifiable: " + ", ".join(self.partly_identifiable))
        if self.not_identifiable:
            lines.append("  not identifiable: " + ", ".join(self.not_identifiable))
        lines += ["  " + e for e in self.explanations]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "labels": list(self.labels),
            "eigenvalues": [float(x) for x in self.eigenvalues],
            "sensitivity_per_unit": [float(x) for x in self.sensitivity_mm],
            "null_directions": int(self.n_null),
            "gauge_directions": int(self.n_gauge),
            "null_tol": self.null_tol,
            "null_fraction": {k: float(v) for k, v in self.null_fraction.items()},
            "gauge_fraction": {k: float(v) for k, v in self.gauge_fraction.items()},
            "alone_sensitivity_per_unit": {k: float(v) for k, v in self.alone_sensitivity_mm.items()},
            "identifiable": list(self.identifiable),
            "partly_identifiable": list(self.partly_identifiable),
            "not_identifiable": list(self.not_identifiable),
            "explanations": list(self.explanations),
        }


def _gauges(layout: Parametrisation, p, fixed: dict) -> tuple[np.ndarray, list[str]]:
    """Exact null directions of sphere-on-plane contacts in the scaled parameters at ``p``:
    ``(C - A).n - r`` depends on the plane point A only through ``A.n + r``, so A moving
    within its plane, and A moving along n with r reduced as much, change nothing."""
    p = np.asarray(p, float)
    offs, k = {}, 0
    for c in layout.consts:
        offs[c.key] = (k, c)
        k += c.size
    vals = layout.constants(p)
    b = float(layout.bound)
    cols, names = [], []
    for k, c in offs.values():
        if c.kind != "point" or not c.name.endswith("_point"):
            continue
        elem = c.name[: -len("_point")]
        nkey = f"{c.joint}.{elem}_normal"
        n = vals[nkey] if nkey in vals else np.asarray(fixed[c.joint][f"{elem}_normal"], float)
        n = n / np.linalg.norm(n)
        dv_dp = 1.0 / np.cosh(p[k : k + 3] / b) ** 2  # d value / d p of the point, per component
        T = tangents(n)
        moves = [T[0], T[1]]
        rkey = f"{c.joint}.{elem}_radius"
        for m_i, move in enumerate(moves + ([n] if rkey in offs else [])):
            g = np.zeros(layout.n)
            g[k : k + 3] = move / dv_dp
            if m_i == 2:  # A along n, r reduced by as much: (C - A).n - r unchanged
                kr, cr = offs[rkey]
                r0 = float(np.asarray(layout.start[layout.consts.index(cr)]))
                g[kr] = -1.0 / np.exp(p[kr] / r0)
            cols.append(g)
        names.append(f"{c.joint}.{elem}")
    return (np.stack(cols, axis=1) if cols else np.zeros((layout.n, 0))), names


def identifiability(
    layout: Parametrisation, J, p, n_obs: float, null_tol: float, what: str, fixed: dict
) -> Identifiability:
    """The :class:`Identifiability` of the data residuals' Jacobian ``J [n_data, P]`` at ``p``.

    ``n_obs``: observations per frame (visible markers; 5 for a path pose), so that the
    sensitivities are RMS residuals per scaled unit; ``what``: what the data are, for the
    explanations; ``fixed``: ``{joint: constants}`` of the starting model (the normals of
    contacts whose plane point alone is fitted).
    """
    J = np.asarray(J, float)
    H = 2.0 * J.T @ J
    ev, V = np.linalg.eigh(H)
    order = np.argsort(ev)[::-1]
    ev, V = np.clip(ev[order], 0.0, None), V[:, order]
    labels = layout.labels()
    sens = np.sqrt(ev / 2.0 / max(n_obs, 1e-12))
    null = sens < null_tol
    Vn = V[:, null]
    frac = np.sum(Vn**2, axis=1)
    # exact gauges of the contacts, within the undetermined space
    G, gauge_names = _gauges(layout, p, fixed)
    if G.shape[1] and Vn.shape[1]:
        Gp = Vn @ (Vn.T @ G)  # the part of each gauge inside the undetermined space (all of it, for exact gauges)
        U, sv, _ = np.linalg.svd(Gp, full_matrices=False)
        Ug = U[:, sv > 1e-6 * max(sv.max(), 1e-300)]
    else:
        Ug = np.zeros((layout.n, 0))
    gfrac = np.sum(Ug**2, axis=1)
    rest = Vn - Ug @ (Ug.T @ Vn)
    if rest.size:
        Ur, sr, _ = np.linalg.svd(rest, full_matrices=False)
        Ur = Ur[:, sr > 1e-6]
    else:
        Ur = np.zeros((layout.n, 0))
    owner = [c for c in layout.consts for _ in range(c.size)]
    null_fraction = dict(zip(labels, frac))
    gauge_fraction = dict(zip(labels, gfrac))
    not_id, partly, ident, alone = [], [], [], {}
    k = 0
    for c in layout.consts:
        blk = H[k : k + c.size, k : k + c.size]
        alone[c.key] = float(np.sqrt(max(np.linalg.eigvalsh(blk).min(), 0.0) / 2.0 / max(n_obs, 1e-12)))
        k += c.size
        f = max(null_fraction[lab] for lab in c.labels())
        (not_id if f >= 0.5 else partly if f >= 0.05 else ident).append(c.key)
    explanations = []
    if Ug.shape[1]:
        explanations.append(
            f"{Ug.shape[1]} exact gauges of the sphere-on-plane contacts {', '.join(gauge_names)}: (C - A).n - r = 0 "
            "sees the plane point A only through A.n + r, so A within its plane, and A along the normal against the "
            "radius, change nothing"
        )
    if Ur.shape[1]:
        rest_frac = np.sum(Ur**2, axis=1)
        share: dict = {}
        for i, c in enumerate(owner):
            share[c.key] = max(share.get(c.key, 0.0), rest_frac[i])
        worst = sorted(share, key=share.get, reverse=True)
        worst = [key for key in worst if share[key] >= 0.05]
        explanations.append(
            f"{Ur.shape[1]} directions that the {what} does not determine (a 1-DoF path fixes a curve of relative "
            "poses, not every constant: the constants can change together, along these directions, leaving the "
            "motion unchanged to first order; e.g. a ligament whose attachment moves along its own path stays "
            "the same length); most affected: " + ", ".join(f"{key} ({share[key]:.2f})" for key in worst[:12])
        )
    return Identifiability(
        labels=tuple(labels),
        eigenvalues=ev,
        eigenvectors=V,
        sensitivity_mm=sens,
        null=null,
        null_fraction=null_fraction,
        gauge_fraction=gauge_fraction,
        alone_sensitivity_mm=alone,
        not_identifiable=tuple(not_id),
        partly_identifiable=tuple(partly),
        identifiable=tuple(ident),
        n_gauge=int(Ug.shape[1]),
        explanations=tuple(explanations),
        null_tol=null_tol,
    )

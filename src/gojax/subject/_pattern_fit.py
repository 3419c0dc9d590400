"""The fit check's arithmetic (:func:`gojax.check_fit`): a segment's rigid marker pattern fitted
to each frame (Kabsch's method, several segments at once) and the robust centre and spread of a
measure over the frames."""

from __future__ import annotations

import numpy as np

#: Robust standard deviation from the median absolute deviation (normal distribution).
_MAD_TO_SD = 1.4826


def _kabsch(P, X, vis):
    """Rigid fit of the pattern ``P [..., k, 3]`` to frames ``X [..., F, k, 3]`` over the visible
    markers ``vis [..., F, k]`` (leading axes: several segments, fitted at once): per-marker
    residual ``[..., F, k]`` (same units), NaN where fewer than 3 are visible, and the motion
    ``R, cp, cx`` (``X ~ R (P - cp) + cx``). A marker never visible takes no part in the fit:
    a segment's pattern padded with such markers has the fit of its own."""
    P = P[..., None, :, :]  # one pattern for every frame
    w = vis.astype(float)
    n = w.sum(-1)
    Xz = np.where(vis[..., None], X, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = Xz.sum(-2) / n[..., None]
        cp = (w[..., None] * P).sum(-2) / n[..., None]
    A = w[..., None] * (P - cp[..., None, :])  # [..., F, k, 3]
    B = np.where(vis[..., None], X - cx[..., None, :], 0.0)
    H = np.einsum("...ki,...kj->...ij", A, B)
    H = np.where(np.isfinite(H), H, 0.0)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("...ij,...jk->...ik", U, Vt)))
    D = np.zeros_like(H)
    D[..., 0, 0] = D[..., 1, 1] = 1.0
    D[..., 2, 2] = np.where(d == 0, 1.0, d)
    R = np.einsum("...ji,...jk,...kl->...il", Vt, D, np.swapaxes(U, -1, -2))  # X ~ R (P - cp) + cx
    fit = np.einsum("...ij,...kj->...ki", R, P - cp[..., None, :]) + cx[..., None, :]
    e = np.linalg.norm(fit - X, axis=-1)
    e[~vis | (n < 3)[..., None]] = np.nan
    return e, R, cp, cx


def _carry(point, R, cp, cx):
    """``point [3]`` of the static pattern carried by the fitted motions: ``[F, 3]``."""
    return np.einsum("fij,fj->fi", R, point[None] - cp) + cx


def _robust(x):
    """``(median, spread)`` of the finite values of ``x`` (NaN, NaN when none). The spread is the
    larger of ``1.4826 MAD`` and the 5-95 % range over 3.29 (both the standard deviation for
    normal data): walking's artefacts are not normal (the toes flex in push-off only), and a
    phase of the gait cycle that reaches further than the bulk widens the spread, while a
    damage in fewer than 5 % of the frames does not."""
    med, spread = _robust_columns(np.asarray(x, float)[:, None])
    return float(med[0]), float(spread[0])


def _robust_columns(x):
    """:func:`_robust` of each column of ``x [F, k]``: ``(median [k], spread [k])``, from one sort
    of the columns, with numpy's ``median`` and (linear) ``percentile`` arithmetic, so that the
    figures are those of the two functions on each column's finite values, to the bit
    (``tests/test_trust_fit.py``); a column's 3 calls of those functions cost more than the
    sort of every column (Python overhead)."""
    xs = np.sort(np.where(np.isfinite(x), x, np.nan), axis=0)  # NaN last
    n = np.isfinite(xs).sum(0)
    med = _sorted_median(xs, n)
    lo, hi = (_sorted_percentile(xs, n, p) for p in (5.0, 95.0))
    mad = _sorted_median(np.sort(np.abs(xs - med), axis=0), n)
    spread = np.maximum(_MAD_TO_SD * mad, (hi - lo) / 3.29)
    none = n == 0
    return np.where(none, np.nan, med), np.where(none, np.nan, spread)


def _at(xs, index):
    """``xs[index[k], k]`` for each column ``k`` (indices clipped into the array)."""
    return np.take_along_axis(xs, np.clip(index, 0, xs.shape[0] - 1)[None], axis=0)[0]


def _sorted_median(xs, n):
    """numpy's median of the first ``n[k]`` values of each sorted column: the middle value, or
    the mean of the middle two."""
    a, b = _at(xs, (n - 1) // 2), _at(xs, n // 2)
    return np.where(n % 2 == 1, a, (a + b) / 2.0)


def _sorted_percentile(xs, n, p: float):
    """numpy's linear ``percentile(p)`` of the first ``n[k]`` values of each sorted column."""
    virtual = (n - 1) * (p / 100.0)
    below = np.floor(virtual)
    last = virtual >= n - 1
    i = np.where(last, n - 1, below).astype(int)
    j = np.where(last, n - 1, below + 1).astype(int)
    a, b = _at(xs, i), _at(xs, j)
    t = virtual - below
    diff = b - a
    return np.where(t >= 0.5, b - diff * (1 - t), a + diff * t)  # numpy's _lerp

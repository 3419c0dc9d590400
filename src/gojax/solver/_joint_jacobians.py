"""Jacobians of the joint constraints for the rigid-segment SQP (:class:`gojax.RigidSQP`).

Primitives are grouped by class and static fields so that one vmapped call evaluates each
group. Every built-in primitive is a polynomial of degree 1 or 2 in ``Q``
(:attr:`~gojax.JointConstraint.degree`), so its Jacobian is ``J0 + H0 Q`` with ``J0`` and
the constant Hessian ``H0`` taken by autodiff once per solve; a primitive that declares no
degree is differentiated (reverse mode) at every iterate. The chain rule then takes each
Jacobian from natural coordinates to the segments' rigid motions (rotation about the marker
centroid, translation; rad and m).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..geometry import _natural as natural
from ..model._groups import PrimitiveGroup, primitive_groups
from ..model._model import Model

__all__ = ["joint_jacobian", "joint_groups", "group_jacobians", "natural_jacobian", "to_motion", "joint_residuals"]


class _JointGroup(eqx.Module):
    """One group of joint-constraint primitives (:func:`gojax.model.primitive_groups`), ready
    for the solver loop: its residual function of the touched segments' coordinates and, for
    primitives of degree 1 or 2, the constants ``phi0 = Phi(0)``, ``J0 = dPhi/dx (0)`` ``[k, 12 t]`` and
    ``H0 = d2Phi/dx2`` ``[k, 12 t, 12 t]`` (degree 2 only; autodiff, once), so that the
    Jacobian at ``x`` is ``J0 + H0 x`` exactly (``x``: the touched segments' natural coordinates, flattened)."""

    primitives: PrimitiveGroup
    n_segments: int = eqx.field(static=True)
    phi0: Array | None = None
    J0: Array | None = None
    H0: Array | None = None

    @property
    def segments(self) -> tuple[int, ...]:
        return self.primitives.segments

    @property
    def rows(self) -> tuple[int, ...]:
        return self.primitives.rows

    def residuals(self, x: Float[Array, " n"], q: Float[Array, "S 12"]) -> Float[Array, " k"]:
        """The group's residuals with the touched segments' coordinates ``x`` [12 t] and
        the other segments' from ``q`` (which quadratic primitives do not read)."""
        t = len(self.segments)
        qt = x.reshape(t, 12)
        qq = jnp.stack([qt[self.segments.index(s)] if s in self.segments else q[s] for s in range(self.n_segments)])
        return self.primitives(qq)


def _taylor(residuals, n: int, degree: int) -> dict:
    """``phi0``, ``J0`` and (degree 2) ``H0`` of ``residuals`` (a function of ``x`` [n]) at
    ``x = 0``, by forward-mode autodiff in one nested pass (``jax.jacfwd`` of ``jax.jacfwd``,
    the lower derivatives carried as auxiliary outputs): fewer than half the operations of
    ``jacrev`` plus ``hessian`` to compile."""
    x0 = jnp.zeros(n)

    def value(x):
        phi = residuals(x)
        return phi, phi

    def first(x):
        J, phi = jax.jacfwd(value, has_aux=True)(x)
        return J, (J, phi)

    if degree == 1:
        J0, phi0 = jax.jacfwd(value, has_aux=True)(x0)
        return {"phi0": phi0, "J0": J0}
    H0, (J0, phi0) = jax.jacfwd(first, has_aux=True)(x0)
    return {"phi0": phi0, "J0": J0, "H0": H0}


def _family(g: _JointGroup):
    """The group's primitives with their segments numbered by role (in the order of the class's
    ``segment_fields``, the first segment named 0, the next other one 1): ``(key, form,
    roles)``, where groups of one key differ only in their segments, ``form`` is the
    renumbered primitive's arrays' tree structure and static part, and ``roles`` the group's
    segments in role order. None for a group of no constant derivatives, or whose class names
    no ``segment_fields`` (or names fields that are not its segments)."""
    prims = g.primitives
    if prims.degree not in (1, 2):
        return None
    one = eqx.combine(jax.tree_util.tree_map(lambda a: a[0], prims.stacked), prims.static)
    fields = type(one).segment_fields
    if not fields:
        return None
    named = [int(getattr(one, f)) for f in fields]
    roles = tuple(dict.fromkeys(named))
    if sorted(roles) != list(g.segments):
        return None
    by_role = dataclasses.replace(one, **{f: roles.index(v) for f, v in zip(fields, named)})
    arrays, static = eqx.partition(by_role, eqx.is_array)
    key = (
        type(one),
        prims.degree,
        jax.tree_util.tree_structure(arrays),
        tuple((np.shape(x)[1:], str(x.dtype)) for x in jax.tree_util.tree_leaves(prims.stacked)),
        jax.tree_util.tree_structure(static),
        repr(jax.tree_util.tree_leaves(static)),
    )
    return key, (jax.tree_util.tree_structure(arrays), static), roles


def _family_taylor(groups: list[_JointGroup], form, roles: list[tuple[int, ...]]) -> list[dict]:
    """:func:`_taylor` of groups that differ only in their segments (:func:`_family`), in one
    pass: their primitives' arrays stacked, each read with its segments numbered by role, then
    the derivatives of each group taken apart and their columns put in the order of the group's
    own (sorted) segments."""
    t = len(roles[0])
    treedef, static = form
    leaves = [jax.tree_util.tree_leaves(g.primitives.stacked) for g in groups]
    stacked = jax.tree_util.tree_unflatten(treedef, [jnp.concatenate(a) for a in zip(*leaves)])

    def residuals(x):
        local = x.reshape(t, 12)
        return jax.vmap(lambda a: eqx.combine(a, static)(local))(stacked).reshape(-1)

    together = _taylor(residuals, 12 * t, groups[0].primitives.degree)
    out, start = [], 0
    for g, r in zip(groups, roles):
        rows = slice(start, start + len(g.rows))
        start = rows.stop
        cols = np.concatenate([12 * r.index(s) + np.arange(12) for s in g.segments])
        part = {"phi0": together["phi0"][rows], "J0": together["J0"][rows][:, cols]}
        if "H0" in together:
            part["H0"] = together["H0"][rows][:, cols][:, :, cols]
        out.append(part)
    return out


def joint_groups(model: Model, derivatives: bool = True) -> list[_JointGroup]:
    """The model's joint-constraint primitives in groups (:func:`gojax.model.primitive_groups`) and,
    with ``derivatives``, the constant derivatives of the groups of degree 1 or 2. Groups that
    differ only in their segments (the same joint of both limbs, a contact whose sphere is on
    the proximal or on the distal segment) take theirs from one pass (:func:`_family_taylor`),
    bit for bit the same: one pass per primitive class instead of one per group for the
    built-in models (a bilateral PPS model: 3 instead of 12), less to trace and to compile."""
    groups = [_JointGroup(prims, model.n_segments) for prims in primitive_groups(model)]
    if not derivatives:
        return groups
    families: dict = {}
    for i, g in enumerate(groups):
        family = _family(g)
        if family is not None:
            key, form, roles = family
            families.setdefault(key, (form, []))[1].append((i, roles))
        elif g.primitives.degree in (1, 2):
            families[("alone", i)] = (None, [(i, None)])
    for form, members in families.values():
        if form is None:  # a primitive that names no segment fields: its own pass
            ((i, _),) = members
            g = groups[i]
            t = len(g.segments)
            q0 = jnp.zeros((g.n_segments, 12))
            groups[i] = dataclasses.replace(
                g, **_taylor(lambda x, g=g, q0=q0: g.residuals(x, q0), 12 * t, g.primitives.degree)
            )
            continue
        parts = _family_taylor([groups[i] for i, _ in members], form, [r for _, r in members])
        for (i, _), part in zip(members, parts):
            groups[i] = dataclasses.replace(groups[i], **part)
    return groups


def joint_residuals(groups: list[_JointGroup], q: Float[Array, "F S 12"]) -> Float[Array, "F Cj"]:
    """Every joint equation of every frame (the model's order): a group with constant
    derivatives (:func:`joint_groups` with ``derivatives``) by its exact Taylor form, any
    other by one vmapped call of its primitives."""
    F = q.shape[0]
    if not groups:
        return jnp.zeros((F, 0), q.dtype)
    phis, rows = [], []
    for g in groups:
        phis.append(natural_jacobian(g, q)[0] if g.J0 is not None else jax.vmap(g.primitives)(q))
        rows.extend(g.rows)
    return jnp.concatenate(phis, axis=1)[:, np.argsort(np.asarray(rows))]


def natural_jacobian(g: _JointGroup, q: Float[Array, "F S 12"]):
    """Residuals ``[F, k]`` of one group of primitives and their Jacobian ``[F, k, t, 12]``
    with respect to the natural coordinates of the ``t`` segments it touches: from the
    constant derivatives (``J0`` or ``J0 + H0 x``) for degree 1 or 2, else reverse-mode
    autodiff at ``q``."""
    F = q.shape[0]
    x = q[:, np.asarray(g.segments)].reshape(F, -1)
    if g.H0 is not None:
        # Phi(x) = Phi(0) + J0 x + x^T H0 x / 2 exactly; with G = J0 + H0 x that is
        # Phi(0) + (J0 + G) x / 2 (rounding ~1e-16 |x|^2, far below the tolerances). H0 x is
        # a dot; as elementwise sums, which XLA fuses, it was 1.0-1.1x slower (2026-12-25)
        G = g.J0 + jnp.einsum("kab,fb->fka", g.H0, x)
        phi = g.phi0 + 0.5 * jnp.sum((g.J0 + G) * x[:, None, :], axis=-1)
    elif g.J0 is not None:  # linear: Phi(x) = Phi(0) + J0 x
        G = jnp.broadcast_to(g.J0, (F,) + g.J0.shape)
        phi = g.phi0 + jnp.sum(g.J0 * x[:, None, :], axis=-1)
    else:
        fixed = jax.lax.stop_gradient(q)
        phi = jax.vmap(g.residuals)(x, fixed)
        G = jax.vmap(jax.jacrev(g.residuals))(x, fixed)
    return phi, G.reshape(F, G.shape[1], len(g.segments), 12)


def to_motion(
    G: Float[Array, "F k t 12"], q: Float[Array, "F t 12"], c: Float[Array, "F t 3"]
) -> Float[Array, "F k t 6"]:
    """Chain rule from a Jacobian ``G`` with respect to each segment's natural coordinates
    ``(u, rP, rD, w)`` to one with respect to its motion ``xi = (omega, delta)`` about ``c``:
    ``d/d omega = u x G_u + (rP - c) x G_rP + (rD - c) x G_rD + w x G_w`` and
    ``d/d delta = G_rP + G_rD`` (elementwise over the frames, no matrix product)."""
    u, rP, rD, w = natural.split(q)
    arms = jnp.stack([u, rP - c, rD - c, w], axis=-2)[:, None]  # [F, 1, t, 4, 3]
    Gs = G.reshape(G.shape[:-1] + (4, 3))
    omega = jnp.sum(natural.cross(arms, Gs), axis=-2)
    return jnp.concatenate([omega, Gs[..., 1, :] + Gs[..., 2, :]], axis=-1)


def group_jacobians(model: Model, q: Float[Array, "F S 12"], c: Float[Array, "F S 3"], groups=None):
    """Per group of primitives (:func:`joint_groups`, made from ``model`` unless given):
    residuals ``[F, k]``, Jacobian ``[F, k, t, 6]`` with respect to the motions of the ``t``
    segments the group touches (rotation about the centroids ``c``, translation), those
    segments, and the rows of the group's equations in the model's order
    (:func:`natural_jacobian`, then :func:`to_motion`)."""
    out = []
    for g in joint_groups(model) if groups is None else groups:
        phi, G = natural_jacobian(g, q)
        idx = np.asarray(g.segments)
        out.append((phi, to_motion(G, q[:, idx], c[:, idx]), g.segments, g.rows))
    return out


@eqx.filter_jit
def joint_jacobian(model: Model, q: Float[Array, "F S 12"], c: Float[Array, "F S 3"]):
    """Joint-constraint residuals ``[F, Cj]`` and their Jacobian ``[F, Cj, S, 6]`` with
    respect to the segment motions ``xi`` about the centroids ``c`` (model order):
    reverse-mode autodiff of each group of primitives with respect to the natural
    coordinates of the segments it touches, then :func:`to_motion`. Compiled
    (once per model structure and array shapes)."""
    F, S = q.shape[:2]
    groups = group_jacobians(model, q, c)
    if not groups:
        return jnp.zeros((F, 0), q.dtype), jnp.zeros((F, 0, S, 6), q.dtype)
    phis, jacs, order = [], [], []
    for phi, J, segs, rows in groups:
        phis.append(phi)
        jacs.append(jnp.zeros((F, phi.shape[1], S, 6), q.dtype).at[:, :, np.asarray(segs)].set(J))
        order.append(rows)
    inverse = np.argsort(np.concatenate(order))
    return jnp.concatenate(phis, axis=1)[:, inverse], jnp.concatenate(jacs, axis=1)[:, inverse]

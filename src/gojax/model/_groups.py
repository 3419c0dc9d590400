"""Joint-constraint primitives in groups: every primitive of one class and one set of static
fields (segment indices), its array constants stacked, evaluated by one vmapped call.

Grouping changes no residual beyond rounding; it changes how many operations JAX traces and
XLA compiles for the constraints and for every derivative of them (the solver's Jacobians,
the KKT conditions of the fallback methods and of implicit differentiation): a bilateral
parallel-mechanism model (PPS) has 26 joint equations in 12 groups instead of 22 primitives.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

__all__ = ["PrimitiveGroup", "primitive_groups", "joint_constraint_values"]


class PrimitiveGroup(eqx.Module):
    """Primitives of one class and static fields.

    Attributes:
        stacked: the primitives' array fields, stacked along a new leading axis.
        static: their static fields (segment indices), shared.
        segments: the segments the primitives read (sorted; every segment when a primitive
            does not say).
        rows: the group's equations in the model's joint-equation order (primitive-major).
        degree: the primitives' polynomial degree in ``q`` (1, 2 or None), see
            :class:`~gojax.JointConstraint`.
    """

    stacked: object
    static: object = eqx.field(static=True)
    segments: tuple[int, ...] = eqx.field(static=True)
    rows: tuple[int, ...] = eqx.field(static=True)
    degree: int | None = eqx.field(static=True)

    def __call__(self, q: Float[Array, "S 12"]) -> Float[Array, " k"]:
        """The group's residuals at ``q`` (primitive-major)."""
        return jax.vmap(lambda a: eqx.combine(a, self.static)(q))(self.stacked).reshape(-1)


def _key(prim):
    arrays, static = eqx.partition(prim, eqx.is_array)
    leaves = jax.tree_util.tree_leaves(arrays)
    return (
        (
            type(prim),
            jax.tree_util.tree_structure(arrays),
            tuple((x.shape, x.dtype) for x in leaves),
            jax.tree_util.tree_structure(static),
            repr(jax.tree_util.tree_leaves(static)),
        ),
        arrays,
        static,
    )


def _touched(primitive, n_segments: int) -> tuple[int, ...]:
    try:
        return tuple(sorted(set(int(s) for s in primitive.segments)))
    except NotImplementedError:
        return tuple(range(n_segments))


def primitive_groups(model) -> list[PrimitiveGroup]:
    """The joint-constraint primitives of ``model`` grouped by class, array shapes and static
    fields, in order of first appearance."""
    groups: dict = {}
    row = 0
    for joint in model.joints:
        for prim in joint.constraints:
            key, arrays, static = _key(prim)
            g = groups.setdefault(key, {"arrays": [], "static": static, "rows": [], "prim": prim})
            g["arrays"].append(arrays)
            g["rows"].extend(range(row, row + prim.n_equations))
            row += prim.n_equations
    return [
        PrimitiveGroup(
            stacked=jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *g["arrays"]),
            static=g["static"],
            segments=_touched(g["prim"], model.n_segments),
            rows=tuple(g["rows"]),
            degree=getattr(type(g["prim"]), "degree", None),
        )
        for g in groups.values()
    ]


def joint_constraint_values(groups: list[PrimitiveGroup], q: Float[Array, "S 12"]) -> Float[Array, " Cj"]:
    """Every joint equation at ``q``, in the model's order, one vmapped call per group."""
    if not groups:
        return jnp.zeros((0,), q.dtype)
    values = jnp.concatenate([g(q) for g in groups])
    order = np.argsort(np.concatenate([np.asarray(g.rows, int) for g in groups]))
    return values[order]

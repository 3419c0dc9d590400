"""The Schur systems of the fast solver: the unrolled Cholesky with a sparsity pattern
against numpy's dense solve, and the elimination order against the fill it should avoid."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gojax.solver._cholesky import elimination_order, schur_pattern, spd_solve


def _tree_pattern(sizes, parents):
    """Blocks of equations coupled to their parent block (a tree of joints)."""
    offsets = np.cumsum([0] + list(sizes))
    n = offsets[-1]
    pattern = np.zeros((n, n), bool)
    for b, parent in enumerate(parents):
        sb = slice(offsets[b], offsets[b + 1])
        pattern[sb, sb] = True
        if parent is not None:
            sp = slice(offsets[parent], offsets[parent + 1])
            pattern[sb, sp] = pattern[sp, sb] = True
    return pattern


def _fill(pattern, order):
    """Entries of the Cholesky factor (in ``order``) that are zero in ``pattern``."""
    P = pattern[np.ix_(order, order)].copy()
    n = len(order)
    fill = 0
    for j in range(n):
        below = [i for i in range(j + 1, n) if P[i, j]]
        for a in below:
            for b in below:
                if not P[a, b]:
                    P[a, b] = True
                    fill += 1
    return fill


@settings(max_examples=200, deadline=None)
@given(
    sizes=st.lists(st.integers(1, 5), min_size=1, max_size=7),
    seed=st.integers(0, 2**31 - 1),
    data=st.data(),
)
def test_patterned_solve_equals_the_dense_solve_on_trees_of_blocks(sizes, seed, data):
    parents = [None] + [data.draw(st.integers(0, b - 1)) for b in range(1, len(sizes))]
    pattern = _tree_pattern(sizes, parents)
    rng = np.random.default_rng(seed)
    n = pattern.shape[0]
    M = rng.normal(size=(4, n, n)) * pattern
    A = np.einsum("fij,fkj->fik", M, M) + n * np.eye(n)  # SPD, with fill where M has none
    A = np.where(pattern, A, 0.0) + np.eye(n) * np.abs(A).sum(-1, keepdims=True)  # the pattern, dominant diagonal
    b = rng.normal(size=(4, n))
    x = np.asarray(spd_solve(A, b, pattern))
    ref = np.linalg.solve(A, b[..., None])[..., 0]
    np.testing.assert_allclose(x, ref, rtol=1e-12, atol=1e-12)
    # a tree of blocks is eliminated without fill
    assert _fill(pattern, elimination_order(pattern)) == 0


def test_the_order_eliminates_a_chain_of_joints_from_its_ends():
    # ankle (5 equations) - knee (5) - hip (3): the middle block cannot go first
    pattern = _tree_pattern([3, 5, 5], [None, 0, 1])
    order = elimination_order(pattern)
    assert _fill(pattern, order) == 0
    assert _fill(pattern, np.r_[3:8, 0:3, 8:13]) > 0  # the knee first would fill in


def test_a_matrix_that_is_not_positive_definite_gives_nan():
    A = np.array([[[1.0, 2.0], [2.0, 1.0]]])
    assert np.all(np.isnan(np.asarray(spd_solve(A, np.ones((1, 2)), np.ones((2, 2), bool)))))


@pytest.mark.parametrize("n", [1, 6, 9])
def test_dense_pattern_is_the_plain_cholesky(n):
    rng = np.random.default_rng(n)
    M = rng.normal(size=(3, n, n))
    A = M @ np.swapaxes(M, 1, 2) + n * np.eye(n)
    b = rng.normal(size=(3, n))
    np.testing.assert_allclose(np.asarray(spd_solve(A, b)), np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-11)


@pytest.mark.parametrize("joints,side", [("PPS", "right"), ("SSS", "both"), ("PPS", "both"), ("UHS", "left")])
def test_the_joint_models_schur_systems_are_eliminated_without_fill(joints, side):
    """The structure the fast solver factors (``schur_pattern``, as ``gojax.solver._sqp._step``
    builds it): groups of joint equations coupled where they share a segment."""
    import gojax as gj
    from gojax.solver import joint_groups

    groups = joint_groups(gj.synthetic.subject_model(joints, side), derivatives=False)
    pattern = schur_pattern([(g.segments, len(g.rows)) for g in groups])
    assert _fill(pattern, elimination_order(pattern)) == 0
    assert not pattern.all()  # sparse: the order has something to skip

"""Projection matrices of Eqs. (1)-(2): identities, against QR / pseudo-inverse references, bad bases."""

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings, strategies as st

from palpate.blocks.paper.projections import constraint_projection, motion_projection, surface_bases, tangent_frame

NORMALS = [(0.0, 0.0, 1.0), (0.3, -0.2, 1.0), (-0.14093418, 0.13274052, 0.98107977), (1.0, 0.0, 0.0),
           (0.0, 1.0, 0.0), (0.0, -1.0, 1e-4), (-1.0, 2.0, -0.5)]


def assert_projector(omega, basis, complement):
    n = omega.shape[0]
    np.testing.assert_allclose(omega @ omega, omega, atol=1e-12)
    np.testing.assert_allclose(omega, omega.T, atol=1e-14)
    np.testing.assert_allclose(omega @ basis, basis, atol=1e-12)
    np.testing.assert_allclose(omega @ complement, np.zeros_like(complement), atol=1e-12)
    assert np.isclose(np.trace(omega), basis.shape[1])
    q, _ = np.linalg.qr(basis)
    np.testing.assert_allclose(omega, q @ q.T, atol=1e-12)
    np.testing.assert_allclose(omega, basis @ np.linalg.pinv(basis), atol=1e-12)
    assert omega.shape == (n, n)


@pytest.mark.parametrize("normal", NORMALS)
def test_paper_bases_give_complementary_projections(normal):
    N, T = surface_bases(normal)
    assert N.shape == (6, 1) and T.shape == (6, 5)
    omega, omega_bar = constraint_projection(N), motion_projection(T)
    assert_projector(omega, N, T)
    assert_projector(omega_bar, T, N)
    np.testing.assert_allclose(omega + omega_bar, np.eye(6), atol=1e-12)
    w = np.asarray(normal) / np.linalg.norm(normal)
    np.testing.assert_allclose(omega[:3, :3], np.outer(w, w), atol=1e-12)
    np.testing.assert_allclose(omega[3:, 3:], np.zeros((3, 3)), atol=1e-12)


@pytest.mark.parametrize("normal", NORMALS)
def test_tangent_frame_is_orthonormal_right_handed_and_u_stays_in_the_xz_plane(normal):
    u, v, w = tangent_frame(normal)
    R = np.column_stack([u, v, w])
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(w, np.asarray(normal) / np.linalg.norm(normal), atol=1e-15)
    if abs(w[1]) <= 0.999:
        assert abs(u[1]) < 1e-15
        if w[2] > 0:
            assert u[0] > 0


def random_bases(seed: int, r: int, n: int = 6):
    """A random full-rank N (n x r) and a non-orthogonal basis T of its orthogonal complement."""
    rng = np.random.default_rng(seed)
    while True:
        N = rng.normal(size=(n, r)) * rng.uniform(0.1, 10.0, size=r)
        if np.linalg.cond(N) < 1e4:
            break
    while True:
        mix = rng.normal(size=(n - r, n - r))
        if np.linalg.cond(mix) < 1e3:
            break
    T = scipy.linalg.null_space(N.T) @ mix
    return N, T


@settings(max_examples=60)
@given(seed=st.integers(0, 2**32 - 1), r=st.integers(1, 5))
def test_random_full_rank_bases(seed, r):
    N, T = random_bases(seed, r)
    omega, omega_bar = constraint_projection(N), motion_projection(T)
    assert_projector(omega, N, T)
    assert_projector(omega_bar, T, N)
    np.testing.assert_allclose(omega + omega_bar, np.eye(6), atol=1e-10)


@settings(max_examples=60)
@given(seed=st.integers(0, 2**32 - 1), r=st.integers(1, 2))
def test_random_translational_bases(seed, r):
    N, T = random_bases(seed, r, n=3)
    np.testing.assert_allclose(constraint_projection(N) + motion_projection(T), np.eye(3), atol=1e-10)


def test_a_vector_is_one_column():
    w = np.array([0.0, 0.6, 0.8, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(constraint_projection(w), np.outer(w, w), atol=1e-15)


@pytest.mark.parametrize("field, function", [("N", constraint_projection), ("T", motion_projection)])
@pytest.mark.parametrize("basis, message", [
    (np.column_stack([[1.0, 0, 0, 0, 0, 0], [2.0, 0, 0, 0, 0, 0]]), "rank-deficient"),
    (np.column_stack([[1.0, 2, 3, 0, 0, 0], [0, 1.0, 0, 0, 0, 0], [1.0, 3, 3, 0, 0, 0]]), "rank-deficient"),
    (np.zeros((6, 1)), "rank-deficient"),
    (np.ones((3, 4)), "shape"),
    (np.ones((2, 3, 1)), "shape"),
    (np.array([[np.nan], [1.0]]), "NaN"),
    (np.array([[np.inf], [1.0]]), "inf"),
    ("abc", "numeric"),
])
def test_bad_bases_raise_naming_the_basis(field, function, basis, message):
    with pytest.raises(ValueError, match=rf"^{field}\b.*{message}|^{field} contains {message}"):
        function(basis)


@pytest.mark.parametrize("normal", [(0.0, 0.0, 0.0), (1.0, 2.0), (np.nan, 0.0, 1.0), (np.inf, 0.0, 1.0), "up"])
def test_bad_normals_raise_naming_the_normal(normal):
    with pytest.raises(ValueError, match=r"^normal "):
        tangent_frame(normal)
    with pytest.raises(ValueError, match=r"^normal "):
        surface_bases(normal)

"""Umeyama (1991) and scale alignment recover known similarities."""

from __future__ import annotations

import numpy as np
import pytest

from flowcore.conventions import se3_from_xyz_rpy
from flowcore.errors import DegenerateInputError
from flowcore.eval.alignment import Similarity, align_poses, best_scale, umeyama


def known_similarity() -> Similarity:
    T = se3_from_xyz_rpy(3.0, -2.0, 0.5, 0.3, -0.2, 1.1)
    return Similarity(1.7, T[:3, :3], T[:3, 3])


def apply(sim: Similarity, x: np.ndarray) -> np.ndarray:
    return sim.scale * x @ sim.R.T + sim.t


def test_umeyama_recovers_a_known_similarity():
    x = np.random.default_rng(0).normal(size=(50, 3)) * 10
    sim = known_similarity()
    got = umeyama(x, apply(sim, x), with_scale=True)
    assert got.scale == pytest.approx(1.7)
    np.testing.assert_allclose(got.R, sim.R, atol=1e-12)
    np.testing.assert_allclose(got.t, sim.t, atol=1e-10)


def test_umeyama_without_scale_recovers_a_rigid_motion():
    x = np.random.default_rng(1).normal(size=(20, 3))
    sim = Similarity(1.0, known_similarity().R, known_similarity().t)
    got = umeyama(x, apply(sim, x), with_scale=False)
    assert got.scale == 1.0
    np.testing.assert_allclose(got.R, sim.R, atol=1e-12)
    np.testing.assert_allclose(got.t, sim.t, atol=1e-12)


def test_umeyama_composed_with_its_inverse_is_identity():
    x = np.random.default_rng(2).normal(size=(30, 3))
    y = apply(known_similarity(), x)
    fwd, back = umeyama(x, y, with_scale=True), umeyama(y, x, with_scale=True)
    assert fwd.scale * back.scale == pytest.approx(1.0)
    np.testing.assert_allclose(back.R @ fwd.R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(apply(back, apply(fwd, x)), x, atol=1e-10)


def test_umeyama_on_a_planar_trajectory_and_never_a_reflection():
    # rank 2 cross-covariance (all points in z = 0): eq. 43's case, still unique
    rng = np.random.default_rng(3)
    x = np.c_[rng.normal(size=(40, 2)) * 50, np.zeros(40)]
    Rz = se3_from_xyz_rpy(0, 0, 0, 0, 0, 0.4)[:3, :3]
    got = umeyama(x, x @ Rz.T + [1, 2, 0], with_scale=False)
    np.testing.assert_allclose(got.R, Rz, atol=1e-12)
    mirrored = x * [1, -1, 1]  # the best orthogonal map is a reflection; R must stay a rotation
    assert np.linalg.det(umeyama(x, mirrored, with_scale=False).R) == pytest.approx(1.0)


def test_umeyama_degenerate_inputs():
    line = np.c_[np.arange(10.0), np.zeros(10), np.zeros(10)]
    with pytest.raises(DegenerateInputError):
        umeyama(line, line, with_scale=False)
    with pytest.raises(DegenerateInputError):
        umeyama(np.zeros((1, 3)), np.zeros((1, 3)), with_scale=True)
    with pytest.raises(ValueError, match=r"\(5, 3\) and \(4, 3\)"):
        umeyama(np.zeros((5, 3)), np.zeros((4, 3)), with_scale=True)


def test_best_scale_is_the_least_squares_factor():
    x = np.random.default_rng(4).normal(size=(10, 3))
    assert best_scale(x, 0.8 * x).scale == pytest.approx(0.8)
    # by hand: x = (1, 0, 0), (2, 0, 0); y = (1, 0, 0), (3, 0, 0): (1 + 6) / (1 + 4)
    assert best_scale(
        np.array([[1.0, 0, 0], [2, 0, 0]]), np.array([[1.0, 0, 0], [3, 0, 0]])
    ).scale == pytest.approx(1.4)
    with pytest.raises(DegenerateInputError, match="never leaves"):
        best_scale(np.zeros((3, 3)), np.ones((3, 3)))


def test_align_poses_rotates_orientations_and_scales_positions():
    poses = np.stack([se3_from_xyz_rpy(i, 0.1 * i**2, 0, 0, 0, 0.1 * i) for i in range(6)])
    sim = known_similarity()
    target = sim.apply_to_poses(poses)
    np.testing.assert_allclose(target[:, :3, 3], apply(sim, poses[:, :3, 3]))
    aligned, got = align_poses(poses, target, method="7dof")
    np.testing.assert_allclose(aligned, target, atol=1e-10)
    assert got.scale == pytest.approx(1.7)
    same, ident = align_poses(poses, target, method="none")
    np.testing.assert_array_equal(same, poses)
    assert ident.scale == 1.0

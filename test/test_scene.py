"""The side-view geometry (capsule_ros.sim.scene) against the contact model's own kernel and eq. (1)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from capsule_ros.model._contact_kernel import _gap
from capsule_ros.model.params import CapsuleParams, Fold
from capsule_ros.sim import scene as sc

P = CapsuleParams(folds=(Fold(0.012, 1.67e-3, 1.665e-3), Fold(0.030, 1.0e-3, 2.5e-3)))
POSES = [(0.005, 2e-5, 0.0), (0.010, 6e-5, 0.12), (0.014, 8e-5, 0.165), (0.022, -1e-4, -0.16),
         (0.035, 3e-5, -0.05), (0.040, 4e-5, 0.3)]


def kernel_lower_surface(pose: sc.CapsulePose, x: float) -> float | None:
    """The contact kernel's lowest capsule point at x (f(x) - gap), None off the shell."""
    (tx, ty), (hx, hy) = pose.tail, pose.head
    fx = np.array([f.x_b for f in P.folds])
    fh = np.array([f.h for f in P.folds])
    fw = np.array([f.w for f in P.folds])
    g = _gap(x, fx, fh, fw, tx, ty, hx, hy, math.cos(pose.gamma), math.tan(pose.gamma), pose.R, pose.L)
    if g == -1.0:
        return None
    return float(sc.wall_height(P, np.array([x]))[0]) - g


def eq1(x: np.ndarray) -> np.ndarray:
    out = np.zeros_like(x)
    for f in P.folds:
        d = x - f.x_b
        out += np.where(np.abs(d) <= f.w, f.h * np.cos(np.pi * d / (2 * f.w)), 0.0)
    return out


def test_wall_is_eq1_with_every_fold():
    x, z = sc.wall_samples(P, -0.01, 0.05)
    assert np.allclose(z, eq1(x), rtol=0, atol=1e-15)
    for f in P.folds:   # the crest and both edges are sampled
        for xe in (f.x_b - f.w, f.x_b, f.x_b + f.w):
            assert np.min(np.abs(x - xe)) < 1e-12
    assert z.max() == pytest.approx(max(f.h for f in P.folds))


@pytest.mark.parametrize('x_c,delta,gamma', POSES)
def test_lower_surface_is_the_contact_kernels(x_c, delta, gamma):
    pose = sc.capsule_pose(P, x_c, delta, gamma)
    lo, hi = pose.extent
    xs = np.linspace(lo + 1e-7, hi - 1e-7, 401)
    ours = sc.lower_surface(pose, xs)
    for x, z in zip(xs, ours):
        ref = kernel_lower_surface(pose, float(x))
        assert ref is not None and z == pytest.approx(ref, abs=1e-12)
    assert np.all(np.isnan(sc.lower_surface(pose, np.array([lo - 1e-6, hi + 1e-6]))))


@pytest.mark.parametrize('x_c,delta,gamma', POSES)
def test_outline_is_the_stadium_around_the_axis(x_c, delta, gamma):
    pose = sc.capsule_pose(P, x_c, delta, gamma)
    pts = sc.outline(pose, 40)
    (tx, tz), (hx, hz) = pose.tail, pose.head
    a, b = np.array([tx, tz]), np.array([hx, hz])
    ab = b - a
    s = np.clip(((pts - a) @ ab) / (ab @ ab), 0.0, 1.0)
    dist = np.linalg.norm(pts - (a + s[:, None] * ab), axis=1)
    assert np.allclose(dist, P.R, rtol=1e-12)
    # head-sphere centre at x_c, R + L sin g - delta_max (eq. 3); centre of mass mid-axis (eq. 13)
    assert (hx, hz) == pytest.approx((x_c, P.R + P.L * math.sin(gamma) - delta))
    assert pose.com == pytest.approx(((tx + hx) / 2, (tz + hz) / 2))
    assert math.hypot(hx - tx, hz - tz) == pytest.approx(P.L)
    # the lower surface is the bottom of that outline
    low = sc.lower_surface(pose, pts[:, 0])
    assert np.all(low <= pts[:, 1] + 1e-12)


def test_tissue_is_pressed_down_by_the_overlap_of_eq4():
    for x_c, delta, gamma in POSES:
        pose = sc.capsule_pose(P, x_c, delta, gamma)
        s = sc.scene(P, x_c, delta, gamma, x_c, n_tissue=300)
        p = sc.lower_surface(pose, s.tissue_x)
        assert np.allclose(s.wall_z, eq1(s.tissue_x), atol=1e-15)
        assert np.all(s.tissue_z <= s.wall_z)
        touching = s.delta > 0
        assert np.allclose(s.tissue_z[touching], p[touching])
        assert np.allclose(s.delta, np.maximum(0, s.wall_z - np.nan_to_num(p, nan=np.inf)))
        assert np.allclose(sc.penetration(P, pose, s.tissue_x), s.delta)
    # flat wall, level capsule: the deepest overlap is delta_max, under the whole body
    flat = CapsuleParams(folds=())
    s = sc.scene(flat, 0.0, 5e-5, 0.0, 0.0, n_tissue=500)
    assert s.delta.max() == pytest.approx(5e-5)
    body = (s.tissue_x > -P.L + 1e-4) & (s.tissue_x < -1e-4)
    assert np.allclose(s.delta[body], 5e-5)


def test_inner_mass_sits_on_the_axis_x_r_from_the_centre_of_mass():
    pose = sc.capsule_pose(P, 0.01, 5e-5, 0.1)
    x_r = 0.4e-3
    mx, mz = sc.inner_mass_centre(pose, 0.01 + x_r)
    cx, cz = pose.com
    assert mx - cx == pytest.approx(x_r)
    assert (mz - cz) / (mx - cx) == pytest.approx(math.tan(0.1))
    box = sc.inner_mass_box(P, pose, 0.01 + x_r)
    assert box[:4].mean(axis=0) == pytest.approx((mx, mz))
    assert np.linalg.norm(box[1] - box[0]) == pytest.approx(sc.inner_mass_size(P)[0])


def test_pitch_quaternion_turns_the_x_axis_head_up():
    qx, qy, qz, qw = sc.pitch_quaternion(0.2)
    # rotate (1, 0, 0) by the quaternion: the x axis goes to (cos g, 0, sin g)
    x_axis = (1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy + qw * qz), 2 * (qx * qz - qw * qy))
    assert x_axis == pytest.approx((math.cos(0.2), 0.0, math.sin(0.2)))

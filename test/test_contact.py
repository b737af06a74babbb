"""Contact wrench (eqs. 1-26) against geometry: hand results, symmetry, brute force."""
import math

import brute_force_contact as bf
import numpy as np
import pytest
from scipy.optimize import brentq

from capsule_ros.model.contact import ContactModel, fold_profile
from capsule_ros.model.params import CapsuleParams, Fold

FLAT = CapsuleParams(folds=())
BIG_FOLD = CapsuleParams(folds=(Fold(12.66e-3, 2.5e-3, 1.665e-3),))


def overlap_volume_flat(R, L, delta):
    """Volume of a horizontal capsule below y = 0 when sunk by delta (by hand)."""
    segment = R * R * math.acos((R - delta) / R) - (R - delta) * math.sqrt(2 * R * delta - delta ** 2)
    cap = math.pi * delta ** 2 * (3 * R - delta) / 3   # the two half caps make one spherical cap
    return L * segment + cap


@pytest.mark.parametrize('delta', [5e-6, 2.3e-5, 1e-4, 1e-3])
def test_flat_vertical_force_is_stiffness_times_overlap_volume(delta):
    # on flat tissue sigma = E delta / H everywhere, so F_y = E/H * (volume below y = 0)
    p = FLAT
    fx, fy, m = ContactModel(p).wrench(0.0, delta, 0.0)
    expected = p.E / p.H * overlap_volume_flat(p.R, p.L, delta)
    assert fy == pytest.approx(expected, rel=1e-5)
    assert abs(fx) < 1e-12 * fy
    assert abs(m) < 1e-12 * fy * p.R


def test_no_contact_above_the_tissue():
    fx, fy, m = ContactModel(BIG_FOLD).wrench(-30e-3, -1e-4, 0.0)
    assert (fx, fy, m) == (0.0, 0.0, 0.0)


def test_tilting_on_flat_tissue_gives_a_restoring_torque_and_no_net_push():
    cm = ContactModel(FLAT)
    for gamma in (0.01, -0.01):
        # sink the lowered end a little so that both ends touch
        fx, fy, m = cm.wrench(0.0, 3e-5 - min(0.0, cm.L * math.sin(gamma)) / 2, gamma)
        assert fy > 0
        # the body's normal force leans against the tilt: F_x = -tan(gamma) F_y on the body
        assert math.copysign(1, fx) == -math.copysign(1, gamma)


def mirrored(pose, x_b, L):
    """The capsule mirrored about x = x_b: head and tail swap, the pitch flips."""
    x_c, delta, gamma = pose
    tail_x = x_c - L * math.cos(gamma)
    head_y_minus_R = L * math.sin(gamma) - delta
    return 2 * x_b - tail_x, -head_y_minus_R, -gamma


@pytest.mark.parametrize('seed', range(4))
def test_mirror_symmetry_of_a_fold(seed):
    rng = np.random.default_rng(seed)
    p = BIG_FOLD
    x_b = p.folds[0].x_b
    cm = ContactModel(p)
    pose = (x_b + rng.uniform(-8e-3, 18e-3), rng.uniform(-1.5e-3, 1e-4), rng.uniform(-0.15, 0.15))
    fx, fy, m = cm.wrench(*pose)
    fx2, fy2, m2 = cm.wrench(*mirrored(pose, x_b, p.L))
    scale = max(abs(fy), 1e-6)
    assert fy2 == pytest.approx(fy, abs=1e-6 * scale)
    assert fx2 == pytest.approx(-fx, abs=1e-6 * scale)
    assert m2 == pytest.approx(-m, abs=1e-6 * scale * p.R)


@pytest.mark.parametrize('seed', range(6))
def test_matches_brute_force_surface_integral(seed):
    rng = np.random.default_rng(100 + seed)
    p = BIG_FOLD
    cm = ContactModel(p)
    sign = -1.0 if seed % 2 else 1.0   # both pitch signs
    pose = _refit(cm, rng.uniform(6e-3, 34e-3), sign * rng.uniform(0.005, 0.15))
    got = np.array(cm.wrench(*pose))
    ref = bf.wrench(*pose, p.R, p.L, p.E, p.H, [(f.x_b, f.h, f.w) for f in p.folds],
                    n_axial=800, n_angle=1600)
    scale = abs(ref[1])
    assert scale > 0
    assert got[0] == pytest.approx(ref[0], abs=5e-4 * scale)
    assert got[1] == pytest.approx(ref[1], abs=5e-4 * scale)
    assert got[2] == pytest.approx(ref[2], abs=5e-4 * scale * p.R)


def _refit(cm, x_c, gamma):
    """The pose at (x_c, gamma) pressed 100 um deeper than first touch."""
    lo, hi = -5e-3, 2e-3
    fy = lambda d: cm.wrench(x_c, d, gamma)[1] - 1e-3   # noqa: E731
    d0 = brentq(fy, lo, hi, xtol=1e-9)                   # just touching (1 mN)
    return x_c, d0 + 1e-4, gamma


def test_fold_profile_is_eq1():
    p = CapsuleParams()
    f = p.folds[0]
    assert fold_profile(np.array([f.x_b]), p)[0] == pytest.approx(f.h)
    assert fold_profile(np.array([f.x_b + f.w, f.x_b - 2 * f.w]), p) == pytest.approx([0, 0], abs=1e-15)
    x = f.x_b + 0.5 * f.w
    assert fold_profile(np.array([x]), p)[0] == pytest.approx(f.h * math.cos(math.pi / 4))


# ---------------------------------------------------------------- the kernel's fast paths (issue L-2)
TWO_FOLDS = CapsuleParams(folds=(Fold(10e-3, 3.3e-3, 1.05e-3), Fold(24.5e-3, 2.6e-3, 1.15e-3)))


def _poses(p, rng, n):
    """n poses pressed 50-150 um past first touch over the folds of p, both pitch signs."""
    cm = ContactModel(p)
    x_lo = min(f.x_b for f in p.folds) - 2e-3
    x_hi = max(f.x_b for f in p.folds) + p.L
    out = []
    while len(out) < n:
        sign = -1.0 if len(out) % 2 else 1.0
        x_c, g = rng.uniform(x_lo, x_hi), sign * rng.uniform(0.0, 0.25)
        d0 = brentq(lambda d: cm.wrench(x_c, d, g)[1] - 1e-3, -12e-3, 2e-3, xtol=1e-9)   # 1 mN
        out.append((x_c, d0 + rng.uniform(5e-5, 1.5e-4), g))
    return out


@pytest.mark.parametrize('p', [BIG_FOLD, TWO_FOLDS], ids=['one fold', 'two folds'])
def test_the_closed_form_pitch_slopes_are_the_derivative_of_the_wrench(p):
    # against a central difference in gamma of the wrench on a 25x finer quadrature: the closed
    # form is the derivative of the integral; at the default quadrature it differs from the
    # difference quotient by the rule's error in the derivative (~1e-3 of it, a Newton Jacobian)
    rng = np.random.default_rng(7)
    fine = ContactModel(p, panel=0.02e-3, order=8)
    default = ContactModel(p)
    for x_c, d, g in _poses(p, rng, 6):
        w = fine.wrench_and_slope(x_c, d, g, pitch=True)
        assert w[9] == 0.0
        h = 1e-6
        fd = (fine.wrench_and_slope(x_c, d, g + h)[:3] - fine.wrench_and_slope(x_c, d, g - h)[:3]) / (2 * h)
        scale = np.array([1.0, 1.0, 1.0 / p.R]) * max(abs(fd[1]), abs(fd[2]) / p.R)
        assert np.all(np.abs(w[6:9] - fd) <= 2e-5 * scale / np.array([1.0, 1.0, 1.0 / p.R])), (x_c, d, g)
        w0 = default.wrench_and_slope(x_c, d, g, pitch=True)
        assert np.all(np.abs(w0[6:9] - fd) <= 5e-3 * scale / np.array([1.0, 1.0, 1.0 / p.R])), (x_c, d, g)
        assert np.array_equal(w0[:6], default.wrench_and_slope(x_c, d, g))   # the same wrench


@pytest.mark.parametrize('p', [BIG_FOLD, TWO_FOLDS, CapsuleParams(folds=(Fold(12e-3, 3.3e-3, 0.5e-3),))],
                         ids=['one fold', 'two folds', 'steep fold'])
def test_the_contact_edge_search_makes_the_sampled_rules_cuts(p):
    # the concavity-based search and the sampling of every panel cut the x rule at the same
    # contact edges (found to 1e-12 m), so the wrench agrees to rounding and its delta slopes (whose
    # integrand has a square-root edge there) to 1e-8 of them
    rng = np.random.default_rng(11)
    cm = ContactModel(p)
    for x_c, d, g in _poses(p, rng, 40):
        fast = cm.wrench_and_slope(x_c, d, g)
        ref = cm.wrench_and_slope(x_c, d, g, reference=True)
        assert fast[1] > 0.0
        scale = np.array([1, 1, p.R] * 2) * np.repeat([1e-10 * abs(ref[1]), 1e-8 * abs(ref[4])], 3)
        assert np.all(np.abs(fast - ref) <= scale), (x_c, d, g, fast - ref)


def test_tissue_above_a_spheres_centre_has_no_closed_form_pitch_slope():
    # the head pitched down onto a high fold: the tissue stands above the head sphere's centre,
    # the column's contact ends at the sphere's silhouette and the kernel says so (Newton then
    # takes a finite difference); the wrench itself is the reference rule's
    p = CapsuleParams(folds=(Fold(20e-3, 3.3e-3, 1.6e-3),))
    cm = ContactModel(p)
    pose = (20e-3, 0.5e-3, -0.35)
    w = cm.wrench_and_slope(*pose, pitch=True)
    assert w[9] > 0.0
    assert np.allclose(w[:6], cm.wrench_and_slope(*pose, reference=True), rtol=1e-10, atol=0.0)
    assert cm.wrench_and_slope(*_refit(cm, 20e-3, 0.05), pitch=True)[9] == 0.0

"""An independent check of the contact wrench: a brute-force surface integral.

Written apart from ``capsule_ros.model.contact`` on purpose: the capsule
surface is parametrised in its own body frame (cylinder by axial position and
angle, the two hemispheres by polar angles about the axis), every surface
element facing down is pressed by ``E delta / (H + f)`` along its inward
normal, and forces and torques are summed with the midpoint rule.
"""
from __future__ import annotations

import numpy as np


def fold_height(x, folds):
    f = np.zeros_like(x)
    for x_b, h, w in folds:
        d = x - x_b
        f = f + np.where(np.abs(d) <= w, h * np.cos(np.pi * d / (2 * w)), 0.0)
    return f


def _accumulate(points, normals, area, E, H, folds, C):
    x, y = points[0], points[1]
    f = fold_height(x, folds)
    down = normals[1] < 0.0
    delta = np.where(down, np.maximum(0.0, f - y), 0.0)
    sigma = E * delta / (H + f)
    fx = -(sigma * normals[0] * area).sum()
    fy = -(sigma * normals[1] * area).sum()
    # torque about +z of each element's force at its point, relative to C
    m = ((x - C[0]) * (-sigma * normals[1] * area) - (y - C[1]) * (-sigma * normals[0] * area)).sum()
    return np.array([fx, fy, m])


def wrench(x_c, delta_max, gamma, R, L, E, H, folds, n_axial=1500, n_angle=3000):
    """(F_x, F_y, M) by brute force; ``folds`` = [(x_b, h, w), ...]."""
    a = np.array([np.cos(gamma), np.sin(gamma), 0.0])        # axis, tail -> head
    n1 = np.array([-np.sin(gamma), np.cos(gamma), 0.0])      # in-plane normal to the axis
    ez = np.array([0.0, 0.0, 1.0])
    T = np.array([x_c - L * np.cos(gamma), R - delta_max, 0.0])
    Hc = np.array([x_c, R + L * np.sin(gamma) - delta_max, 0.0])
    C = 0.5 * (T + Hc)
    total = np.zeros(3)
    # cylinder: T + s a + R (cos p n1 + sin p ez), only the lower half can face down
    ds = L / n_axial
    dp = np.pi / n_angle
    s = (np.arange(n_axial) + 0.5) * ds
    p = np.pi / 2 + (np.arange(n_angle) + 0.5) * dp
    S, P = np.meshgrid(s, p, indexing='ij')
    nrm = np.cos(P)[None] * n1[:, None, None] + np.sin(P)[None] * ez[:, None, None]
    pts = T[:, None, None] + S[None] * a[:, None, None] + R * nrm
    total += _accumulate(pts, nrm, R * ds * dp, E, H, folds, C)
    # hemispheres: centre + R (cos th * axis_dir + sin th (cos p n1 + sin p ez))
    n_th = n_axial
    dth = (np.pi / 2) / n_th
    th = (np.arange(n_th) + 0.5) * dth
    dpp = 2 * np.pi / (2 * n_angle)
    pp = (np.arange(2 * n_angle) + 0.5) * dpp
    TH, PP = np.meshgrid(th, pp, indexing='ij')
    for centre, axis_dir in ((T, -a), (Hc, a)):
        nrm = (np.cos(TH)[None] * axis_dir[:, None, None]
               + np.sin(TH)[None] * (np.cos(PP)[None] * n1[:, None, None]
                                     + np.sin(PP)[None] * ez[:, None, None]))
        pts = centre[:, None, None] + R * nrm
        area = R * R * np.sin(TH) * dth * dpp
        total += _accumulate(pts, nrm, area, E, H, folds, C)
    return total

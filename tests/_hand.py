"""Hand-written reference formulas shared by the oracle tests (no code under test)."""

import math

import numpy as np


def rotation_section_2_1_2(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rz(psi) Ry(theta) Rx(phi), element by element as printed in the thesis'
    section 2.1.2 (body to ground: the columns are the body axes in ground axes)."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    return np.array([
        [ct * cp, st * sf * cp - cf * sp, sf * sp + st * cf * cp],
        [ct * sp, cf * cp + st * sf * sp, st * cf * sp - sf * cp],
        [-st, ct * sf, ct * cf],
    ])


def rotation_partials(phi: float, theta: float, psi: float, eps: float = 1e-6):
    """dR/dphi, dR/dtheta, dR/dpsi of :func:`rotation_section_2_1_2` by central
    differences."""
    out = []
    for k in range(3):
        a, b = [phi, theta, psi], [phi, theta, psi]
        a[k] += eps
        b[k] -= eps
        out.append((rotation_section_2_1_2(*a) - rotation_section_2_1_2(*b)) / (2 * eps))
    return out

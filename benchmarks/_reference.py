"""Plain-Python transcription of the ground-frame model: the speed baseline that the
benchmarks measure the compiled kernels against, in the same run."""

import math


def python_derivative(s, u, c):
    """ds/dt for list inputs; ``c`` is ``VehicleParams.kernel_constants()`` as a list."""
    m, ixx, iyy, izz, l1, l2, l3, l4, l5, l6, mux, muy, muz, mup, mut, mus, g = c
    sf, cf = math.sin(s[6]), math.cos(s[6])
    st, ct = math.sin(s[8]), math.cos(s[8])
    sp, cp = math.sin(s[10]), math.cos(s[10])
    fwd, up = u[0] + u[1], u[2] + u[3] + u[4]
    return [
        s[1], (fwd * ct * cp - up * (sf * sp + st * cf * cp) - mux * s[1]) / m,
        s[3], (fwd * ct * sp - up * (st * cf * sp - sf * cp) - muy * s[3]) / m,
        s[5], (-fwd * st - up * ct * cf - muz * s[5]) / m,
        s[7], ((u[2] - u[3]) * l1 - m * g * l6 * sf * ct - mup * s[7]) / ixx,
        s[9], ((u[2] + u[3]) * l3 - u[4] * l4 - fwd * l5 - m * g * l6 * cf * st - mut * s[9]) / iyy,
        s[11], ((u[0] - u[1]) * l2 - mus * s[11]) / izz,
    ]


def python_rk4(s, u, c, h):
    """One classical RK4 step in plain Python."""
    k1 = python_derivative(s, u, c)
    k2 = python_derivative([a + 0.5 * h * b for a, b in zip(s, k1)], u, c)
    k3 = python_derivative([a + 0.5 * h * b for a, b in zip(s, k2)], u, c)
    k4 = python_derivative([a + h * b for a, b in zip(s, k3)], u, c)
    return [a + h / 6 * (p + 2 * q + 2 * r + w) for a, p, q, r, w in zip(s, k1, k2, k3, k4)]

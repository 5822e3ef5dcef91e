"""2x2 linear algebra and the zero-order-hold discretisation of one Aero 2 axis, in plain
floats (no numpy: the FMUs that bundle ``fmu_src`` need no packages), for the Kalman filter
of :mod:`fmu_src.estimation`."""
from __future__ import annotations

import math

Matrix2 = tuple[float, float, float, float]
"""A 2x2 matrix, row-major (m11, m12, m21, m22)."""


def mul(x: Matrix2, y: Matrix2) -> Matrix2:
    """x y."""
    return (x[0] * y[0] + x[1] * y[2], x[0] * y[1] + x[1] * y[3],
            x[2] * y[0] + x[3] * y[2], x[2] * y[1] + x[3] * y[3])


def add(x: Matrix2, y: Matrix2) -> Matrix2:
    """x + y."""
    return (x[0] + y[0], x[1] + y[1], x[2] + y[2], x[3] + y[3])


def transpose(x: Matrix2) -> Matrix2:
    """The transpose."""
    return (x[0], x[2], x[1], x[3])


def inverse(x: Matrix2) -> Matrix2:
    """The inverse (x must be regular)."""
    det = x[0] * x[3] - x[1] * x[2]
    return (x[3] / det, -x[1] / det, -x[2] / det, x[0] / det)


def spectral_radius(x: Matrix2) -> float:
    """Largest |eigenvalue| of a real 2x2 matrix."""
    half_trace = 0.5 * (x[0] + x[3])
    # (trace/2)^2 - det, written without its cancellation.
    discriminant = 0.25 * (x[0] - x[3]) ** 2 + x[1] * x[2]
    if discriminant >= 0.0:
        return abs(half_trace) + math.sqrt(discriminant)
    return math.sqrt(x[0] * x[3] - x[1] * x[2])  # complex pair: |lambda|^2 = det


def is_schur_stable(x: Matrix2) -> bool:
    """Whether both eigenvalues of a real 2x2 matrix lie strictly inside the unit circle.

    Jury's test on p(z) = det(z I - x): p(1) > 0, p(-1) > 0 and det x < 1, with
    p(+-1) = det(I -+ x) in factored form, so that a marginal eigenvalue (p(1) = 0, as a free
    integrator that gets no gain has) is decided exactly rather than by rounding the
    spectral radius to either side of 1.
    """
    p_plus = (1.0 - x[0]) * (1.0 - x[3]) - x[1] * x[2]
    p_minus = (1.0 + x[0]) * (1.0 + x[3]) - x[1] * x[2]
    return p_plus > 0.0 and p_minus > 0.0 and x[0] * x[3] - x[1] * x[2] < 1.0


def zoh(inertia: float, damping: float, stiffness: float,
        h: float) -> tuple[Matrix2, tuple[float, float]]:
    """Zero-order-hold discretisation of one axis, J q'' = -D q' - K q + tau, state (q, q').

    exp([[A, B], [0, 0]] h) by scaling and squaring: the Taylor series of the scaled step
    (infinity-norm of A t <= 1/2) summed until its terms no longer change the sum, then
    squared back, with [[P, G], [0, 1]]^2 = [[P^2, P G + G], [0, 1]]. A series rather than
    the closed form because the closed form divides by K (0 on yaw) or by the eigenvalue gap
    (0 when critically damped) and loses digits near either.

    Returns
    -------
    (phi, gamma) : tuple
        The state transition over h (2x2) and the response of (q rad, q' rad/s) to a unit
        torque (N*m) held over h.
    """
    a = (0.0, 1.0, -stiffness / inertia, -damping / inertia)
    b = (0.0, 1.0 / inertia)
    norm = h * max(1.0, stiffness / inertia + damping / inertia)
    squarings = max(0, math.ceil(math.log2(2.0 * norm)))
    t = h / 2.0**squarings
    phi, gamma = (1.0, 0.0, 0.0, 1.0), (b[0] * t, b[1] * t)
    term, n = (1.0, 0.0, 0.0, 1.0), 1
    while True:
        term = tuple(v * t / n for v in mul(term, a))  # (A t)^n / n!
        g_term = (t / (n + 1) * (term[0] * b[0] + term[1] * b[1]),
                  t / (n + 1) * (term[2] * b[0] + term[3] * b[1]))
        new_phi, new_gamma = add(phi, term), (gamma[0] + g_term[0], gamma[1] + g_term[1])
        if new_phi == phi and new_gamma == gamma:
            break
        phi, gamma, n = new_phi, new_gamma, n + 1
    for _ in range(squarings):
        gamma = (phi[0] * gamma[0] + phi[1] * gamma[1] + gamma[0],
                 phi[2] * gamma[0] + phi[3] * gamma[1] + gamma[1])
        phi = mul(phi, phi)
    return phi, gamma


def steady_state_prior(phi: Matrix2, q: Matrix2, r: float) -> Matrix2:
    """The stabilising solution P (prior covariance) of the filter's discrete Riccati equation
    P = phi P phi' - phi P C' (C P C' + r)^-1 C P phi' + q, with C = [1, 0].

    The Riccati recursion is iterated in doubling steps (the structure-preserving doubling
    algorithm: its iteration k gives the recursion's 2^k-th iterate from P = 0), so it
    converges in a few dozen iterations whatever h, where the plain recursion needs about
    1 / (1 - rho^2) steps: thousands at 2 ms, more at finer steps. Stops when an iteration
    leaves P unchanged to 1e-15 relative.
    """
    a_k, g_k, h_k = transpose(phi), (1.0 / r, 0.0, 0.0, 0.0), q
    for _ in range(64):
        w = inverse(add((1.0, 0.0, 0.0, 1.0), mul(g_k, h_k)))
        a_w = mul(a_k, w)
        new_h = add(h_k, mul(transpose(a_k), mul(h_k, mul(w, a_k))))
        g_k = add(g_k, mul(a_w, mul(g_k, transpose(a_k))))
        a_k = mul(a_w, a_k)
        done = max(abs(x - y) for x, y in zip(new_h, h_k)) <= 1e-15 * max(map(abs, new_h))
        h_k = new_h
        if done:
            break
    return h_k

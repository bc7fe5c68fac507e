"""Numba kernels of the material laws: energy, first Piola-Kirchhoff stress, tangent.

Each law is split into an element part W(F) and a volumetric part U(J), so that
U can be evaluated either per element or at averaged nodal volumes
(see ``assembly``). Codes and parameter layouts are owned by ``materials``.

The public functions return new arrays (for users and tests); the element
loops call the ``*_into`` / ``add_*`` forms, which write into caller-owned
buffers: S3 (10, 3, 3) and S9 (2, 9, 9) scratch, so nothing is allocated per
element.
"""
import math

import numpy as np

from .tensor import _njit, add_cross_hessian, add_outer, cofactor_into, cross_into, ddot, det3, matmul_into

MUSCLE = 0  # params: mu, alpha, beta, w0, kappa, sigma_max, gamma, lambda_opt, v_max (sigma_max > 0: Hill active term)
N_PARAMS = 10
NEO_HOOKE = 1  # params: mu, bulk


@_njit
def element_part_into(code, p, F, H, m, wa, want_tangent, P, A, S3, S9):
    """Element part for one F with cofactor H: sets P (3x3) and, if want_tangent, A (9x9);
    returns W."""
    P[:, :] = 0.0
    if want_tangent:
        A[:, :] = 0.0
    if code == MUSCLE:
        mu, alpha, beta, w0, sigma_max = p[0], p[1], p[2], p[3], p[5]
        hill = sigma_max > 0.0  # then wa is the activation of the Hill term, not Ehret's w_a
        wa_ehret = 0.0 if hill else wa
        L, Q, FQ, HL, dK = S3[0], S3[1], S3[2], S3[3], S3[4]
        for i in range(3):
            for j in range(3):
                mm = m[i] * m[j]
                L[i, j] = (1.0 - w0) * mm + (w0 / 3.0 if i == j else 0.0)
                Q[i, j] = L[i, j] + wa_ehret * mm
        matmul_into(F, Q, FQ)
        I = ddot(F, FQ)
        matmul_into(H, L, HL)
        K = ddot(H, HL)
        eI = math.exp(alpha * (I - 1.0))
        eK = math.exp(beta * (K - 1.0))
        W = 0.25 * mu * ((eI - 1.0) / alpha + (eK - 1.0) / beta)
        f1 = 0.25 * mu * eI
        g1 = 0.25 * mu * eK
        cross_into(HL, F, dK)  # dK/dF = 2 (H L) x F; FQ: dI/dF = 2 F Q
        for i in range(3):
            for j in range(3):
                FQ[i, j] *= 2.0
                dK[i, j] *= 2.0
                P[i, j] = f1 * FQ[i, j] + g1 * dK[i, j]
        if want_tangent:
            add_outer(A, alpha * f1, FQ, FQ)
            add_outer(A, beta * g1, dK, dK)
            for i in range(3):
                for J in range(3):
                    for L_ in range(3):
                        A[3 * i + J, 3 * i + L_] += 2.0 * f1 * Q[J, L_]
            # d2K = 2 [ ((F x dF) L) x F + (H L) x dF ]; the first is the bilinear
            # form dH1 : dH2 L with dH = F x dF, i.e. DH^T (I (x) L) DH
            add_cross_hessian(A, 2.0 * g1, HL)
            DH, Y = S9[0], S9[1]
            DH[:, :] = 0.0
            add_cross_hessian(DH, 1.0, F)
            for k in range(3):
                for L_ in range(3):
                    for b in range(9):
                        Y[3 * k + L_, b] = (L[L_, 0] * DH[3 * k, b] + L[L_, 1] * DH[3 * k + 1, b]
                                            + L[L_, 2] * DH[3 * k + 2, b])
            for a in range(9):
                for b in range(a, 9):  # symmetric: upper triangle, mirrored
                    s = 0.0
                    for c in range(9):
                        s += DH[c, a] * Y[c, b]
                    A[a, b] += 2.0 * g1 * s
                    if b != a:
                        A[b, a] += 2.0 * g1 * s
        if hill and wa != 0.0:
            W += hill_active_into(wa * sigma_max, p[6], p[7], F, m, want_tangent, P, A, S3[5])
        return W
    else:  # NEO_HOOKE, isochoric part mu/2 (J^-2/3 I1 - 3)
        mu = p[0]
        J = det3(F)
        I1 = ddot(F, F)
        Jm23 = J ** (-2.0 / 3.0)
        W = 0.5 * mu * (Jm23 * I1 - 3.0)
        w1 = 0.5 * mu * Jm23
        wJ = -mu / 3.0 * I1 * Jm23 / J
        for i in range(3):
            for j in range(3):
                P[i, j] = 2.0 * w1 * F[i, j] + wJ * H[i, j]
        if want_tangent:
            w1J = -mu / 3.0 * Jm23 / J
            wJJ = 5.0 * mu / 9.0 * I1 * Jm23 / (J * J)
            dI1 = S3[0]
            for i in range(3):
                for j in range(3):
                    dI1[i, j] = 2.0 * F[i, j]
            add_outer(A, w1J, dI1, H)
            add_outer(A, w1J, H, dI1)
            add_outer(A, wJJ, H, H)
            for a in range(9):
                A[a, a] += 2.0 * w1
            add_cross_hessian(A, wJ, F)
        return W


@_njit
def force_length(lam, gamma, lam_opt):
    """Hill active force-length relation (Thelen 2003): exp(-(lam/lam_opt - 1)^2 / gamma)."""
    x = lam / lam_opt - 1.0
    return math.exp(-x * x / gamma)


@_njit
def hill_active_into(s, gamma, lam_opt, F, m, want_tangent, P, A, G):
    """Hill-type active fibre term of nominal fibre stress s f_L(lambda), lambda = |F m|, added
    to P and A; returns its energy s * int_1^lambda f_L (so P and A derive from it, FEniCS-style).

    P = s f_L(lam) (F m (x) m) / lam;
    A = s (f_L' lam - f_L) / lam^3 G (x) G + s f_L / lam (I (x) m m), with G = F m (x) m.
    """
    fm0 = F[0, 0] * m[0] + F[0, 1] * m[1] + F[0, 2] * m[2]
    fm1 = F[1, 0] * m[0] + F[1, 1] * m[1] + F[1, 2] * m[2]
    fm2 = F[2, 0] * m[0] + F[2, 1] * m[1] + F[2, 2] * m[2]
    lam = math.sqrt(fm0 * fm0 + fm1 * fm1 + fm2 * fm2)
    fl = force_length(lam, gamma, lam_opt)
    r = math.sqrt(gamma)
    W = s * 0.5 * lam_opt * math.sqrt(math.pi) * r * (math.erf((lam / lam_opt - 1.0) / r)
                                                     - math.erf((1.0 / lam_opt - 1.0) / r))
    fm = (fm0, fm1, fm2)
    for i in range(3):
        for J in range(3):
            G[i, J] = fm[i] * m[J]
            P[i, J] += s * fl / lam * G[i, J]
    if want_tangent:
        dfl = -2.0 * (lam / lam_opt - 1.0) / (gamma * lam_opt) * fl
        add_outer(A, s * (dfl * lam - fl) / lam ** 3, G, G)
        c = s * fl / lam
        for i in range(3):
            for J in range(3):
                for L_ in range(3):
                    A[3 * i + J, 3 * i + L_] += c * m[J] * m[L_]
    return W


HILL_K = 0.25        # Hill's a/F0, the curvature of the force-velocity hyperbola (Hill 1938)
ECCENTRIC_MAX = 1.8  # force while lengthening fast, over the isometric force (Katz 1939)


@_njit
def force_velocity_factor(rate, v_max):
    """Hill's force-velocity factor f_V and its slope at fibre stretch rate `rate` (1/s):
    shortening (rate < 0): the hyperbola (1 + x) / (1 - x / k), x = rate / v_max, 0 past v_max;
    lengthening: 1 + (f_ecc - 1) rate / (rate + c), c set so the slope is continuous at 0."""
    if rate <= 0.0:
        x = rate / v_max
        if x <= -1.0:
            return 0.0, 0.0
        d = 1.0 - x / HILL_K
        return (1.0 + x) / d, (1.0 + 1.0 / HILL_K) / (v_max * d * d)
    c = (ECCENTRIC_MAX - 1.0) * HILL_K * v_max / (1.0 + HILL_K)
    return 1.0 + (ECCENTRIC_MAX - 1.0) * rate / (rate + c), (ECCENTRIC_MAX - 1.0) * c / ((rate + c) * (rate + c))


@_njit
def add_force_velocity(s, gamma, lam_opt, v_max, F, Fdot, m, cv, want_tangent, P, A, G):
    """The Hill active term's force-velocity factor: the active fibre stress s f_L(lambda) is
    multiplied by f_V(rate) (force_velocity_factor), rate = d lambda/dt; this adds the
    difference, P += s f_L (f_V - 1) (F m (x) m) / lambda (zero at rest, dissipative: f_V' >= 0).

    Tangent (symmetric part, for the symmetric solver): cv s f_L f_V' (G/lambda) (x) (G/lambda)
    plus the term at fixed rate, as in hill_active_into; the small dependence of the rate on F
    at fixed Fdot is left out (modified Newton).
    """
    fm0 = F[0, 0] * m[0] + F[0, 1] * m[1] + F[0, 2] * m[2]
    fm1 = F[1, 0] * m[0] + F[1, 1] * m[1] + F[1, 2] * m[2]
    fm2 = F[2, 0] * m[0] + F[2, 1] * m[1] + F[2, 2] * m[2]
    lam = math.sqrt(fm0 * fm0 + fm1 * fm1 + fm2 * fm2)
    rate = (fm0 * (Fdot[0, 0] * m[0] + Fdot[0, 1] * m[1] + Fdot[0, 2] * m[2])
            + fm1 * (Fdot[1, 0] * m[0] + Fdot[1, 1] * m[1] + Fdot[1, 2] * m[2])
            + fm2 * (Fdot[2, 0] * m[0] + Fdot[2, 1] * m[1] + Fdot[2, 2] * m[2])) / lam
    fv, dfv = force_velocity_factor(rate, v_max)
    g = fv - 1.0
    fl = force_length(lam, gamma, lam_opt)
    fm = (fm0, fm1, fm2)
    c = s * fl * g / lam
    for i in range(3):
        for J in range(3):
            G[i, J] = fm[i] * m[J]
            P[i, J] += c * G[i, J]
    if want_tangent:
        add_outer(A, cv * s * fl * dfv / (lam * lam), G, G)
        dfl = -2.0 * (lam / lam_opt - 1.0) / (gamma * lam_opt) * fl
        add_outer(A, s * g * (dfl * lam - fl) / lam ** 3, G, G)
        for i in range(3):
            for J in range(3):
                for L_ in range(3):
                    A[3 * i + J, 3 * i + L_] += c * m[J] * m[L_]


@_njit
def force_velocity(s, gamma, lam_opt, v_max, F, Fdot, m, cv, want_tangent):
    """(P, A) of add_force_velocity alone, for users and tests."""
    P = np.zeros((3, 3))
    A = np.zeros((9, 9))
    G = np.empty((3, 3))
    add_force_velocity(s, gamma, lam_opt, v_max, F, Fdot, m, cv, want_tangent, P, A, G)
    return P, A


@_njit
def element_part(code, p, F, m, wa, want_tangent):
    """Return (W, P, A) of the element part for one deformation gradient."""
    P = np.zeros((3, 3))
    A = np.zeros((9, 9))
    H = np.empty((3, 3))
    cofactor_into(F, H)
    S3 = np.empty((10, 3, 3))
    S9 = np.empty((2, 9, 9))
    W = element_part_into(code, p, F, H, m, wa, want_tangent, P, A, S3, S9)
    return W, P, A


@_njit
def volumetric(code, p, J):
    """Return (U, U', U'') of the volumetric part."""
    if code == MUSCLE:
        mu, kappa = p[0], p[4]
        # coupled penalty mu/(4 kappa) (det C^-kappa - 1), det C = J^2
        t = math.exp(-2.0 * kappa * math.log(J))
        return (0.25 * mu / kappa * (t - 1.0), -0.5 * mu * t / J,
                0.5 * mu * (2.0 * kappa + 1.0) * t / (J * J))
    bulk = p[1]
    return (0.25 * bulk * (J * J - 1.0 - 2.0 * math.log(J)),
            0.5 * bulk * (J - 1.0 / J), 0.5 * bulk * (1.0 + 1.0 / (J * J)))


@_njit
def add_pressure(dU, d2U, F, H, want_tangent, P, A):
    """Add a volumetric term with U'(J) = dU, U''(J) = d2U: P += dU H,
    A += d2U H (x) H + dU dH/dF. With d2U = 0 it is the element part of the
    averaged-nodal-volume term."""
    for i in range(3):
        for j in range(3):
            P[i, j] += dU * H[i, j]
    if want_tangent:
        if d2U != 0.0:
            add_outer(A, d2U, H, H)
        add_cross_hessian(A, dU, F)


@_njit
def full_stress(code, p, F, m, wa, want_tangent):
    """Element part plus the volumetric part at the element's own J."""
    W, P, A = element_part(code, p, F, m, wa, want_tangent)
    U, dU, d2U = volumetric(code, p, det3(F))
    H = np.empty((3, 3))
    cofactor_into(F, H)
    add_pressure(dU, d2U, F, H, want_tangent, P, A)
    return W + U, P, A


@_njit
def add_kelvin_voigt(eta, F, Fdot, cv, want_tangent, P, A, S3, S9):
    """P += eta F Edot, Edot = sym(F^T Fdot); A += the symmetric part of its tangent
    (see ``kelvin_voigt``)."""
    Ed, G, Av = S3[8], S3[9], S9[0]
    for I in range(3):
        for J in range(3):
            Ed[I, J] = 0.5 * (F[0, I] * Fdot[0, J] + F[1, I] * Fdot[1, J] + F[2, I] * Fdot[2, J]
                              + F[0, J] * Fdot[0, I] + F[1, J] * Fdot[1, I] + F[2, J] * Fdot[2, I])
    for i in range(3):
        for J in range(3):
            P[i, J] += eta * (F[i, 0] * Ed[0, J] + F[i, 1] * Ed[1, J] + F[i, 2] * Ed[2, J])
    if not want_tangent:
        return
    # column b = (m, N): dF = e_m e_N^T, dFdot = cv dF
    for mm in range(3):
        for N in range(3):
            # G = sym(dF^T Fdot + cv F^T dF): (dF^T Fdot)_IJ = d_IN Fdot_mJ, (F^T dF)_IJ = F_mI d_JN
            for I in range(3):
                for J in range(3):
                    g = 0.0
                    if I == N:
                        g += Fdot[mm, J] + cv * F[mm, J]
                    if J == N:
                        g += Fdot[mm, I] + cv * F[mm, I]
                    G[I, J] = 0.5 * g
            b = 3 * mm + N
            for i in range(3):
                for J in range(3):
                    s = F[i, 0] * G[0, J] + F[i, 1] * G[1, J] + F[i, 2] * G[2, J]
                    if i == mm:
                        s += Ed[N, J]
                    Av[3 * i + J, b] = eta * s
    for a in range(9):
        for b in range(9):
            A[a, b] += 0.5 * (Av[a, b] + Av[b, a])


@_njit
def kelvin_voigt(eta, F, Fdot, cv, want_tangent):
    """Viscous stress P = eta F Edot, Edot = sym(F^T Fdot) (objective, dissipative).

    The tangent is d/dd with dF = dd and dFdot = cv dd (cv = dv/dd of the
    integrator); only its symmetric part is returned for the symmetric solver.
    """
    P = np.zeros((3, 3))
    A = np.zeros((9, 9))
    S3 = np.empty((10, 3, 3))
    S9 = np.empty((2, 9, 9))
    add_kelvin_voigt(eta, F, Fdot, cv, want_tangent, P, A, S3, S9)
    return P, A

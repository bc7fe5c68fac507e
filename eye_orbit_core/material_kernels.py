"""Numba kernels of the material laws: energy, first Piola-Kirchhoff stress, tangent.

Each law is split into an element part W(F) and a volumetric part U(J), so that
U can be evaluated either per element or at averaged nodal volumes
(see ``assembly``). Codes and parameter layouts are owned by ``materials``.
"""
import math

import numpy as np

from .tensor import _njit, add_cross_hessian, add_outer, cofactor, cross, det3

MUSCLE = 0  # params: mu, alpha, beta, w0, kappa
NEO_HOOKE = 1  # params: mu, bulk


@_njit
def element_part(code, p, F, m, wa, want_tangent):
    """Return (W, P, A) of the element part for one deformation gradient."""
    P = np.zeros((3, 3))
    A = np.zeros((9, 9))
    if code == MUSCLE:
        mu, alpha, beta, w0 = p[0], p[1], p[2], p[3]
        M = np.outer(m, m)
        L = (1.0 - w0) * M
        for i in range(3):
            L[i, i] += w0 / 3.0
        Q = L + wa * M
        FQ = F @ Q
        I = np.sum(F * FQ)
        H = cofactor(F)
        HL = H @ L
        K = np.sum(H * HL)
        eI = math.exp(alpha * (I - 1.0))
        eK = math.exp(beta * (K - 1.0))
        W = 0.25 * mu * ((eI - 1.0) / alpha + (eK - 1.0) / beta)
        f1 = 0.25 * mu * eI
        g1 = 0.25 * mu * eK
        dI = 2.0 * FQ
        dK = 2.0 * cross(HL, F)
        P += f1 * dI + g1 * dK
        if want_tangent:
            add_outer(A, alpha * f1, dI, dI)
            add_outer(A, beta * g1, dK, dK)
            for i in range(3):
                for J in range(3):
                    for L_ in range(3):
                        A[3 * i + J, 3 * i + L_] += 2.0 * f1 * Q[J, L_]
            # d2K = 2 [ ((F x dF) L) x F + (H L) x dF ]
            add_cross_hessian(A, 2.0 * g1, HL)
            E = np.zeros((3, 3))
            for b in range(9):
                E[b // 3, b % 3] = 1.0
                G = cross(cross(F, E) @ L, F)
                E[b // 3, b % 3] = 0.0
                for a in range(9):
                    A[a, b] += 2.0 * g1 * G[a // 3, a % 3]
        return W, P, A
    else:  # NEO_HOOKE, isochoric part mu/2 (J^-2/3 I1 - 3)
        mu = p[0]
        J = det3(F)
        H = cofactor(F)
        I1 = np.sum(F * F)
        Jm23 = J ** (-2.0 / 3.0)
        W = 0.5 * mu * (Jm23 * I1 - 3.0)
        w1 = 0.5 * mu * Jm23
        wJ = -mu / 3.0 * I1 * Jm23 / J
        P += 2.0 * w1 * F + wJ * H
        if want_tangent:
            w1J = -mu / 3.0 * Jm23 / J
            wJJ = 5.0 * mu / 9.0 * I1 * Jm23 / (J * J)
            dI1 = 2.0 * F
            add_outer(A, w1J, dI1, H)
            add_outer(A, w1J, H, dI1)
            add_outer(A, wJJ, H, H)
            for a in range(9):
                A[a, a] += 2.0 * w1
            add_cross_hessian(A, wJ, F)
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
def full_stress(code, p, F, m, wa, want_tangent):
    """Element part plus the volumetric part at the element's own J."""
    W, P, A = element_part(code, p, F, m, wa, want_tangent)
    J = det3(F)
    U, dU, d2U = volumetric(code, p, J)
    H = cofactor(F)
    P += dU * H
    if want_tangent:
        add_outer(A, d2U, H, H)
        add_cross_hessian(A, dU, F)
    return W + U, P, A


@_njit
def kelvin_voigt(eta, F, Fdot, cv, want_tangent):
    """Viscous stress P = eta F Edot, Edot = sym(F^T Fdot) (objective, dissipative).

    The tangent is d/dd with dF = dd and dFdot = cv dd (cv = dv/dd of the
    integrator); only its symmetric part is returned for the symmetric solver.
    """
    C = F.T @ Fdot
    Ed = 0.5 * (C + C.T)
    P = eta * (F @ Ed)
    A = np.zeros((9, 9))
    if want_tangent:
        E = np.zeros((3, 3))
        for b in range(9):
            E[b // 3, b % 3] = 1.0
            G = E.T @ Fdot + cv * (F.T @ E)
            dP = eta * (E @ Ed + F @ (0.5 * (G + G.T)))
            E[b // 3, b % 3] = 0.0
            for a in range(9):
                A[a, b] += dP[a // 3, a % 3]
        A = 0.5 * (A + A.T)
    return P, A

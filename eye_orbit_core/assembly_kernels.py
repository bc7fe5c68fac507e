"""Numba kernels: element and averaged-nodal-volume assembly into node-space 3x3 blocks,
and the reduction of node-space blocks to the solver's DOFs (free components
and rigid-body DOFs). Index maps are precomputed once in ``assembly``.
"""
import numba as nb
import numpy as np

from .material_kernels import element_part, full_stress, kelvin_voigt, volumetric
from .tensor import add_cross_hessian, cofactor, det3


@nb.njit(cache=True)
def _ke_from_A(A, dN, V, Ke):
    """Ke[3a+i, 3b+k] += V sum_JL A[3i+J, 3k+L] dN[a,J] dN[b,L]."""
    D = np.zeros((9, 12))
    for r in range(9):
        for b in range(4):
            for k in range(3):
                s = 0.0
                for L in range(3):
                    s += A[r, 3 * k + L] * dN[b, L]
                D[r, 3 * b + k] = s
    for a in range(4):
        for i in range(3):
            for c in range(12):
                s = 0.0
                for J in range(3):
                    s += dN[a, J] * D[3 * i + J, c]
                Ke[3 * a + i, c] += V * s


@nb.njit(cache=True, parallel=True)
def element_forces(u, v, acc, tets, dN, V0, code, params, fibre, act, nodal_vol, eta, rho,
                   cM, cV, want_K, fe, Ke, energy):
    """Per-element internal + inertial + viscous force (m,12) and effective tangent (m,12,12).

    cM, cV: d(acceleration)/dd and d(velocity)/dd of the integrator (0 in statics).
    """
    m = tets.shape[0]
    for e in nb.prange(m):
        ue = np.empty((4, 3))
        ve = np.empty((4, 3))
        for a in range(4):
            for i in range(3):
                ue[a, i] = u[tets[e, a], i]
                ve[a, i] = v[tets[e, a], i]
        G = dN[e]
        F = np.eye(3) + ue.T @ G
        if nodal_vol[e]:
            W, P, A = element_part(code[e], params[e], F, fibre[e], act[e], want_K)
        else:
            W, P, A = full_stress(code[e], params[e], F, fibre[e], act[e], want_K)
        if eta[e] > 0.0:
            Fd = ve.T @ G
            Pv, Av = kelvin_voigt(eta[e], F, Fd, cV, want_K)
            P += Pv
            if want_K:
                A += Av
        energy[e] = W * V0[e]
        for a in range(4):
            for i in range(3):
                s = 0.0
                for J in range(3):
                    s += P[i, J] * G[a, J]
                fe[e, 3 * a + i] = V0[e] * s
        Ke[e, :, :] = 0.0
        if want_K:
            _ke_from_A(A, G, V0[e], Ke[e])
        if rho[e] > 0.0:
            mm = rho[e] * V0[e] / 20.0
            for a in range(4):
                for b in range(4):
                    w = mm * (2.0 if a == b else 1.0)
                    for i in range(3):
                        fe[e, 3 * a + i] += w * acc[tets[e, b], i]
                        if want_K:
                            Ke[e, 3 * a + i, 3 * b + i] += cM * w


@nb.njit(cache=True)
def scatter(tets, fe, Ke, blockpos, want_K, f, blocks):
    """Add element vectors to node forces and element matrices to node blocks."""
    m = tets.shape[0]
    for e in range(m):
        for a in range(4):
            n = tets[e, a]
            for i in range(3):
                f[n, i] += fe[e, 3 * a + i]
        if want_K:
            for a in range(4):
                for b in range(4):
                    p = blockpos[e, 4 * a + b]
                    for i in range(3):
                        for k in range(3):
                            blocks[p, i, k] += Ke[e, 3 * a + i, 3 * b + k]


@nb.njit(cache=True)
def nodal_volume(u, tets, dN, V0, elems, corner_g, gV, gcode, gparams,
                 inc_ptr, inc_elem, inc_corner, patch_ptr, patch_nodes, loc, pair_ptr, pair_pos,
                 want_K, f, blocks):
    """Averaged-nodal-volume part: sum_a V_a U(J_a), J_a = sum_e v_e / sum_e V_e over
    the elements of a node's patch (per volumetric group). Returns its energy."""
    ng = gV.shape[0]
    ne = elems.shape[0]
    Jn = np.zeros(ng)
    Hs = np.empty((ne, 3, 3))
    Fs = np.empty((ne, 3, 3))
    for q in range(ne):
        e = elems[q]
        ue = np.empty((4, 3))
        for a in range(4):
            for i in range(3):
                ue[a, i] = u[tets[e, a], i]
        F = np.eye(3) + ue.T @ dN[e]
        Fs[q] = F
        Hs[q] = cofactor(F)
        ve = V0[e] * det3(F) / 4.0
        for a in range(4):
            Jn[corner_g[q, a]] += ve
    U = np.empty(ng)
    dU = np.empty(ng)
    d2U = np.empty(ng)
    energy = 0.0
    for g in range(ng):
        Jn[g] /= gV[g]
        U[g], dU[g], d2U[g] = volumetric(gcode[g], gparams[g], Jn[g])
        energy += gV[g] * U[g]
    Ke = np.zeros((12, 12))
    for q in range(ne):
        e = elems[q]
        pbar = 0.0
        for a in range(4):
            pbar += 0.25 * dU[corner_g[q, a]]
        H = Hs[q]
        G = dN[e]
        for a in range(4):
            n = tets[e, a]
            for i in range(3):
                s = 0.0
                for J in range(3):
                    s += H[i, J] * G[a, J]
                f[n, i] += pbar * V0[e] * s
        if want_K:
            A = np.zeros((9, 9))
            add_cross_hessian(A, pbar, Fs[q])
            Ke[:, :] = 0.0
            _ke_from_A(A, G, V0[e], Ke)
            # element-local pairs are always in the patch of the element's first corner
            g0 = corner_g[q, 0]
            for a in range(4):
                la = loc[q, 0, a]
                for b in range(4):
                    lb = loc[q, 0, b]
                    npn = patch_ptr[g0 + 1] - patch_ptr[g0]
                    p = pair_pos[pair_ptr[g0] + la * npn + lb]
                    for i in range(3):
                        for k in range(3):
                            blocks[p, i, k] += Ke[3 * a + i, 3 * b + k]
    if want_K:
        for g in range(ng):
            p0 = patch_ptr[g]
            npn = patch_ptr[g + 1] - p0
            gv = np.zeros((npn, 3))
            for t in range(inc_ptr[g], inc_ptr[g + 1]):
                q = inc_elem[t]
                c = inc_corner[t]
                e = elems[q]
                H = Hs[q]
                G = dN[e]
                for b in range(4):
                    lb = loc[q, c, b]
                    for i in range(3):
                        s = 0.0
                        for J in range(3):
                            s += H[i, J] * G[b, J]
                        gv[lb, i] += 0.25 * V0[e] * s
            w = d2U[g] / gV[g]
            for a in range(npn):
                for b in range(npn):
                    p = pair_pos[pair_ptr[g] + a * npn + b]
                    for i in range(3):
                        for k in range(3):
                            blocks[p, i, k] += w * gv[a, i] * gv[b, k]
    return energy


@nb.njit(cache=True)
def reduce_free(f, blocks, red, free_pairs, free_pos, r, data):
    """Free-node part of the reduction: copy residual components and 3x3 blocks."""
    n = f.shape[0]
    for a in range(n):
        for i in range(3):
            d = red[a, i]
            if d >= 0:
                r[d] += f[a, i]
    for t in range(free_pairs.shape[0]):
        p = free_pairs[t]
        for c in range(9):
            q = free_pos[t, c]
            if q >= 0:
                data[q] += blocks[p, c // 3, c % 3]


@nb.njit(cache=True)
def reduce_slaved(f, blocks, targets_idx, targets_T, slaved_nodes, sl_pairs, sl_rows, sl_cols, sl_pos, r, data):
    """Blocks touching slaved nodes: data += T_a^T K_ab T_b; residual += T_a^T f_a.

    targets_idx[n, 6] / targets_T[n, 3, 6]: the reduced DOFs a node moves with and
    dx_node = T dd (identity columns for free nodes, [I, -R X^ Tan] for slaved ones).
    """
    for s in range(slaved_nodes.shape[0]):
        a = slaved_nodes[s]
        for c in range(6):
            d = targets_idx[a, c]
            if d >= 0:
                v = 0.0
                for i in range(3):
                    v += targets_T[a, i, c] * f[a, i]
                r[d] += v
    for t in range(sl_pairs.shape[0]):
        p = sl_pairs[t]
        a = sl_rows[t]
        b = sl_cols[t]
        KT = blocks[p] @ targets_T[b]
        M = targets_T[a].T @ KT
        for c1 in range(6):
            for c2 in range(6):
                q = sl_pos[t, 6 * c1 + c2]
                if q >= 0:
                    data[q] += M[c1, c2]


@nb.njit(cache=True)
def block_matvec(rows, cols, blocks, x, y):
    """y += K x for node-space blocks."""
    for p in range(rows.shape[0]):
        a = rows[p]
        b = cols[p]
        for i in range(3):
            s = 0.0
            for k in range(3):
                s += blocks[p, i, k] * x[b, k]
            y[a, i] += s

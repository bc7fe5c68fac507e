"""Numba kernels of the reduced model: element and nodal-volume forces and tangents projected
onto the reduced unknowns, over a sampled set only.

A local mesh holds the sampled units' nodes; W[n] (n_local, 3, n_red) is the projection of
node n: rows of the POD basis for free components, zero for fixed ones, [I, -R hat(X)] in the
body's six columns for nodes a rigid body carries. A unit's projected force is W_e^T f_e and
its projected tangent W_e^T K_e W_e, so nothing of mesh size is touched per call. Online
(``reduced_internal``) the weighted unit forces are summed into local node forces first and
projected once per node (W^T is linear), the tangents staged per element; the rotation columns
of W are only needed for the tangent (the force's torque is axial(R^T sum_k f_k X_k^T)).

The element family reuses the FE's element kernel (``assembly_kernels._element``) with zero
density (the mass is projected exactly, once, in ``inertia``) and zero nodal pressure: the
averaged-nodal-volume term is its own family of units, one per node group, whose energy
V_g U(J_g) is local to the group's patch of elements.
"""
import numba as nb
import numpy as np

from ..assembly_kernels import _element, _gradient_into
from ..material_kernels import add_pressure, volumetric
from ..tensor import cofactor_into, det3

_njit = nb.njit(cache=True, error_model="numpy")


@_njit
def _project_force(fe, tets, e, W, g):
    """g = W_e^T fe for the (4, 3) force fe of local element e."""
    g[:] = 0.0
    for a in range(4):
        n = tets[e, a]
        for i in range(3):
            f = fe[a, i]
            if f != 0.0:
                for c in range(W.shape[2]):
                    g[c] += W[n, i, c] * f


@_njit
def _stage_tangent(Ke, tets, e, W, w, Kb, Wb):
    """Stage w Ke (as a 12x12 matrix) and W_e (12, n_red) of local element e, for the one
    matrix product that projects all staged tangents (ReducedProblem._project_tangents)."""
    for a in range(4):
        n = tets[e, a]
        for i in range(3):
            for c in range(W.shape[2]):
                Wb[3 * a + i, c] = W[n, i, c]
            for b in range(4):
                for k in range(3):
                    Kb[3 * a + i, 3 * b + k] = w * Ke[4 * a + b, i, k]


@_njit
def _blocks_from_stress(P, A, G, V, want_K, fe, Ke, D):
    """Node forces fe_a = V P G_a and blocks K_ab = V G_a . A . G_b of one element."""
    for a in range(4):
        for i in range(3):
            fe[a, i] = V * (P[i, 0] * G[a, 0] + P[i, 1] * G[a, 1] + P[i, 2] * G[a, 2])
    if want_K:
        for r in range(9):
            for b in range(4):
                for k in range(3):
                    D[r, 3 * b + k] = A[r, 3 * k] * G[b, 0] + A[r, 3 * k + 1] * G[b, 1] + A[r, 3 * k + 2] * G[b, 2]
        for a in range(4):
            for b in range(4):
                for i in range(3):
                    for k in range(3):
                        c = 3 * b + k
                        Ke[4 * a + b, i, k] = V * (G[a, 0] * D[3 * i, c] + G[a, 1] * D[3 * i + 1, c]
                                                   + G[a, 2] * D[3 * i + 2, c])


@_njit
def _element_unit(t, sel, u, v, tets, dN, V0, code, params, fibre, act, nodal_vol, eta, cV, want_K, zero,
                  fe, Ke, S3, S9, F, Fd, H, P, A, D):
    """Force and blocks of the element part of sampled element sel[t] (no mass, no nodal
    pressure); returns its energy."""
    return _element(sel[t], u, v, u, tets, dN, V0, code, params, fibre, act, nodal_vol, zero, eta, zero,
                    0.0, cV, want_K, fe, Ke, S3, S9, F, Fd, H, P, A, D)


@_njit
def _workspace():
    """Scratch arrays of one element evaluation (_element's S3, S9, F, Fd, H, P, A, D, fe, Ke)."""
    return (np.empty((10, 3, 3)), np.empty((2, 9, 9)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)),
            np.empty((3, 3)), np.empty((9, 9)), np.empty((9, 12)), np.empty((4, 3)), np.empty((16, 3, 3)))


@_njit
def lift_nodes(q, qv, bc, bR, bv, Vloc, u0, node_body, X, dynamic, u, v):
    """Local node displacements u and velocities v (zero unless dynamic): basis rows for the
    tissue, the exact pose x = c + (R - I) X, v = c' + R (w x X) for nodes body b carries."""
    nr = q.shape[0]
    for n in range(u.shape[0]):
        b = node_body[n]
        if b < 0:
            for i in range(3):
                su = u0[n, i]
                sv = 0.0
                for c in range(nr):
                    su += Vloc[n, i, c] * q[c]
                    sv += Vloc[n, i, c] * qv[c]
                u[n, i] = su
                v[n, i] = sv if dynamic else 0.0
        else:
            x0, x1, x2 = X[n, 0], X[n, 1], X[n, 2]
            w0, w1, w2 = bv[b, 3], bv[b, 4], bv[b, 5]
            wx0, wx1, wx2 = w1 * x2 - w2 * x1, w2 * x0 - w0 * x2, w0 * x1 - w1 * x0
            for i in range(3):
                R = bR[b]
                u[n, i] = bc[b, i] + R[i, 0] * x0 + R[i, 1] * x1 + R[i, 2] * x2 - X[n, i]
                v[n, i] = (bv[b, i] + R[i, 0] * wx0 + R[i, 1] * wx1 + R[i, 2] * wx2) if dynamic else 0.0


@_njit
def _carried_rows(bR, node_body, X, body_dof0, W):
    """The rotation columns -R hat(X) of the projection rows of carried nodes."""
    for n in range(W.shape[0]):
        b = node_body[n]
        if b >= 0:
            d = body_dof0[b] + 3
            R = bR[b]
            x0, x1, x2 = X[n, 0], X[n, 1], X[n, 2]
            for i in range(3):  # (R hat X)[i, :] = R[i] x-products: hat(X) columns
                W[n, i, d] = -(R[i, 1] * x2 - R[i, 2] * x1)
                W[n, i, d + 1] = -(R[i, 2] * x0 - R[i, 0] * x2)
                W[n, i, d + 2] = -(R[i, 0] * x1 - R[i, 1] * x0)


@_njit
def _project_nodes(fnode, Vloc, node_body, X, bR, body_dof0, res, moments):
    """res += W^T fnode over the local nodes: V^T f for the tissue, the force and torque
    X x (R^T f) on the body of a carried node; moments[b] += sum_k f_k X_k^T."""
    nr = Vloc.shape[2]
    for n in range(fnode.shape[0]):
        b = node_body[n]
        f0, f1, f2 = fnode[n, 0], fnode[n, 1], fnode[n, 2]
        if b < 0:
            for c in range(nr):
                res[c] += Vloc[n, 0, c] * f0 + Vloc[n, 1, c] * f1 + Vloc[n, 2, c] * f2
        else:
            d = body_dof0[b]
            res[d] += f0
            res[d + 1] += f1
            res[d + 2] += f2
            for i in range(3):
                for j in range(3):
                    moments[b, i, j] += fnode[n, i] * X[n, j]
    for b in range(moments.shape[0]):  # torque = axial(R^T M): sum_k X_k x (R^T f_k)
        d = body_dof0[b]
        R, M = bR[b], moments[b]
        Z = np.zeros((3, 3))
        for i in range(3):
            for j in range(3):
                Z[i, j] = R[0, i] * M[0, j] + R[1, i] * M[1, j] + R[2, i] * M[2, j]
        res[d + 3] += Z[2, 1] - Z[1, 2]
        res[d + 4] += Z[0, 2] - Z[2, 0]
        res[d + 5] += Z[1, 0] - Z[0, 1]


@_njit
def reduced_internal(q, qv, bc, bR, bv, Vloc, u0, node_body, X, body_dof0, dynamic, tets, dN, V0, code, params,
                     fibre, act, nodal_vol, eta, cV, el_sel, el_w, g_ptr, g_el, gV, gcode, gparams, g_w, g_pel,
                     want_K, volume_hessian, u, v, fnode, W, KB, WB, K, res, moments):
    """The sampled units' internal forces of a reduced state in one call: lift the local nodes,
    sum the weighted element and nodal-volume forces into fnode, project them (res, moments);
    with want_K, stage the tangents (KB, WB, rank-one group terms into K; the groups' volume
    Hessians only with volume_hessian). Returns the weighted stored energy."""
    lift_nodes(q, qv, bc, bR, bv, Vloc, u0, node_body, X, dynamic, u, v)
    if want_K:
        _carried_rows(bR, node_body, X, body_dof0, W)
    fnode[:, :] = 0.0
    ne = el_sel.shape[0]
    energy = element_family(u, v, tets, dN, V0, code, params, fibre, act, nodal_vol, eta, cV, want_K, el_sel, el_w,
                            W, KB[:ne], WB[:ne], fnode)
    if g_w.shape[0]:
        energy += group_family(u, tets, dN, V0, g_ptr, g_el, gV, gcode, gparams, want_K, volume_hessian, g_w, W,
                               g_pel, K, KB[ne:], WB[ne:], fnode)
    _project_nodes(fnode, Vloc, node_body, X, bR, body_dof0, res, moments)
    return energy


@_njit
def element_family(u, v, tets, dN, V0, code, params, fibre, act, nodal_vol, eta, cV, want_K, sel, w, W,
                   KB, WB, fnode):
    """Weighted element units: fnode (local node forces) += w_e f_e; with want_K, stages w_e K_e
    and W_e in KB[t], WB[t] (sum_t WB[t]^T KB[t] WB[t] is the projected tangent). Returns
    sum w_e W_e (the stored element energy)."""
    S3, S9, F, Fd, H, P, A, D, fe, Ke = _workspace()
    zero = np.zeros(V0.shape[0])
    energy = 0.0
    for t in range(sel.shape[0]):
        e = sel[t]
        energy += w[t] * _element_unit(t, sel, u, v, tets, dN, V0, code, params, fibre, act, nodal_vol, eta,
                                       cV, want_K, zero, fe, Ke, S3, S9, F, Fd, H, P, A, D)
        for a in range(4):
            for i in range(3):
                fnode[tets[e, a], i] += w[t] * fe[a, i]
        if want_K:
            _stage_tangent(Ke, tets, e, W, w[t], KB[t], WB[t])
    return energy


@nb.njit(cache=True, parallel=True, error_model="numpy")
def element_contributions(u, v, tets, dN, V0, code, params, fibre, act, nodal_vol, eta, sel, W, out):
    """out[t] = W_e^T f_e for each element unit sel[t] (ECSW training)."""
    zero = np.zeros(V0.shape[0])
    for t in nb.prange(sel.shape[0]):
        S3, S9, F, Fd, H, P, A, D, fe, Ke = _workspace()
        _element_unit(t, sel, u, v, tets, dN, V0, code, params, fibre, act, nodal_vol, eta, 0.0, False, zero,
                      fe, Ke, S3, S9, F, Fd, H, P, A, D)
        _project_force(fe, tets, sel[t], W, out[t])


@_njit
def group_family(u, tets, dN, V0, inc_ptr, inc_el, gV, gcode, gparams, want_K, volume_hessian, w, W, pel, K, KB, WB,
                 fnode):
    """Weighted nodal-volume units (the local groups, weights w): group g has energy
    gV U(J_g), J_g = sum_e (V_e/4) det F_e / gV over its elements inc_el[inc_ptr[g]:inc_ptr[g+1]].
    Each element of the groups (pel, the unique ones) is evaluated once: its volume and volume
    gradient (projected too for the tangent); the groups then only combine them. fnode as in
    element_family; with want_K the rank-one terms go to K and the volume Hessians are staged in
    KB[t], WB[t] for pel[t] (with volume_hessian). Returns sum w_g gV U(J_g)."""
    nr = W.shape[2]
    ne = V0.shape[0]
    vol = np.zeros(ne)
    hv = np.zeros((ne, 4, 3))
    p = np.zeros((ne, nr)) if want_K else np.zeros((1, nr))
    coef = np.zeros(ne)
    F = np.empty((3, 3))
    H = np.empty((3, 3))
    for t in range(pel.shape[0]):
        e = pel[t]
        G = dN[e]
        _gradient_into(u, tets, e, G, F)
        for i in range(3):
            F[i, i] += 1.0
        cofactor_into(F, H)
        q = 0.25 * V0[e]
        vol[e] = q * det3(F)
        for a in range(4):
            for i in range(3):
                hv[e, a, i] = q * (H[i, 0] * G[a, 0] + H[i, 1] * G[a, 1] + H[i, 2] * G[a, 2])
        if want_K:
            _project_force(hv[e], tets, e, W, p[e])
    gr = np.empty(nr)
    energy = 0.0
    for g in range(w.shape[0]):
        s = 0.0
        for k in range(inc_ptr[g], inc_ptr[g + 1]):
            s += vol[inc_el[k]]
        U, dU, d2U = volumetric(gcode[g], gparams[g], s / gV[g])
        energy += w[g] * gV[g] * U
        c = w[g] * dU
        for k in range(inc_ptr[g], inc_ptr[g + 1]):
            coef[inc_el[k]] += c
        if want_K:
            gr[:] = 0.0
            for k in range(inc_ptr[g], inc_ptr[g + 1]):
                e = inc_el[k]
                for i in range(nr):
                    gr[i] += p[e, i]
            c2 = w[g] * d2U / gV[g]
            for i in range(nr):
                for j in range(nr):
                    K[i, j] += c2 * gr[i] * gr[j]
    for t in range(pel.shape[0]):  # each element's volume gradient with the summed U' of its groups
        e = pel[t]
        for a in range(4):
            for i in range(3):
                fnode[tets[e, a], i] += coef[e] * hv[e, a, i]
    if want_K and volume_hessian:
        # U' times the Hessian of each element's volume, with the summed coefficient of its groups
        P = np.empty((3, 3))
        A = np.empty((9, 9))
        D = np.empty((9, 12))
        fe = np.empty((4, 3))
        Ke = np.empty((16, 3, 3))
        for t in range(pel.shape[0]):
            e = pel[t]
            if coef[e] == 0.0:
                KB[t, :, :] = 0.0
                continue
            _gradient_into(u, tets, e, dN[e], F)
            for i in range(3):
                F[i, i] += 1.0
            cofactor_into(F, H)
            P[:, :] = 0.0
            A[:, :] = 0.0
            add_pressure(1.0, 0.0, F, H, True, P, A)  # d det F / dF = H, d2 det F = cross hessian
            _blocks_from_stress(P, A, dN[e], 0.25 * V0[e], True, fe, Ke, D)
            _stage_tangent(Ke, tets, e, W, coef[e], KB[t], WB[t])
    return energy


@nb.njit(cache=True, parallel=True, error_model="numpy")
def group_contributions(u, tets, dN, V0, inc_ptr, inc_el, gV, gcode, gparams, sel, W, out):
    """out[t] = projected force of nodal-volume unit sel[t] (ECSW training)."""
    nr = W.shape[2]
    for t in nb.prange(sel.shape[0]):
        F = np.empty((3, 3))
        H = np.empty((3, 3))
        fe = np.empty((4, 3))
        gvec = np.empty(nr)
        out[t, :] = 0.0
        _group_unit_force(sel[t], u, tets, dN, V0, inc_ptr, inc_el, gV, gcode, gparams, W, out[t], gvec, F, H, fe)


@_njit
def _group_unit_force(g, u, tets, dN, V0, inc_ptr, inc_el, gV, gcode, gparams, W, r, gvec, F, H, fe):
    """Projected force U'(J_g) W^T grad(V_g J_g) of one group, added into r (no node forces)."""
    s = 0.0
    for t in range(inc_ptr[g], inc_ptr[g + 1]):
        e = inc_el[t]
        _gradient_into(u, tets, e, dN[e], F)
        for i in range(3):
            F[i, i] += 1.0
        s += 0.25 * V0[e] * det3(F)
    U, dU, d2U = volumetric(gcode[g], gparams[g], s / gV[g])
    for t in range(inc_ptr[g], inc_ptr[g + 1]):
        e = inc_el[t]
        G = dN[e]
        _gradient_into(u, tets, e, G, F)
        for i in range(3):
            F[i, i] += 1.0
        cofactor_into(F, H)
        for a in range(4):
            for i in range(3):
                fe[a, i] = 0.25 * V0[e] * dU * (H[i, 0] * G[a, 0] + H[i, 1] * G[a, 1] + H[i, 2] * G[a, 2])
        _project_force(fe, tets, e, W, gvec)
        for c in range(r.shape[0]):
            r[c] += gvec[c]


@_njit
def stretch_mean(q, bc, bR, Vloc, u0, node_body, X, tets, dN, fibre, wV):
    """sum_e wV_e |F_e m_e| / sum_e wV_e over a few elements of a reduced state's local nodes."""
    u = np.empty((Vloc.shape[0], 3))
    lift_nodes(q, q, bc, bR, np.zeros((bR.shape[0], 6)), Vloc, u0, node_body, X, False, u, u.copy())
    F = np.empty((3, 3))
    s = 0.0
    for e in range(tets.shape[0]):
        _gradient_into(u, tets, e, dN[e], F)
        m = fibre[e]
        n2 = 0.0
        for i in range(3):
            x = m[i] + F[i, 0] * m[0] + F[i, 1] * m[1] + F[i, 2] * m[2]
            n2 += x * x
        s += wV[e] * np.sqrt(n2)
    return s / wV.sum()


@_njit
def section_force(q, qv, bc, bR, bv, Vloc, u0, node_body, X, tets, dN, V0, code, params, fibre, act, nodal_vol, eta,
                  cut, corner_g, g_ptr, g_el, gV, gcode, gparams, distal, weights, parts):
    """Weighted sum over the elements `cut` (those straddling a section, or a trained subset of
    them) of their internal forces on the nodes flagged `distal`: the force the rest of the body
    exerts across the section. Nodal pressures come from the groups corner_g (cut, 4) of each
    element's corners, their J_g from the patch elements g_el[g_ptr[g]:g_ptr[g+1]]. The local
    nodes are lifted from the reduced state first (lift_nodes). parts (len(cut), 3), if not
    empty, receives each element's own (unweighted) contribution (for training weights)."""
    u = np.empty((Vloc.shape[0], 3))
    v = np.empty((Vloc.shape[0], 3))
    lift_nodes(q, qv, bc, bR, bv, Vloc, u0, node_body, X, True, u, v)
    ng = gV.shape[0]
    dU = np.zeros(ng)
    F = np.empty((3, 3))
    vol = np.full(V0.shape[0], np.nan)  # each patch element's V_e det F_e / 4, once (patches overlap)
    for g in range(ng):
        s = 0.0
        for t in range(g_ptr[g], g_ptr[g + 1]):
            e = g_el[t]
            if vol[e] != vol[e]:
                _gradient_into(u, tets, e, dN[e], F)
                for i in range(3):
                    F[i, i] += 1.0
                vol[e] = 0.25 * V0[e] * det3(F)
            s += vol[e]
        dU[g] = volumetric(gcode[g], gparams[g], s / gV[g])[1]
    pbar = np.zeros(V0.shape[0])
    zero = np.zeros(V0.shape[0])
    for t in range(cut.shape[0]):
        if nodal_vol[cut[t]]:
            pbar[cut[t]] = 0.25 * (dU[corner_g[t, 0]] + dU[corner_g[t, 1]] + dU[corner_g[t, 2]] + dU[corner_g[t, 3]])
    S3, S9, _, Fd, H, P, A, D, fe, Ke = _workspace()  # F above is reused
    out = np.zeros(3)
    for t in range(cut.shape[0]):
        e = cut[t]
        _element(e, u, v, u, tets, dN, V0, code, params, fibre, act, nodal_vol, pbar, eta, zero, 0.0, 0.0, False,
                 fe, Ke, S3, S9, F, Fd, H, P, A, D)
        for i in range(3):
            c = 0.0
            for a in range(4):
                if distal[tets[e, a]]:
                    c += fe[a, i]
            out[i] += weights[t] * c
            if parts.shape[0]:
                parts[t, i] = c
    return out

"""Numba kernels: element and averaged-nodal-volume assembly into node-space 3x3 blocks,
and the reduction of node-space blocks to the solver's DOFs (free components
and rigid-body DOFs). Index maps are precomputed once in ``assembly``.

Parallel scatter without atomics: each thread owns a range of node ids (block
rows) and only adds rows it owns; elements inside one thread's range are added
as they are computed, the thin layer of elements between ranges is buffered
first. Two parallel regions per call, so the cost stays sane when the cores
are shared with other processes (a colouring needs one barrier per colour).
Per-element work uses per-chunk scratch buffers, never per-element allocation.
"""
import numba as nb
import numpy as np

from .material_kernels import MUSCLE, add_force_velocity, add_kelvin_voigt, add_pressure, element_part_into, volumetric
from .tensor import cofactor_into, det3

@nb.njit(cache=True, error_model="numpy")
def _gradient_into(x, tets, e, G, out):
    """out = sum_a x[tets[e, a]] (x) G[a] (the displacement or velocity gradient)."""
    for i in range(3):
        for J in range(3):
            s = 0.0
            for a in range(4):
                s += x[tets[e, a], i] * G[a, J]
            out[i, J] = s


@nb.njit(cache=True, error_model="numpy")
def _element(e, u, v, acc, tets, dN, V0, code, params, fibre, act, nodal_vol, pbar, eta, rho, cM, cV,
             want_K, fe, Ke, S3, S9, F, Fd, H, P, A, D):
    """Force fe (4, 3) and effective tangent blocks Ke (16, 3, 3) of element e; returns W V0.

    Elements with nodal volumetric integration get the pressure pbar[e] (the element
    part of that term); the others their own volumetric part.
    """
    G = dN[e]
    _gradient_into(u, tets, e, G, F)
    for i in range(3):
        F[i, i] += 1.0
    cofactor_into(F, H)
    W = element_part_into(code[e], params[e], F, H, fibre[e], act[e], want_K, P, A, S3, S9)
    if nodal_vol[e]:
        add_pressure(pbar[e], 0.0, F, H, want_K, P, A)
    else:
        U, dU, d2U = volumetric(code[e], params[e], det3(F))
        W += U
        add_pressure(dU, d2U, F, H, want_K, P, A)
    p = params[e]
    force_velocity = code[e] == MUSCLE and p[5] > 0.0 and p[8] > 0.0 and act[e] != 0.0
    if eta[e] > 0.0 or force_velocity:
        _gradient_into(v, tets, e, G, Fd)
    if eta[e] > 0.0:
        add_kelvin_voigt(eta[e], F, Fd, cV, want_K, P, A, S3, S9)
    if force_velocity:
        add_force_velocity(act[e] * p[5], p[6], p[7], p[8], F, Fd, fibre[e], cV, want_K, P, A, S3[5])
    V = V0[e]
    mm = rho[e] * V / 20.0  # consistent mass: mm (1 + delta_ab) I
    for a in range(4):
        for i in range(3):
            s = V * (P[i, 0] * G[a, 0] + P[i, 1] * G[a, 1] + P[i, 2] * G[a, 2])
            if mm > 0.0:
                for b in range(4):
                    s += mm * (2.0 if a == b else 1.0) * acc[tets[e, b], i]
            fe[a, i] = s
    if want_K:
        # K_ab[i, k] = V sum_JL A[3i+J, 3k+L] G[a,J] G[b,L]; symmetric, so blocks a <= b
        for r in range(9):
            for b in range(4):
                for k in range(3):
                    D[r, 3 * b + k] = A[r, 3 * k] * G[b, 0] + A[r, 3 * k + 1] * G[b, 1] + A[r, 3 * k + 2] * G[b, 2]
        for a in range(4):
            for b in range(a, 4):
                K = Ke[4 * a + b]
                for i in range(3):
                    for k in range(3):
                        c = 3 * b + k
                        K[i, k] = V * (G[a, 0] * D[3 * i, c] + G[a, 1] * D[3 * i + 1, c] + G[a, 2] * D[3 * i + 2, c])
                if mm > 0.0:
                    w = cM * mm * (2.0 if a == b else 1.0)
                    for i in range(3):
                        K[i, i] += w
                if b != a:
                    for i in range(3):
                        for k in range(3):
                            Ke[4 * b + a, k, i] = K[i, k]
    return W * V


@nb.njit(cache=True, parallel=True, error_model="numpy")
def element_assemble(u, v, acc, tets, dN, V0, code, params, fibre, act, nodal_vol, pbar, eta, rho,
                     cM, cV, want_K, blockpos, part_elems, part_ptr, slot, node_bounds, f, blocks, energy):
    """Internal + inertial + viscous element forces and effective tangents, added into node
    forces f (n, 3) and node blocks (n_blocks, 3, 3); energy[e] = W V0.

    cM, cV: d(acceleration)/dd and d(velocity)/dd of the integrator (0 in statics).
    Parallel without atomics in two phases: thread k owns the nodes
    node_bounds[k] <= n < node_bounds[k+1] and runs part_elems[part_ptr[k]:part_ptr[k+1]].
    An element whose nodes a single thread owns (slot[e] < 0) is added directly;
    the others (slot[e] >= 0, a thin interface layer) are buffered and then added
    by the owner of each block row.
    """
    nparts = part_ptr.shape[0] - 1
    n_if = 0
    for e in range(slot.shape[0]):
        if slot[e] >= 0:
            n_if += 1
    fbuf = np.empty((n_if, 4, 3))
    kbuf = np.empty((n_if, 16, 3, 3))
    for k in nb.prange(nparts):
        S3 = np.empty((10, 3, 3))
        S9 = np.empty((2, 9, 9))
        F = np.empty((3, 3))
        Fd = np.empty((3, 3))
        H = np.empty((3, 3))
        P = np.empty((3, 3))
        A = np.empty((9, 9))
        D = np.empty((9, 12))
        fe = np.empty((4, 3))
        Ke = np.empty((16, 3, 3))
        for t in range(part_ptr[k], part_ptr[k + 1]):
            e = part_elems[t]
            sl = slot[e]
            if sl >= 0:
                energy[e] = _element(e, u, v, acc, tets, dN, V0, code, params, fibre, act, nodal_vol, pbar,
                                     eta, rho, cM, cV, want_K, fbuf[sl], kbuf[sl],
                                     S3, S9, F, Fd, H, P, A, D)
                continue
            energy[e] = _element(e, u, v, acc, tets, dN, V0, code, params, fibre, act, nodal_vol, pbar,
                                 eta, rho, cM, cV, want_K, fe, Ke, S3, S9, F, Fd, H, P, A, D)
            _add_element(tets, e, blockpos, fe, Ke, want_K, 0, f.shape[0], f, blocks)
    if n_if:
        iface = np.empty(n_if, np.int64)
        for e in range(slot.shape[0]):
            if slot[e] >= 0:
                iface[slot[e]] = e
        for k in nb.prange(nparts):
            for s in range(n_if):
                e = iface[s]
                _add_element(tets, e, blockpos, fbuf[s], kbuf[s], want_K,
                             node_bounds[k], node_bounds[k + 1], f, blocks)


@nb.njit(cache=True, error_model="numpy")
def _add_element(tets, e, blockpos, fe, Ke, want_K, lo, hi, f, blocks):
    """Add the rows of element e's force and blocks whose node is in [lo, hi)."""
    for a in range(4):
        n = tets[e, a]
        if n < lo or n >= hi:
            continue
        for i in range(3):
            f[n, i] += fe[a, i]
        if want_K:
            for b in range(4):
                p = blockpos[e, 4 * a + b]
                for i in range(3):
                    for k in range(3):
                        blocks[p, i, k] += Ke[4 * a + b, i, k]


@nb.njit(cache=True, parallel=True, error_model="numpy")
def nodal_pressures(u, tets, dN, V0, elems, corner_g, inc_ptr, inc_elem, gV, gcode, gparams,
                    want_K, pbar, hg, d2U):
    """First pass of the averaged-nodal-volume term: nodal J_g = sum_e v_e/4 / sum_e V_e/4,
    the element pressures pbar[e] = mean of U'(J_g) over its corners, hg[q, b] =
    V_e/4 H_e dN_b (the nodal-volume gradient pieces) and U''(J_g). Returns sum_g V_g U(J_g)."""
    ne = elems.shape[0]
    ng = gV.shape[0]
    vq = np.empty(ne)
    for q in nb.prange(ne):
        e = elems[q]
        F = np.empty((3, 3))
        _gradient_into(u, tets, e, dN[e], F)
        for i in range(3):
            F[i, i] += 1.0
        vq[q] = 0.25 * V0[e] * det3(F)
        if want_K:
            H = np.empty((3, 3))
            cofactor_into(F, H)
            for b in range(4):
                for i in range(3):
                    hg[q, b, i] = 0.25 * V0[e] * (H[i, 0] * dN[e, b, 0] + H[i, 1] * dN[e, b, 1]
                                                  + H[i, 2] * dN[e, b, 2])
    dU = np.empty(ng)
    Ug = np.empty(ng)
    for g in nb.prange(ng):
        s = 0.0
        for t in range(inc_ptr[g], inc_ptr[g + 1]):
            s += vq[inc_elem[t]]
        U, dU[g], d2U[g] = volumetric(gcode[g], gparams[g], s / gV[g])
        Ug[g] = gV[g] * U
    for q in nb.prange(ne):
        pbar[elems[q]] = 0.25 * (dU[corner_g[q, 0]] + dU[corner_g[q, 1]] + dU[corner_g[q, 2]]
                                 + dU[corner_g[q, 3]])
    return Ug.sum()


@nb.njit(cache=True, parallel=True, error_model="numpy")
def nodal_patch(hg, d2U, gV, loc, inc_ptr, inc_elem, inc_corner, patch_ptr, patch_nodes, pair_ptr,
                pair_pos, row_bounds, blocks):
    """Patch term of the averaged-nodal-volume tangent: blocks += U''(J_g)/V_g g_a (x) g_b
    over the node pairs of each patch, g_a = dJ_g V_g / dx_a. Chunk k owns block rows
    row_bounds[k] <= node < row_bounds[k+1], so chunks never write the same block."""
    ng = gV.shape[0]
    gv = np.zeros((patch_nodes.shape[0], 3))
    for g in nb.prange(ng):
        p0 = patch_ptr[g]
        for t in range(inc_ptr[g], inc_ptr[g + 1]):
            q = inc_elem[t]
            c = inc_corner[t]
            for b in range(4):
                lb = p0 + loc[q, c, b]
                for i in range(3):
                    gv[lb, i] += hg[q, b, i]
    for k in nb.prange(row_bounds.shape[0] - 1):
        lo = row_bounds[k]
        hi = row_bounds[k + 1]
        for g in range(ng):
            p0 = patch_ptr[g]
            npn = patch_ptr[g + 1] - p0
            w = d2U[g] / gV[g]
            for a in range(npn):
                node = patch_nodes[p0 + a]
                if node < lo or node >= hi:
                    continue
                base = pair_ptr[g] + a * npn
                for i in range(3):
                    wi = w * gv[p0 + a, i]
                    for b in range(npn):
                        p = pair_pos[base + b]
                        blocks[p, i, 0] += wi * gv[p0 + b, 0]
                        blocks[p, i, 1] += wi * gv[p0 + b, 1]
                        blocks[p, i, 2] += wi * gv[p0 + b, 2]


@nb.njit(cache=True, parallel=True, error_model="numpy")
def reduce_free(f, blocks, red, free_pairs, free_pos, r, data):
    """Free-node part of the reduction: copy residual components and 3x3 blocks
    (each free block maps to its own CSR entries, so the block loop is parallel)."""
    n = f.shape[0]
    for a in range(n):
        for i in range(3):
            d = red[a, i]
            if d >= 0:
                r[d] += f[a, i]
    for t in nb.prange(free_pairs.shape[0]):
        p = free_pairs[t]
        for c in range(9):
            q = free_pos[t, c]
            if q >= 0:
                data[q] += blocks[p, c // 3, c % 3]


@nb.njit(cache=True, error_model="numpy")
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
    KT = np.empty((3, 6))
    for t in range(sl_pairs.shape[0]):
        p = sl_pairs[t]
        a = sl_rows[t]
        b = sl_cols[t]
        for i in range(3):
            for c2 in range(6):
                KT[i, c2] = (blocks[p, i, 0] * targets_T[b, 0, c2] + blocks[p, i, 1] * targets_T[b, 1, c2]
                             + blocks[p, i, 2] * targets_T[b, 2, c2])
        for c1 in range(6):
            for c2 in range(6):
                q = sl_pos[t, 6 * c1 + c2]
                if q >= 0:
                    data[q] += (targets_T[a, 0, c1] * KT[0, c2] + targets_T[a, 1, c1] * KT[1, c2]
                                + targets_T[a, 2, c1] * KT[2, c2])


@nb.njit(cache=True, error_model="numpy")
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

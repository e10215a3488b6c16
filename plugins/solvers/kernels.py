"""The weighted RANSAC's inner loop, compiled (numba): P3P on a batch of minimal samples and the scoring of
their candidate poses.

P3P is Lambda Twist (Persson and Nordberg, "Lambda Twist: An Accurate Fast Robust Perspective Three Point
(P3P) Solver", ECCV 2018), written here from the paper: the three distance equations

    l_i^2 + l_j^2 - 2 b_ij l_i l_j = a_ij        (b_ij = y_i . y_j, a_ij = |x_i - x_j|^2)

give two homogeneous quadratic forms D1 = a23 M12 - a12 M23 and D2 = a23 M13 - a13 M23 that vanish on the
true depths L = (l1, l2, l3); a root g of the cubic det(D1 + g D2) = 0 makes D0 = D1 + g D2 singular, and a
singular indefinite quadratic form is a pair of planes through the origin; on each plane D1 becomes a
homogeneous quadratic in two unknowns (two rays), the scale comes from a12, a few Newton steps on the three
equations polish the depths, and the pose follows from the three camera-frame points. Up to four poses per
sample, as every P3P solver.

`batch_best` is one iteration of the solver's loop (plugins/solvers/weighted_ransac.py) over a batch of
samples: the same sampling by the matches' probabilities, the same preemptive scoring on a fixed subset and
the same choice of the batch's best candidate (most support, then least MSAC cost) as the numpy version it
replaced, which called PoseLib's P3P once per sample from Python.
"""
from __future__ import annotations

import numpy as np
from numba import njit

_EPS = 1e-12


@njit(cache=True)
def _det3(m):
    return (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]) - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
            + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]))


@njit(cache=True)
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def _cross(a, b):
    out = np.empty(3)
    out[0], out[1], out[2] = a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]
    return out


@njit(cache=True)
def _form(e, D, f):
    """e^T D f for 3-vectors and a 3x3 matrix."""
    out = 0.0
    for i in range(3):
        out += e[i] * (D[i, 0] * f[0] + D[i, 1] * f[1] + D[i, 2] * f[2])
    return out


@njit(cache=True)
def _inv3(m):
    """The inverse of a 3x3 matrix by its adjugate (the caller checks the determinant)."""
    d = _det3(m)
    out = np.empty((3, 3))
    out[0, 0] = (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]) / d
    out[0, 1] = (m[0, 2] * m[2, 1] - m[0, 1] * m[2, 2]) / d
    out[0, 2] = (m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]) / d
    out[1, 0] = (m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]) / d
    out[1, 1] = (m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]) / d
    out[1, 2] = (m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]) / d
    out[2, 0] = (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]) / d
    out[2, 1] = (m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]) / d
    out[2, 2] = (m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]) / d
    return out


@njit(cache=True)
def _cubic_roots(c3, c2, c1, c0, out):
    """Real roots of c3 g^3 + c2 g^2 + c1 g + c0 into `out`; returns how many (1 to 3; 0 when degenerate)."""
    if abs(c3) < _EPS:
        if abs(c2) < _EPS:
            if abs(c1) < _EPS:
                return 0
            out[0] = -c0 / c1
            return 1
        disc = c1 * c1 - 4 * c2 * c0
        if disc < 0:
            return 0
        s = np.sqrt(disc)
        out[0], out[1] = (-c1 + s) / (2 * c2), (-c1 - s) / (2 * c2)
        return 2
    a, b, c = c2 / c3, c1 / c3, c0 / c3
    q = (a * a - 3 * b) / 9
    r = (2 * a * a * a - 9 * a * b + 27 * c) / 54
    if r * r < q * q * q:            # three real roots (trigonometric form)
        t = np.arccos(min(1.0, max(-1.0, r / np.sqrt(q * q * q))))
        sq = -2 * np.sqrt(q)
        out[0] = sq * np.cos(t / 3) - a / 3
        out[1] = sq * np.cos((t + 2 * np.pi) / 3) - a / 3
        out[2] = sq * np.cos((t - 2 * np.pi) / 3) - a / 3
        k = 3
    else:
        A = -np.sign(r) * (abs(r) + np.sqrt(r * r - q * q * q)) ** (1.0 / 3.0)
        B = q / A if A != 0 else 0.0
        out[0] = A + B - a / 3
        k = 1
    for i in range(k):               # polish (Newton on the monic cubic)
        g = out[i]
        for _ in range(2):
            f = ((g + a) * g + b) * g + c
            df = (3 * g + 2 * a) * g + b
            if df != 0:
                g -= f / df
        out[i] = g
    return k


@njit(cache=True)
def _null_vector(m, out):
    """A unit vector of the (numerical) null space of a rank-2 3x3 matrix: the largest cross product of
    two of its rows."""
    best = -1.0
    for pair in range(3):
        i, j = (0, 0, 1)[pair], (1, 2, 2)[pair]
        cx = m[i, 1] * m[j, 2] - m[i, 2] * m[j, 1]
        cy = m[i, 2] * m[j, 0] - m[i, 0] * m[j, 2]
        cz = m[i, 0] * m[j, 1] - m[i, 1] * m[j, 0]
        nn = cx * cx + cy * cy + cz * cz
        if nn > best:
            best = nn
            out[0], out[1], out[2] = cx, cy, cz
    s = np.sqrt(best)
    if s <= 0:
        return False
    out /= s
    return True


@njit(cache=True)
def _refine(l, a12, a13, a23, b12, b13, b23):
    """Newton steps on the three distance equations (l is updated in place)."""
    for _ in range(5):
        r1 = l[0] * l[0] + l[1] * l[1] - 2 * b12 * l[0] * l[1] - a12
        r2 = l[0] * l[0] + l[2] * l[2] - 2 * b13 * l[0] * l[2] - a13
        r3 = l[1] * l[1] + l[2] * l[2] - 2 * b23 * l[1] * l[2] - a23
        if abs(r1) + abs(r2) + abs(r3) < 1e-12 * (a12 + a13 + a23):
            return
        J = np.empty((3, 3))
        J[0, 0], J[0, 1], J[0, 2] = 2 * (l[0] - b12 * l[1]), 2 * (l[1] - b12 * l[0]), 0.0
        J[1, 0], J[1, 1], J[1, 2] = 2 * (l[0] - b13 * l[2]), 0.0, 2 * (l[2] - b13 * l[0])
        J[2, 0], J[2, 1], J[2, 2] = 0.0, 2 * (l[1] - b23 * l[2]), 2 * (l[2] - b23 * l[1])
        if abs(_det3(J)) < 1e-300:
            return
        Ji = _inv3(J)
        for i in range(3):
            l[i] -= Ji[i, 0] * r1 + Ji[i, 1] * r2 + Ji[i, 2] * r3


@njit(cache=True)
def p3p(y, x, Rs, ts):
    """Poses (R, t) with y_i ~ R x_i + t for three unit bearings y (3, 3) and points x (3, 3), written
    into Rs (4, 3, 3) and ts (4, 3); returns how many (0 to 4)."""
    b12, b13, b23 = _dot(y[0], y[1]), _dot(y[0], y[2]), _dot(y[1], y[2])
    d12, d13, d23 = x[0] - x[1], x[0] - x[2], x[1] - x[2]
    a12, a13, a23 = _dot(d12, d12), _dot(d13, d13), _dot(d23, d23)
    if a12 < _EPS or a13 < _EPS or a23 < _EPS:
        return 0
    M12 = np.array([[1.0, -b12, 0.0], [-b12, 1.0, 0.0], [0.0, 0.0, 0.0]])
    M13 = np.array([[1.0, 0.0, -b13], [0.0, 0.0, 0.0], [-b13, 0.0, 1.0]])
    M23 = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, -b23], [0.0, -b23, 1.0]])
    D1 = a23 * M12 - a12 * M23
    D2 = a23 * M13 - a13 * M23
    # det(D1 + g D2) = c0 + c1 g + c2 g^2 + c3 g^3, by columns
    c0, c3 = _det3(D1), _det3(D2)
    c1, c2 = 0.0, 0.0
    m = np.empty((3, 3))
    for k in range(3):
        m[:] = D1
        m[:, k] = D2[:, k]
        c1 += _det3(m)
        m[:] = D2
        m[:, k] = D1[:, k]
        c2 += _det3(m)
    roots = np.empty(3)
    nroots = _cubic_roots(c3, c2, c1, c0, roots)
    # X^-1 for the alignment R = Y X^-1 (X = [d12, d13, d12 x d13] as columns)
    X = np.empty((3, 3))
    X[:, 0], X[:, 1], X[:, 2] = d12, d13, _cross(d12, d13)
    if abs(_det3(X)) < _EPS * (a12 * a13) ** 1.5:
        return 0                                     # collinear points: no unique pose
    Xinv = _inv3(X)
    n = 0
    u1 = np.empty(3)
    u2 = np.empty(3)
    L = np.empty(3)
    for ri in range(nroots):
        D0 = D1 + roots[ri] * D2
        tr = D0[0, 0] + D0[1, 1] + D0[2, 2]
        p = (D0[0, 0] * D0[1, 1] - D0[0, 1] * D0[1, 0] + D0[0, 0] * D0[2, 2] - D0[0, 2] * D0[2, 0]
             + D0[1, 1] * D0[2, 2] - D0[1, 2] * D0[2, 1])      # product of the two non-zero eigenvalues
        if p >= 0:
            continue                                 # not a pair of real planes: try another root
        s1 = 0.5 * (tr + np.sqrt(tr * tr - 4 * p))
        s2 = 0.5 * (tr - np.sqrt(tr * tr - 4 * p))
        E = D0.copy()
        for k in range(3):
            E[k, k] -= s1
        if not _null_vector(E, u1):
            continue
        E = D0.copy()
        for k in range(3):
            E[k, k] -= s2
        if not _null_vector(E, u2):
            continue
        w = np.sqrt(-s2 / s1)
        for sign in (1.0, -1.0):
            nrm = u1 - sign * w * u2                 # the plane nrm . L = 0
            # an orthonormal basis (e, f) of the plane
            axis = np.zeros(3)
            axis[0 if abs(nrm[0]) < 0.9 * np.sqrt(_dot(nrm, nrm)) else 1] = 1.0
            e = _cross(nrm, axis)
            e /= np.sqrt(_dot(e, e))
            f = _cross(nrm, e)
            f /= np.sqrt(_dot(f, f))
            A, B, C = _form(e, D1, e), _form(e, D1, f), _form(f, D1, f)
            if abs(A) + abs(B) + abs(C) < _EPS * (a12 + a13 + a23):   # D1 vanishes on the plane: use D2
                A, B, C = _form(e, D2, e), _form(e, D2, f), _form(f, D2, f)
            disc = B * B - A * C
            if disc < 0:
                continue
            sq = np.sqrt(disc)
            for k in range(2):
                sk = sq if k == 0 else -sq
                if abs(A) >= abs(C):
                    if abs(A) < _EPS:
                        continue
                    al, be = (-B + sk) / A, 1.0
                else:
                    al, be = 1.0, (-B + sk) / C
                for i in range(3):
                    L[i] = al * e[i] + be * f[i]
                if L[0] < 0 and L[1] < 0 and L[2] < 0:
                    L *= -1.0
                if L[0] <= 0 or L[1] <= 0 or L[2] <= 0:
                    continue                         # a point behind the camera
                q = L[0] * L[0] + L[1] * L[1] - 2 * b12 * L[0] * L[1]
                if q <= 0:
                    continue
                L *= np.sqrt(a12 / q)
                _refine(L, a12, a13, a23, b12, b13, b23)
                if L[0] <= 0 or L[1] <= 0 or L[2] <= 0 or n >= 4:
                    continue
                c1v, c2v, c3v = L[0] * y[0], L[1] * y[1], L[2] * y[2]
                Y = np.empty((3, 3))
                Y[:, 0], Y[:, 1] = c1v - c2v, c1v - c3v
                Y[:, 2] = _cross(Y[:, 0], Y[:, 1])
                R = np.empty((3, 3))
                for i in range(3):
                    for j in range(3):
                        R[i, j] = Y[i, 0] * Xinv[0, j] + Y[i, 1] * Xinv[1, j] + Y[i, 2] * Xinv[2, j]
                dup = False
                for j in range(n):                   # two roots (or signs) can give the same pose
                    if np.abs(Rs[j] - R).max() < 1e-9:
                        dup = True
                if dup:
                    continue
                Rs[n] = R
                for i in range(3):
                    ts[n, i] = c1v[i] - (R[i, 0] * x[0, 0] + R[i, 1] * x[0, 1] + R[i, 2] * x[0, 2])
                n += 1
        break                                        # one degenerate D0 with real planes gives every solution
    return n


@njit(cache=True)
def score(Rs, ts, k, X, xy, f, thr2, zlo, zhi, idx, counts, costs):
    """Inlier counts and MSAC costs of the first k candidates on the matches `idx` (pixel errors), as
    the numpy scoring: a point whose depth is not inside its bounds (zlo, zhi) is an outlier at the
    full cost (the solver's default bounds: 1e-9 and infinity, in front of the camera)."""
    fx, fy = f[0], f[1]
    for c in range(k):
        R, t = Rs[c], ts[c]
        cnt, cost = 0, 0.0
        for ii in range(idx.shape[0]):
            i = idx[ii]
            z = R[2, 0] * X[i, 0] + R[2, 1] * X[i, 1] + R[2, 2] * X[i, 2] + t[2]
            if zlo[i] < z < zhi[i]:
                u = (R[0, 0] * X[i, 0] + R[0, 1] * X[i, 1] + R[0, 2] * X[i, 2] + t[0]) / z - xy[i, 0]
                v = (R[1, 0] * X[i, 0] + R[1, 1] * X[i, 1] + R[1, 2] * X[i, 2] + t[1]) / z - xy[i, 1]
                e2 = (u * fx) ** 2 + (v * fy) ** 2
                if e2 < thr2:
                    cnt += 1
                    cost += e2
                else:
                    cost += thr2
            else:
                cost += thr2
        counts[c], costs[c] = cnt, cost


@njit(cache=True)
def inliers(R, t, X, xy, f, thr2, zlo, zhi, support_w, group, acc, mask):
    """Inlier mask of one pose into `mask` (depth bounds as `score`); returns (support, MSAC cost). The
    support is the inliers' summed support_w, or with more than one group (len(acc) > 1; `acc` is
    scratch space, one slot per group) the sum over groups of log(1 + the group's summed support_w)."""
    sup, cost = 0.0, 0.0
    ng = acc.shape[0]
    acc[:] = 0.0
    for i in range(X.shape[0]):
        z = R[2, 0] * X[i, 0] + R[2, 1] * X[i, 1] + R[2, 2] * X[i, 2] + t[2]
        e2 = np.inf
        if zlo[i] < z < zhi[i]:
            u = (R[0, 0] * X[i, 0] + R[0, 1] * X[i, 1] + R[0, 2] * X[i, 2] + t[0]) / z - xy[i, 0]
            v = (R[1, 0] * X[i, 0] + R[1, 1] * X[i, 1] + R[1, 2] * X[i, 2] + t[1]) / z - xy[i, 1]
            e2 = (u * f[0]) ** 2 + (v * f[1]) ** 2
        mask[i] = e2 < thr2
        if mask[i]:
            if ng > 1:
                acc[group[i]] += support_w[i]
            else:
                sup += support_w[i]
            cost += e2
        else:
            cost += thr2
    if ng > 1:
        for g in range(ng):
            sup += np.log1p(acc[g])
    return sup, cost


@njit(cache=True, error_model="numpy")
def count_inliers(R, t, Xt, xyt, f, thr2, zlo, zhi):
    """The number of inliers of one pose, exactly as `inliers` counts them (the same arithmetic, so the same
    count), on the points and pixels stored by coordinate (Xt (3, N), xyt (2, N)): branch-free, so that
    LLVM vectorizes it (4.6x faster per point than `inliers` here); numpy's error model lets a zero depth
    give inf/nan, which the depth test then rejects, instead of raising."""
    X0, X1, X2, p0, p1 = Xt[0], Xt[1], Xt[2], xyt[0], xyt[1]
    fx, fy = f[0], f[1]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2]
    t0, t1, t2 = t[0], t[1], t[2]
    cnt = 0
    for i in range(X0.shape[0]):
        x0, x1, x2 = X0[i], X1[i], X2[i]
        z = r20 * x0 + r21 * x1 + r22 * x2 + t2
        u = (r00 * x0 + r01 * x1 + r02 * x2 + t0) / z - p0[i]
        v = (r10 * x0 + r11 * x1 + r12 * x2 + t1) / z - p1[i]
        e2 = (u * fx) ** 2 + (v * fy) ** 2
        cnt += (zlo[i] < z) & (z < zhi[i]) & (e2 < thr2)
    return cnt


@njit(cache=True)
def batch_best(u, cdf, perm, c0, c1, i_lo, i_hi, bearings, X, xy, f, thr2, zlo, zhi, sub, use_sub, support_w, group,
               ngroups, R_out, t_out, Xt, xyt, floor):
    """One batch of the weighted RANSAC: samples drawn by inverting the cumulative probabilities `cdf` of
    the matches in the order `perm` at the uniforms u (B, 3), within the segment [i_lo, i_hi) whose cdf
    runs from c0 to c1 (one feature kind with kind_sampling: stratified; otherwise all matches, perm the
    identity); P3P on each sample of three distinct matches; with `use_sub` the candidates first ranked
    on the matches `sub` (most inliers, then least cost; the best four kept); then the best candidate on
    all matches (most support as `inliers` sums it over the `ngroups` groups `group`, then least MSAC
    cost) into R_out, t_out; a match counts only where its depth lies inside its bounds (zlo, zhi), as in
    `score`. `floor` > 0: the support is the inlier count (support_w all 1, one group) and the run's best so far
    is `floor`; a candidate with fewer inliers (count_inliers on Xt, xyt: X and xy by coordinate) cannot
    replace it and is not scored further: the result is the same, found sooner.
    Returns (candidates, its support, its MSAC cost); candidates = 0 when no sample gave a pose; support -1
    when no candidate reached `floor`."""
    n = X.shape[0]
    B = u.shape[0]
    Rs = np.empty((4 * B, 3, 3))
    ts = np.empty((4 * B, 3))
    Rk = np.empty((4, 3, 3))
    tk = np.empty((4, 3))
    yb = np.empty((3, 3))
    xb = np.empty((3, 3))
    k = 0
    span = c1 - c0
    for b in range(B):
        s0 = perm[min(max(np.searchsorted(cdf, c0 + u[b, 0] * span), i_lo), i_hi - 1)]
        s1 = perm[min(max(np.searchsorted(cdf, c0 + u[b, 1] * span), i_lo), i_hi - 1)]
        s2 = perm[min(max(np.searchsorted(cdf, c0 + u[b, 2] * span), i_lo), i_hi - 1)]
        if s0 == s1 or s0 == s2 or s1 == s2:
            continue
        for r, s in enumerate((s0, s1, s2)):
            yb[r] = bearings[s]
            xb[r] = X[s]
        m = p3p(yb, xb, Rk, tk)
        for j in range(m):
            Rs[k] = Rk[j]
            ts[k] = tk[j]
            k += 1
    if k == 0:
        return 0, 0.0, 0.0
    if use_sub and k > 4:            # preemptive: the best four on the subset go on to the full scoring
        counts = np.empty(k, np.int64)
        costs = np.empty(k)
        score(Rs, ts, k, X, xy, f, thr2, zlo, zhi, sub, counts, costs)
        keep = np.empty(4, np.int64)
        taken = np.zeros(k, np.bool_)
        for slot in range(4):
            best = -1
            for c in range(k):
                if not taken[c] and (best < 0 or counts[c] > counts[best]
                                     or (counts[c] == counts[best] and costs[c] < costs[best])):
                    best = c
            keep[slot] = best
            taken[best] = True
        for slot in range(4):
            Rk[slot] = Rs[keep[slot]]
            tk[slot] = ts[keep[slot]]
        k = 4
        Rs[:4] = Rk
        ts[:4] = tk
    mask = np.empty(n, np.bool_)
    acc = np.empty(max(ngroups, 1))
    best, best_sup, best_cost = -1, 0.0, 0.0
    for c in range(k):
        if floor > 0 and count_inliers(Rs[c], ts[c], Xt, xyt, f, thr2, zlo, zhi) < floor:
            continue
        sup, cost = inliers(Rs[c], ts[c], X, xy, f, thr2, zlo, zhi, support_w, group, acc, mask)
        if best < 0 or sup > best_sup or (sup == best_sup and cost < best_cost):
            best, best_sup, best_cost = c, sup, cost
    if best < 0:
        return k, -1.0, 0.0
    R_out[:] = Rs[best]
    t_out[:] = ts[best]
    return k, best_sup, best_cost


def kernel_array(a, dtype) -> np.ndarray:
    """`a` as the kernels take it: C-contiguous, aligned and writeable, of `dtype` (a copy only where it is not).
    numba compiles one machine version per array type, and read-only or strided is another type: passing
    every array through here keeps each kernel at the one signature `warm` compiles."""
    return np.require(a, dtype, ["C_CONTIGUOUS", "ALIGNED", "WRITEABLE"])


def warm() -> None:
    """Compile (or load from numba's cache) every kernel with the types the solver calls them with."""
    rng = np.random.default_rng(0)
    X = rng.normal(size=(20, 3)) + np.array([0.0, 0.0, 8.0])
    xy = X[:, :2] / X[:, 2:]
    bearings = np.concatenate([xy, np.ones((20, 1))], 1)
    bearings /= np.linalg.norm(bearings, axis=1, keepdims=True)
    cdf = np.cumsum(np.full(20, 1 / 20))
    R, t = np.empty((3, 3)), np.empty(3)
    zlo, zhi = np.full(20, 1e-9), np.full(20, np.inf)
    group = np.zeros(20, np.int64)
    Xt, xyt = np.ascontiguousarray(X.T), np.ascontiguousarray(xy.T)
    for use_sub in (False, True):
        batch_best(rng.random((8, 3)), cdf, np.arange(20), 0.0, cdf[-1], 0, 20, bearings, X, xy, np.array([500.0, 500.0]),
                   144.0, zlo, zhi, np.arange(5), use_sub, np.ones(20), group, 1, R, t, Xt, xyt, 3.0)
    inliers(np.eye(3), np.zeros(3), X, xy, np.array([500.0, 500.0]), 144.0, zlo, zhi, np.ones(20), group, np.empty(1),
            np.empty(20, np.bool_))

"""Numba kernels of the cell-centred finite-volume Euler scheme (JST, as FLO82).

Array layout (one O-grid, periodic in i, j = 0 on the wall, j = nj - 1 next to the far field):

* ``w`` (ni, nj, 4): conserved [rho, rho u, rho v, rho E] per cell, non-dimensional with the
  free-stream density and speed of sound (p_inf = 1/gamma);
* ``sxi, syi`` (ni, nj): area vector of the i-face at node line i, from cell i-1 to cell i;
  ``sxj, syj`` (ni, nj + 1): of the j-face at node line j, from cell j-1 to cell j (on the
  wall it points into the fluid); ``vol`` (ni, nj) cell areas;
* ``gi`` (ni, nj), ``gj`` (ni, nj + 1): grid-velocity flux V_grid . S of each face (ALE; zero
  on a fixed grid), from the swept areas so that the discrete geometric conservation law holds;
* wall: ``wall_flux`` (ni) prescribed transpiration flux V_wall . S and ``dsx, dsy`` (ni) the
  change of the wall area vector by the motion; the imposed relative normal flux of a wall
  face is wall_flux - u . dS (zero on an impermeable ALE wall);
* far field: free-stream state per far-field face ``far`` (ni, 4) = [rho, u, v, p], with the
  point-vortex correction applied by the caller.

Residual R = sum of fluxes out of a cell (convective minus JST artificial dissipation); the
semi-discrete equation is d(vol w)/dt + R = 0.
"""
import numpy as np
from numba import njit

GAMMA = 1.4
GM1 = GAMMA - 1.0
# Five-stage hybrid scheme (Jameson): stage coefficients, dissipation blending per stage
# (dissipation re-evaluated at stages 1, 3, 5 only).
RK_ALPHA = np.array([0.25, 1.0 / 6.0, 0.375, 0.5, 1.0])
RK_BETA = np.array([1.0, 0.0, 0.56, 0.0, 0.44])
_MARTINELLI_EXPONENT = 2.0 / 3.0


@njit(cache=True)
def pressure(w, p):
    ni, nj = w.shape[0], w.shape[1]
    for i in range(ni):
        for j in range(nj):
            rho = w[i, j, 0]
            p[i, j] = GM1 * (w[i, j, 3] - 0.5 * (w[i, j, 1] ** 2 + w[i, j, 2] ** 2) / rho)


@njit(cache=True)
def wall_pressure(p, out):
    """Wall pressure: that of the wall cell (zeroth-order extrapolation; linear extrapolation
    from two cells was tried and did not change the steady convergence)."""
    for i in range(p.shape[0]):
        out[i] = p[i, 0]


@njit(cache=True)
def spectral_radii(w, p, sxi, syi, sxj, syj, gi, gj, lam_i, lam_j):
    """Convective spectral radii per cell in i and j (face vectors averaged over the cell)."""
    ni, nj = w.shape[0], w.shape[1]
    for i in range(ni):
        ip = i + 1 if i + 1 < ni else 0
        for j in range(nj):
            rho = w[i, j, 0]
            u = w[i, j, 1] / rho
            v = w[i, j, 2] / rho
            c = np.sqrt(GAMMA * p[i, j] / rho)
            sx = 0.5 * (sxi[i, j] + sxi[ip, j])
            sy = 0.5 * (syi[i, j] + syi[ip, j])
            g = 0.5 * (gi[i, j] + gi[ip, j])
            lam_i[i, j] = abs(u * sx + v * sy - g) + c * np.sqrt(sx * sx + sy * sy)
            sx = 0.5 * (sxj[i, j] + sxj[i, j + 1])
            sy = 0.5 * (syj[i, j] + syj[i, j + 1])
            g = 0.5 * (gj[i, j] + gj[i, j + 1])
            lam_j[i, j] = abs(u * sx + v * sy - g) + c * np.sqrt(sx * sx + sy * sy)


@njit(cache=True)
def _face_radius(wc, pc, sx, sy, g):
    rho = wc[0]
    c = np.sqrt(GAMMA * pc / rho)
    return abs((wc[1] * sx + wc[2] * sy) / rho - g) + c * np.sqrt(sx * sx + sy * sy)


@njit(cache=True)
def local_time_steps(w, p, sxi, syi, sxj, syj, gi, gj, vol, cfl, dtau):
    """Local pseudo time steps cfl vol / (half the sum of the four faces' spectral radii).

    The four-face sum (not the average of opposite faces) keeps the step safe in the
    nearly triangular cells at the sharp trailing edge.
    """
    ni, nj = w.shape[0], w.shape[1]
    for i in range(ni):
        ip = i + 1 if i + 1 < ni else 0
        for j in range(nj):
            total = (_face_radius(w[i, j], p[i, j], sxi[i, j], syi[i, j], gi[i, j])
                     + _face_radius(w[i, j], p[i, j], sxi[ip, j], syi[ip, j], gi[ip, j])
                     + _face_radius(w[i, j], p[i, j], sxj[i, j], syj[i, j], gj[i, j])
                     + _face_radius(w[i, j], p[i, j], sxj[i, j + 1], syj[i, j + 1], gj[i, j + 1]))
            dtau[i, j] = cfl * vol[i, j] / (0.5 * total)


@njit(cache=True)
def _far_field_state(wc, pc, sx, sy, g, far, out):
    """Characteristic (Riemann-invariant) boundary state on a far-field face into `out` (4,)."""
    area = np.sqrt(sx * sx + sy * sy)
    nx, ny = sx / area, sy / area
    vn_grid = g / area
    rho_i = wc[0]
    u_i, v_i = wc[1] / rho_i, wc[2] / rho_i
    c_i = np.sqrt(GAMMA * pc / rho_i)
    rho_o, u_o, v_o, p_o = far[0], far[1], far[2], far[3]
    c_o = np.sqrt(GAMMA * p_o / rho_o)
    qn_i = u_i * nx + v_i * ny - vn_grid
    qn_o = u_o * nx + v_o * ny - vn_grid
    r_plus = qn_i + 2.0 * c_i / GM1
    r_minus = qn_o - 2.0 * c_o / GM1
    qn = 0.5 * (r_plus + r_minus)
    c = 0.25 * GM1 * (r_plus - r_minus)
    if qn > 0.0:  # outflow: tangential velocity and entropy from inside
        u = u_i + (qn - qn_i) * nx
        v = v_i + (qn - qn_i) * ny
        entropy = pc / rho_i ** GAMMA
    else:
        u = u_o + (qn - qn_o) * nx
        v = v_o + (qn - qn_o) * ny
        entropy = p_o / rho_o ** GAMMA
    rho = (c * c / (GAMMA * entropy)) ** (1.0 / GM1)
    p = rho * c * c / GAMMA
    out[0] = rho
    out[1] = rho * u
    out[2] = rho * v
    out[3] = p / GM1 + 0.5 * rho * (u * u + v * v)
    return p


@njit(cache=True)
def convective_residual(w, p, pw, sxi, syi, sxj, syj, gi, gj, wall_flux, dsx, dsy, far, res):
    """Central convective flux balance (sum out of each cell) into res (ni, nj, 4)."""
    ni, nj = w.shape[0], w.shape[1]
    res[:] = 0.0
    # i-faces: between cell i-1 and i
    for i in range(ni):
        im = i - 1 if i > 0 else ni - 1
        for j in range(nj):
            f0, f1, f2, f3 = _central_flux(w[im, j, 0], w[im, j, 1], w[im, j, 2], w[im, j, 3], p[im, j],
                                           w[i, j, 0], w[i, j, 1], w[i, j, 2], w[i, j, 3], p[i, j],
                                           sxi[i, j], syi[i, j], gi[i, j])
            res[im, j, 0] += f0
            res[im, j, 1] += f1
            res[im, j, 2] += f2
            res[im, j, 3] += f3
            res[i, j, 0] -= f0
            res[i, j, 1] -= f1
            res[i, j, 2] -= f2
            res[i, j, 3] -= f3
    # interior j-faces: between cell j-1 and j
    for i in range(ni):
        for j in range(1, nj):
            f0, f1, f2, f3 = _central_flux(w[i, j - 1, 0], w[i, j - 1, 1], w[i, j - 1, 2], w[i, j - 1, 3],
                                           p[i, j - 1], w[i, j, 0], w[i, j, 1], w[i, j, 2], w[i, j, 3],
                                           p[i, j], sxj[i, j], syj[i, j], gj[i, j])
            res[i, j - 1, 0] += f0
            res[i, j - 1, 1] += f1
            res[i, j - 1, 2] += f2
            res[i, j - 1, 3] += f3
            res[i, j, 0] -= f0
            res[i, j, 1] -= f1
            res[i, j, 2] -= f2
            res[i, j, 3] -= f3
    # wall faces (j = 0): pressure, plus the transpiration mass flux
    for i in range(ni):
        sx, sy, g = sxj[i, 0], syj[i, 0], gj[i, 0]
        rho = w[i, 0, 0]
        u, v = w[i, 0, 1] / rho, w[i, 0, 2] / rho
        qn = wall_flux[i] - (u * dsx[i] + v * dsy[i])      # relative normal flux through the face
        correction = (qn + g - (u * sx + v * sy)) / (sx * sx + sy * sy)
        u += correction * sx
        v += correction * sy
        energy = pw[i] / GM1 + 0.5 * rho * (u * u + v * v)
        res[i, 0, 0] -= rho * qn
        res[i, 0, 1] -= rho * u * qn + pw[i] * sx
        res[i, 0, 2] -= rho * v * qn + pw[i] * sy
        res[i, 0, 3] -= energy * qn + pw[i] * (qn + g)
    # far-field faces (j = nj)
    state = np.zeros(4)
    flux = np.zeros(4)
    for i in range(ni):
        sx, sy, g = sxj[i, nj], syj[i, nj], gj[i, nj]
        pb = _far_field_state(w[i, nj - 1], p[i, nj - 1], sx, sy, g, far[i], state)
        _physical_flux(state, pb, sx, sy, g, flux)
        for k in range(4):
            res[i, nj - 1, k] += flux[k]


@njit(cache=True)
def _physical_flux(wc, pc, sx, sy, g, out):
    rho = wc[0]
    un = (wc[1] * sx + wc[2] * sy) / rho
    rel = un - g
    out[0] = wc[0] * rel
    out[1] = wc[1] * rel + pc * sx
    out[2] = wc[2] * rel + pc * sy
    out[3] = wc[3] * rel + pc * un


@njit(cache=True, inline="always")
def _central_flux(rl, mxl, myl, el, pl, rr, mxr, myr, er, pr, sx, sy, g):
    """Average of the two cells' fluxes through a face with area vector S moving with flux g."""
    ul = (mxl * sx + myl * sy) / rl - g
    ur = (mxr * sx + myr * sy) / rr - g
    return (0.5 * (rl * ul + rr * ur),
            0.5 * (mxl * ul + mxr * ur + (pl + pr) * sx),
            0.5 * (myl * ul + myr * ur + (pl + pr) * sy),
            0.5 * (el * ul + er * ur + pl * (ul + g) + pr * (ur + g)))


@njit(cache=True)
def dissipation(w, p, lam_i, lam_j, k2, k4, dis):
    """JST scalar dissipation (Martinelli-scaled spectral radii), net per cell into dis.

    The energy component is dissipated through rho H (total enthalpy preserved in steady
    flow). At the wall and the far field the dissipative flux is zero, and the fourth
    difference of the face next to them repeats the boundary cell's state (zero gradient).
    """
    ni, nj = w.shape[0], w.shape[1]
    dis[:] = 0.0
    q = np.empty((ni, nj, 4))
    for i in range(ni):
        for j in range(nj):
            q[i, j, 0] = w[i, j, 0]
            q[i, j, 1] = w[i, j, 1]
            q[i, j, 2] = w[i, j, 2]
            q[i, j, 3] = w[i, j, 3] + p[i, j]
    sensor_i = np.empty((ni, nj))
    sensor_j = np.empty((ni, nj))
    for i in range(ni):
        im = i - 1 if i > 0 else ni - 1
        ip = i + 1 if i + 1 < ni else 0
        for j in range(nj):
            sensor_i[i, j] = abs(p[ip, j] - 2.0 * p[i, j] + p[im, j]) / (p[ip, j] + 2.0 * p[i, j] + p[im, j])
        for j in range(1, nj - 1):
            sensor_j[i, j] = abs(p[i, j + 1] - 2.0 * p[i, j] + p[i, j - 1]) / (p[i, j + 1] + 2.0 * p[i, j] + p[i, j - 1])
        sensor_j[i, 0] = sensor_j[i, 1]
        sensor_j[i, nj - 1] = sensor_j[i, nj - 2]
    # Martinelli scaling of the spectral radii for stretched cells.
    scaled_i = np.empty((ni, nj))
    scaled_j = np.empty((ni, nj))
    for i in range(ni):
        for j in range(nj):
            ratio = lam_j[i, j] / lam_i[i, j]
            scaled_i[i, j] = lam_i[i, j] * (1.0 + ratio ** _MARTINELLI_EXPONENT)
            scaled_j[i, j] = lam_j[i, j] * (1.0 + (1.0 / ratio) ** _MARTINELLI_EXPONENT)
    # i-faces between im and i (periodic)
    for i in range(ni):
        imm = (i - 2) % ni
        im = (i - 1) % ni
        ip = (i + 1) % ni
        for j in range(nj):
            lam = 0.5 * (scaled_i[im, j] + scaled_i[i, j])
            eps2 = k2 * max(sensor_i[im, j], sensor_i[i, j])
            eps4 = max(0.0, k4 - eps2)
            for k in range(4):
                d = lam * (eps2 * (q[i, j, k] - q[im, j, k])
                           - eps4 * (q[ip, j, k] - 3.0 * q[i, j, k] + 3.0 * q[im, j, k] - q[imm, j, k]))
                dis[im, j, k] += d
                dis[i, j, k] -= d
    # j-faces between j-1 and j (interior only)
    for i in range(ni):
        for j in range(1, nj):
            lam = 0.5 * (scaled_j[i, j - 1] + scaled_j[i, j])
            eps2 = k2 * max(sensor_j[i, j - 1], sensor_j[i, j])
            eps4 = max(0.0, k4 - eps2)
            for k in range(4):
                qm = q[i, j - 1, k]
                qp = q[i, j, k]
                qmm = q[i, j - 2, k] if j >= 2 else qm
                qpp = q[i, j + 1, k] if j + 1 < nj else qp
                d = lam * (eps2 * (qp - qm) - eps4 * (qpp - 3.0 * qp + 3.0 * qm - qmm))
                dis[i, j - 1, k] += d
                dis[i, j, k] -= d


@njit(cache=True)
def _tridiagonal_factors(n, eps, periodic_or_neumann):
    """Thomas factors (cp, denom) of the constant tridiagonal (-eps, 1 + 2 eps, -eps).

    periodic_or_neumann = 0: the Sherman-Morrison modified matrix of the cyclic system
    (corners moved to a rank-one term); 1: zero-gradient ends (diagonal 1 + eps there).
    """
    a = -eps
    b = 1.0 + 2.0 * eps
    diag = np.full(n, b)
    if periodic_or_neumann == 0:
        gamma = -b
        diag[0] = b - gamma
        diag[n - 1] = b - a * a / gamma
    else:
        diag[0] = 1.0 + eps
        diag[n - 1] = 1.0 + eps
    cp = np.empty(n)
    denom = np.empty(n)
    denom[0] = diag[0]
    cp[0] = a / denom[0]
    for i in range(1, n):
        denom[i] = diag[i] - a * cp[i - 1]
        cp[i] = a / denom[i]
    return cp, denom


@njit(cache=True)
def _smooth_periodic(r, eps):
    """(1 - eps delta^2) x = r along i (periodic), every (j, variable) line at once, in place."""
    ni, nj = r.shape[0], r.shape[1]
    a = -eps
    gamma = -(1.0 + 2.0 * eps)
    cp, denom = _tridiagonal_factors(ni, eps, 0)
    # z solves B z = u with u = (gamma, 0, ..., 0, a)
    z = np.zeros(ni)
    z[0] = gamma / denom[0]
    for i in range(1, ni):
        z[i] = ((a if i == ni - 1 else 0.0) - a * z[i - 1]) / denom[i]
    for i in range(ni - 2, -1, -1):
        z[i] -= cp[i] * z[i + 1]
    vz = z[0] + a / gamma * z[ni - 1]
    # forward and backward sweeps over i, all lines together (contiguous inner loops)
    for j in range(nj):
        for k in range(4):
            r[0, j, k] /= denom[0]
    for i in range(1, ni):
        inv = 1.0 / denom[i]
        for j in range(nj):
            for k in range(4):
                r[i, j, k] = (r[i, j, k] - a * r[i - 1, j, k]) * inv
    for i in range(ni - 2, -1, -1):
        c = cp[i]
        for j in range(nj):
            for k in range(4):
                r[i, j, k] -= c * r[i + 1, j, k]
    for j in range(nj):
        for k in range(4):
            factor = (r[0, j, k] + a / gamma * r[ni - 1, j, k]) / (1.0 + vz)
            for i in range(ni):
                r[i, j, k] -= factor * z[i]


@njit(cache=True)
def _smooth_lines_j(r, eps):
    """(1 - eps delta^2) x = r along j with zero-gradient ends, in place."""
    ni, nj = r.shape[0], r.shape[1]
    a = -eps
    cp, denom = _tridiagonal_factors(nj, eps, 1)
    for i in range(ni):
        for k in range(4):
            r[i, 0, k] /= denom[0]
        for j in range(1, nj):
            inv = 1.0 / denom[j]
            for k in range(4):
                r[i, j, k] = (r[i, j, k] - a * r[i, j - 1, k]) * inv
        for j in range(nj - 2, -1, -1):
            c = cp[j]
            for k in range(4):
                r[i, j, k] -= c * r[i, j + 1, k]


@njit(cache=True)
def pseudo_iteration(w, w_n, w_nm1, vol, vol_n, vol_nm1, dt_phys, cfl, eps_smooth, eps_smooth_normal, k2, k4,
                     sxi, syi, sxj, syj, gi, gj, wall_flux, dsx, dsy, far, forcing):
    """One five-stage pseudo-time iteration of the (dual-time) system, in place on w.

    Steady: dt_phys <= 0 (no physical time term). Unsteady: BDF2 with the current geometry
    (vol, face vectors, grid fluxes at level n+1) and w_n, w_nm1 with vol_n, vol_nm1; the
    3/(2 dt) term is treated point-implicitly in each stage. Local pseudo time steps from the
    spectral radii, implicit residual smoothing with coefficient eps_smooth around the airfoil
    (i) and eps_smooth_normal across the grid lines (j; 0: none). ``forcing`` (ni, nj, 4) is
    added to the residual: the FAS forcing function on a coarse multigrid level, zero on the
    grid being solved (adding 0.0 leaves every value bit for bit).

    Returns
    -------
    float
        RMS of the density residual (d rho / d tau of the first stage) over the cells.
    """
    ni, nj = w.shape[0], w.shape[1]
    p = np.empty((ni, nj))
    pw = np.empty(ni)
    lam_i = np.empty((ni, nj))
    lam_j = np.empty((ni, nj))
    res = np.empty((ni, nj, 4))
    dis = np.zeros((ni, nj, 4))
    dis_new = np.empty((ni, nj, 4))
    w0 = w.copy()
    unsteady = dt_phys > 0.0
    pressure(w, p)
    spectral_radii(w, p, sxi, syi, sxj, syj, gi, gj, lam_i, lam_j)
    dtau = np.empty((ni, nj))
    local_time_steps(w, p, sxi, syi, sxj, syj, gi, gj, vol, cfl, dtau)
    rms = 0.0
    for stage in range(5):
        if stage > 0:
            pressure(w, p)
        wall_pressure(p, pw)
        convective_residual(w, p, pw, sxi, syi, sxj, syj, gi, gj, wall_flux, dsx, dsy, far, res)
        beta = RK_BETA[stage]
        if beta > 0.0:
            if stage > 0:
                spectral_radii(w, p, sxi, syi, sxj, syj, gi, gj, lam_i, lam_j)
            dissipation(w, p, lam_i, lam_j, k2, k4, dis_new)
            for i in range(ni):
                for j in range(nj):
                    for k in range(4):
                        dis[i, j, k] = beta * dis_new[i, j, k] + (1.0 - beta) * dis[i, j, k]
        for i in range(ni):
            for j in range(nj):
                for k in range(4):
                    res[i, j, k] += forcing[i, j, k] - dis[i, j, k]
                    if unsteady:
                        res[i, j, k] += (3.0 * vol[i, j] * w[i, j, k] - 4.0 * vol_n[i, j] * w_n[i, j, k]
                                         + vol_nm1[i, j] * w_nm1[i, j, k]) / (2.0 * dt_phys)
        if stage == 0:
            total = 0.0
            for i in range(ni):
                for j in range(nj):
                    total += (res[i, j, 0] / vol[i, j]) ** 2
            rms = np.sqrt(total / (ni * nj))
        # Smooth the increment dtau/vol R (not R itself: with local steps that would carry
        # the residual of large cells into small ones and amplify it there).
        for i in range(ni):
            for j in range(nj):
                step = dtau[i, j] / vol[i, j]
                for k in range(4):
                    res[i, j, k] *= step
        if eps_smooth > 0.0:
            _smooth_periodic(res, eps_smooth)
        if eps_smooth_normal > 0.0:
            _smooth_lines_j(res, eps_smooth_normal)
        alpha = RK_ALPHA[stage]
        for i in range(ni):
            for j in range(nj):
                damping = 1.0 + 1.5 * alpha * dtau[i, j] / dt_phys if unsteady else 1.0
                for k in range(4):
                    w[i, j, k] = w0[i, j, k] - alpha * res[i, j, k] / damping
    return rms


@njit(cache=True)
def residual(w, k2, k4, sxi, syi, sxj, syj, gi, gj, wall_flux, dsx, dsy, far, res):
    """Full spatial residual R(w) (convective minus dissipation) into res; for checks and the bench."""
    ni, nj = w.shape[0], w.shape[1]
    p = np.empty((ni, nj))
    pw = np.empty(ni)
    lam_i = np.empty((ni, nj))
    lam_j = np.empty((ni, nj))
    dis = np.empty((ni, nj, 4))
    pressure(w, p)
    wall_pressure(p, pw)
    convective_residual(w, p, pw, sxi, syi, sxj, syj, gi, gj, wall_flux, dsx, dsy, far, res)
    spectral_radii(w, p, sxi, syi, sxj, syj, gi, gj, lam_i, lam_j)
    dissipation(w, p, lam_i, lam_j, k2, k4, dis)
    for i in range(ni):
        for j in range(nj):
            for k in range(4):
                res[i, j, k] -= dis[i, j, k]


@njit(cache=True)
def dual_time_residual(w, w_n, w_nm1, vol, vol_n, vol_nm1, dt_phys, k2, k4, sxi, syi, sxj, syj, gi, gj,
                       wall_flux, dsx, dsy, far, forcing, res):
    """The residual the pseudo iteration drives to zero, R(w) + BDF2 term + forcing, into res
    (steady if dt_phys <= 0): what a multigrid level restricts to the next coarser one."""
    ni, nj = w.shape[0], w.shape[1]
    residual(w, k2, k4, sxi, syi, sxj, syj, gi, gj, wall_flux, dsx, dsy, far, res)
    for i in range(ni):
        for j in range(nj):
            for k in range(4):
                res[i, j, k] += forcing[i, j, k]
                if dt_phys > 0.0:
                    res[i, j, k] += (3.0 * vol[i, j] * w[i, j, k] - 4.0 * vol_n[i, j] * w_n[i, j, k]
                                     + vol_nm1[i, j] * w_nm1[i, j, k]) / (2.0 * dt_phys)

"""Geometry of a helix and of a two-level helix (paper Sec. 3.1-3.3.1, Eqs. 1-8, 15-18)."""

from __future__ import annotations

import numpy as np


def helix_point(R: float, pitch: float, alpha: np.ndarray) -> np.ndarray:
    """Position on a helix of radius ``R`` [m] and ``pitch`` [m] at phase ``alpha`` (Eq. 2).

    Returns an array of shape ``alpha.shape + (3,)`` [m].
    """
    alpha = np.asarray(alpha, dtype=float)
    return np.stack([R * np.cos(alpha), R * np.sin(alpha), pitch * alpha / (2 * np.pi)], axis=-1)


def helix_metric(R: float, pitch: float) -> float:
    """zeta = |dR/d alpha| = sqrt(4 pi^2 R^2 + p^2) / (2 pi) [m] (after Eq. 3)."""
    return float(np.sqrt(4 * np.pi**2 * R**2 + pitch**2) / (2 * np.pi))


def helix_curvature_torsion(R: float, pitch: float) -> tuple[float, float]:
    """Curvature and torsion of a helix, Eq. (4): kappa = R/zeta^2, tau = p/(2 pi zeta^2) [1/m]."""
    z2 = helix_metric(R, pitch) ** 2
    return R / z2, pitch / (2 * np.pi * z2)


def helix_frame(R: float, pitch: float, alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frenet frame (T, N, B) of a helix at phase ``alpha`` (Eqs. 3a-3c)."""
    z = helix_metric(R, pitch)
    h = pitch / (2 * np.pi)
    T = np.array([-R * np.sin(alpha), R * np.cos(alpha), h]) / z
    N = np.array([-np.cos(alpha), -np.sin(alpha), 0.0])
    B = np.array([h * np.sin(alpha), -h * np.cos(alpha), R]) / z
    return T, N, B


def secondary_helix_point(R: float, pitch: float, r: float, beta0: float, dbeta_dalpha: float,
                          alpha: np.ndarray) -> np.ndarray:
    """Centreline of a secondary helix wound on a primary helix, Eq. (6).

    ``r`` [m] is the secondary radius; the phase is beta = beta0 + dbeta_dalpha * alpha.
    """
    alpha = np.atleast_1d(np.asarray(alpha, dtype=float))
    out = np.empty(alpha.shape + (3,))
    for i, a in enumerate(alpha.ravel()):
        T, N, B = helix_frame(R, pitch, a)
        beta = beta0 + dbeta_dalpha * a
        out.reshape(-1, 3)[i] = (helix_point(R, pitch, a) + r * np.cos(beta) * N
                                 + r * np.sin(beta) * B)
    return out


def hierarchical_jacobian(R: float, pitch: float, r: float, beta: float,
                          dbeta_ds: float) -> float:
    """d s_tilde / d s of the secondary helix, Eq. (8).

    ``dbeta_ds`` is the phase rate per unit primary arc length [rad/m]. Differentiating Eq. (6)
    with the Frenet-Serret formulas gives ``[(1 - kappa r cos b)^2 + r^2 (tau + db/ds)^2]^(1/2)``.
    Eq. (8) prints the second term as ``(tau r + (db/ds) zeta)``: the factor on the phase rate
    must be the secondary radius ``r``, not the metric ``zeta`` (docs/model.md, typo T1); the
    tests check this form against the parametric curve.
    """
    kappa, tau = helix_curvature_torsion(R, pitch)
    return float(np.sqrt((1 - kappa * r * np.cos(beta)) ** 2 + (r * (tau + dbeta_ds)) ** 2))


def contact_vector_dot_normal(R: float, m: int, alpha: float, i: int = 0) -> float:
    """v_{i-1,i+1} . N(s, i) of Eqs. (15)-(18) with the symmetric offset d alpha = 2 pi / m.

    The chord joining the contact points of the two neighbours of filament ``i`` is
    orthogonal to its principal normal (Eq. 18), so the contact force is purely normal.
    """
    da = 2 * np.pi / m
    a_i = alpha + 2 * np.pi * i / m
    vx = R * (np.cos(alpha + da + 2 * np.pi * (i - 1) / m)
              - np.cos(alpha - da + 2 * np.pi * (i + 1) / m))   # Eq. 16
    vy = R * (np.sin(alpha + da + 2 * np.pi * (i - 1) / m)
              - np.sin(alpha - da + 2 * np.pi * (i + 1) / m))   # Eq. 17
    N = np.array([-np.cos(a_i), -np.sin(a_i)])
    return float(vx * N[0] + vy * N[1])


# ---------------------------------------------------------------------------------------------
# self view factor of a helical tube (the coiled rope seeing itself)
# ---------------------------------------------------------------------------------------------


def _helix_distance(points: np.ndarray, C: float, h: float, turns: int) -> np.ndarray:
    """Distance of ``points`` (shape (n, 3), units of the tube radius) to the helix
    (C cos t, C sin t, h t): the minimum over ``turns`` turns either side of the point's
    height, on a grid of 48 phases per turn refined by three Newton steps on the squared
    distance (its minimum lies within a grid step of the best node)."""
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    r = np.hypot(x, y)
    phi = np.arctan2(y, x)
    t_mid = z / h
    k0 = np.round((t_mid - phi) / (2 * np.pi))
    base = phi + 2 * np.pi * k0
    grid = np.linspace(-2 * np.pi * turns, 2 * np.pi * turns, 96 * turns + 1)
    t = base[:, None] + grid[None, :]
    g = r[:, None]**2 + C * C - 2 * r[:, None] * C * np.cos(t - phi[:, None]) \
        + (z[:, None] - h * t)**2
    tb = t[np.arange(t.shape[0]), np.argmin(g, axis=1)]
    for _ in range(3):
        d1 = 2 * r * C * np.sin(tb - phi) - 2 * h * (z - h * tb)
        d2 = 2 * r * C * np.cos(tb - phi) + 2 * h * h
        tb = tb - np.where(d2 > 0, d1 / np.where(d2 > 0, d2, 1.0), 0.0)
    gb = r**2 + C * C - 2 * r * C * np.cos(tb - phi) + (z - h * tb)**2
    return np.sqrt(np.maximum(np.minimum(gb, g.min(axis=1)), 0.0))


def self_view_factor_ray_trace(spring_index: float, pitch_ratio: float, n_rays: int = 20000,
                               seed: int = 0, max_turns: float = 40.0) -> tuple[float, float]:
    """Self view factor F_ss [1] of an infinitely long helical tube, by Monte-Carlo ray
    tracing, and its standard error.

    The tube has radius a (the rope envelope), its centreline a helix of radius
    R = ``spring_index`` a and pitch ``pitch_ratio`` a. Rays leave the tube surface from points
    sampled uniformly by area (the area element of a tube on a curved centreline,
    a (1 - kappa a cos psi) ds dpsi, psi from the principal normal) in cosine-weighted
    (diffuse) directions; F_ss is the fraction that hits the tube again. By the screw
    symmetry of the infinite helix every phase of the centreline is equivalent, so the points
    sit on one cross-section. Each ray is marched by sphere tracing (steps of the distance to
    the tube) until it hits (distance < 1e-6 a), leaves the envelope cylinder of radius R + a
    (a convex set: it cannot come back) or travels ``max_turns`` pitches along the axis
    (counted as escaped: the ends of a finite coil).

    Returns
    -------
    (float, float)
        F_ss and the binomial standard error (F_ss (1 - F_ss) / n_rays)^(1/2).
    """
    C, P = float(spring_index), float(pitch_ratio)
    if not (C > 1.0 and P >= 2.0):
        raise ValueError(f"spring index {C!r} and pitch ratio {P!r}; allowed: spring index > 1 "
                         "(the tube clear of the axis), pitch / a >= 2 (turns apart)")
    rng = np.random.default_rng(seed)
    h = P / (2 * np.pi)
    zeta = np.hypot(C, h)
    kappa = C / zeta**2
    # phases psi by rejection from the area density 1 - kappa cos psi
    psi = np.empty(0)
    while psi.size < n_rays:
        cand = rng.uniform(0.0, 2 * np.pi, 2 * n_rays)
        keep = rng.uniform(0.0, 1.0 + kappa, cand.size) < 1.0 - kappa * np.cos(cand)
        psi = np.concatenate([psi, cand[keep]])
    psi = psi[:n_rays]
    T = np.array([0.0, C, h]) / zeta
    N = np.array([-1.0, 0.0, 0.0])
    B = np.cross(T, N)
    normal = np.cos(psi)[:, None] * N + np.sin(psi)[:, None] * B
    origin = np.array([C, 0.0, 0.0]) + normal
    # cosine-weighted directions about the normal (Malley's method)
    u1, u2 = rng.uniform(size=n_rays), rng.uniform(size=n_rays)
    rr, th = np.sqrt(u1), 2 * np.pi * u2
    e1 = np.cross(normal, T)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(normal, e1)
    direction = ((rr * np.cos(th))[:, None] * e1 + (rr * np.sin(th))[:, None] * e2
                 + np.sqrt(1.0 - u1)[:, None] * normal)
    turns = int(np.ceil(np.hypot(max(C, 1.0) + 1.0, P) / P)) + 1
    # a ray leaves its own convex cross-section: start it 1e-3 a out along its direction
    pos = origin + 1e-3 * direction
    travelled = np.full(n_rays, 1e-3)
    hit = np.zeros(n_rays, bool)
    active = np.ones(n_rays, bool)
    for _ in range(4000):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        d = _helix_distance(pos[idx], C, h, turns) - 1.0
        now_hit = d < 1e-6
        hit[idx[now_hit]] = True
        step = np.maximum(d, 1e-6)
        pos[idx] += step[:, None] * direction[idx]
        travelled[idx] += step
        p_ = pos[idx]
        radial_out = (np.hypot(p_[:, 0], p_[:, 1]) > C + 1.0) & (
            p_[:, 0] * direction[idx, 0] + p_[:, 1] * direction[idx, 1] >= 0.0)
        far = np.abs(p_[:, 2]) > max_turns * P
        active[idx[now_hit | radial_out | far]] = False
    F = float(hit.mean())
    return F, float(np.sqrt(F * (1.0 - F) / n_rays))


#: Self view factor of an infinitely long helical tube, by :func:`self_view_factor_ray_trace`
#: (20000 rays per node for R/a <= 4.5, 10000 above; seed 1000 i + j; binomial standard error
#: <= 0.005), at the spring indices R/a :data:`VIEW_TABLE_SPRING_INDEX` (rows) and pitches / a
#: :data:`VIEW_TABLE_PITCH_RATIO` (columns)
VIEW_TABLE_SPRING_INDEX: tuple[float, ...] = (1.25, 1.5, 1.84, 2.25, 2.75, 3.5, 4.5, 6, 9)
VIEW_TABLE_PITCH_RATIO: tuple[float, ...] = (2, 2.5, 3, 3.5, 4.25, 5, 6, 8, 11, 16, 25, 40)
VIEW_TABLE: tuple[tuple[float, ...], ...] = (
    (0.4704, 0.3797, 0.3081, 0.2606, 0.2041, 0.1590,
     0.1179, 0.0701, 0.0338, 0.0121, 0.0034, 0.0006),
    (0.5062, 0.4138, 0.3404, 0.2838, 0.2289, 0.1892,
     0.1393, 0.0861, 0.0462, 0.0195, 0.0066, 0.0015),
    (0.5363, 0.4466, 0.3809, 0.3227, 0.2556, 0.2172,
     0.1722, 0.1103, 0.0628, 0.0291, 0.0089, 0.0021),
    (0.5555, 0.4678, 0.4022, 0.3496, 0.2898, 0.2409,
     0.1988, 0.1308, 0.0841, 0.0419, 0.0135, 0.0035),
    (0.5813, 0.4965, 0.4218, 0.3744, 0.3095, 0.2635,
     0.2120, 0.1535, 0.0988, 0.0510, 0.0192, 0.0063),
    (0.5984, 0.5226, 0.4475, 0.3983, 0.3319, 0.2794,
     0.2337, 0.1772, 0.1185, 0.0665, 0.0268, 0.0095),
    (0.6206, 0.5302, 0.4706, 0.4108, 0.3492, 0.2965,
     0.2515, 0.1904, 0.1299, 0.0796, 0.0395, 0.0141),
    (0.6328, 0.5592, 0.4949, 0.4353, 0.3652, 0.3199,
     0.2688, 0.2052, 0.1463, 0.0919, 0.0532, 0.0212),
    (0.6451, 0.5657, 0.5081, 0.4570, 0.3935, 0.3333,
     0.2938, 0.2204, 0.1613, 0.1098, 0.0618, 0.0338),
)


def coil_self_view_factor(spring_index: float, pitch_ratio: float) -> float:
    """Self view factor F_ss [1] of a coiled rope: the share of the diffuse radiation leaving
    the rope surface that falls on the rope again, for a long coil of spring index
    R_c / a = ``spring_index`` and pitch / a = ``pitch_ratio`` (a the rope envelope radius).

    Bilinear interpolation in (ln R/a, ln pitch/a) of :data:`VIEW_TABLE` (the ray-traced
    values of :func:`self_view_factor_ray_trace`); within 0.01 of a direct ray trace over the
    table (docs/model.md gives the measured error). Beyond the largest tabulated pitch P_max the
    value there times (P_max / P)^2 (F_ss <= 0.034 there and falling faster than that).
    ValueError for a spring index outside the table or a pitch below 2a.
    """
    C, P = float(spring_index), float(pitch_ratio)
    cs, ps = VIEW_TABLE_SPRING_INDEX, VIEW_TABLE_PITCH_RATIO
    if not (cs[0] <= C <= cs[-1] and ps[0] * (1.0 - 1e-9) <= P):
        raise ValueError(f"coil spring index R_c0/a = {C:.6g} and pitch/a = {P:.6g} are outside "
                         f"the self view factor table; allowed: spring index in [{cs[0]:g}, "
                         f"{cs[-1]:g}] and pitch/a >= {ps[0]:g} (or radiation_view = 'none')")
    scale, P = 1.0, max(P, ps[0])    # touching turns: pitch = 2a up to rounding
    if P > ps[-1]:
        P, scale = ps[-1], (ps[-1] / P)**2
    i = min(int(np.searchsorted(cs, C, side="right")) - 1, len(cs) - 2)
    j = min(int(np.searchsorted(ps, P, side="right")) - 1, len(ps) - 2)
    u = (np.log(C) - np.log(cs[i])) / (np.log(cs[i + 1]) - np.log(cs[i]))
    v = (np.log(P) - np.log(ps[j])) / (np.log(ps[j + 1]) - np.log(ps[j]))
    F = VIEW_TABLE
    return scale * float((1 - u) * (1 - v) * F[i][j] + u * (1 - v) * F[i + 1][j]
                         + (1 - u) * v * F[i][j + 1] + u * v * F[i + 1][j + 1])

"""Equilibrium of the coiled rope under load and temperature (Sec. 3.6, Eqs. 49-58).

Unknowns x = (eps_r, theta_c, R_c): rope centreline strain, coil angle and coil radius.
Residuals (all dimensionless):

* r1 = (F_T - F sin th) / K11                                   (Eq. 56a)
* r2 = (M_T cos th - M_B sin th - F R) / (K22 k0)               (Eqs. 56b, 56c with M_c eliminated)
* r3 = (1 + eps) cos th / (R k0) - 1   rotation-fixed ends: coil turns conserved (closure 13)
  r3 = (M_B cos th + M_T sin th) / (K22 k0)   torque-free ends: M_c = 0

with the section resultants of Eq. (55) made linear by :mod:`section` constants. The residual
and its analytic Jacobian are written once with arithmetic and ``xp.sin``/``xp.cos`` only, so
the same code runs on floats (``math``), arrays (``numpy``) and symbols (``casadi``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType
from typing import NoReturn, TypeAlias

import numpy as np
import numpy.typing as npt

from .errors import CoilContactError, ConvergenceError, OverloadError, TCPModelError
from .parameters import MATERIAL_T_RANGE, Params
from .section import SectionConstants, rope_thermal_rates, rope_thermal_strains, section_constants
from .values import Value

#: (eps_r, theta_c, R_c), three residuals, or three partial derivatives
Vec3: TypeAlias = tuple[Value, Value, Value]
#: the rows of a 3x3 Jacobian
Mat3: TypeAlias = tuple[Vec3, Vec3, Vec3]
#: (residuals, Jacobian, dr/dF, M_B, M_T) of one residual evaluation
Evaluation: TypeAlias = tuple[Vec3, Mat3, Vec3, Value, Value]
#: (eps_r, theta_c, R_c, F): the unknowns of the isometric solve, or its four residuals
Vec4: TypeAlias = tuple[Value, Value, Value, Value]
#: the rows of its 4x4 Jacobian
Mat4: TypeAlias = tuple[Vec4, Vec4, Vec4, Vec4]

#: Newton stops when every scaled residual is below this; results are guaranteed below
#: :data:`RESIDUAL_GUARANTEE` or a :class:`ConvergenceError` is raised.
NEWTON_TOL = 1e-13
RESIDUAL_GUARANTEE = 1e-10
MAX_ITER = 40
#: A coil radius beyond this multiple of the rope length means the solve ran away.
R_RUNAWAY = 10.0
#: Largest free thermal strain of the rope the linearised section model accepts [1].
THERMAL_STRAIN_LIMIT = 0.2
#: Valid temperature range of the material law (Table 1's CTE fit) [K].
T_MIN, T_MAX = MATERIAL_T_RANGE


# ---------------------------------------------------------------------------------------------
# Residual and Jacobian (one source of truth for float, NumPy and CasADi)
# ---------------------------------------------------------------------------------------------


def section_resultants(c: SectionConstants, eps: Value, th: Value, R: Value, eth: Value,
                       tth: Value, e2: Value, xp: ModuleType = math
                       ) -> tuple[Value, Value, Value]:
    """Rope section resultants (F_T [N], M_B [N m], M_T [N m]) of Eq. (55), with closures.

    ``eth``, ``tth``, ``e2`` are the rope thermal strains of
    :func:`section.rope_thermal_strains`.
    """
    s, co = xp.sin(th), xp.cos(th)
    kap = co * co / R
    tau = s * co / R
    dk = kap - c.kap0                         # Eq. 57
    dt = tau - c.tau0                         # Eq. 57
    em = eps - eth
    b = dk + c.kap0 * (e2 - c.nu * em)        # Delta kappa + kappa0 u/r (Eq. 52, closure 10)
    FT = c.K11 * (em + c.c1 * b) + c.K12 * (dt - tth)
    MB = c.B * c.c2 * b
    MT = c.K21 * em + c.K22 * (c.c3 * dt - tth)
    return FT, MB, MT


def residual_jacobian(c: SectionConstants, eps: Value, th: Value, R: Value, F: Value,
                      eth: Value, tth: Value, e2: Value, xp: ModuleType = math
                      ) -> tuple[Vec3, Mat3, Vec3]:
    """Scaled residuals (r1, r2, r3) and their Jacobian rows with respect to (eps, th, R).

    Returns ``(r, J, dr_dF)`` where ``r`` is a 3-tuple, ``J`` a 3-tuple of 3-tuples and
    ``dr_dF`` the 3-tuple of partial derivatives with respect to the load F [1/N].
    """
    r, J, dr_dF, _, _ = _residual_full(c, eps, th, R, F, eth, tth, e2, xp)
    return r, J, dr_dF


def _residual_full(c: SectionConstants, eps: Value, th: Value, R: Value, F: Value, eth: Value,
                   tth: Value, e2: Value, xp: ModuleType = math
                   ) -> Evaluation:
    """:func:`residual_jacobian` plus the section moments (M_B, M_T) it computed on the way."""
    s, co = xp.sin(th), xp.cos(th)
    iR = 1.0 / R
    kap = co * co * iR
    tau = s * co * iR
    dk = kap - c.kap0
    dt = tau - c.tau0
    em = eps - eth
    b = dk + c.kap0 * (e2 - c.nu * em)
    FT = c.K11 * (em + c.c1 * b) + c.K12 * (dt - tth)
    MB = c.B * c.c2 * b
    MT = c.K21 * em + c.K22 * (c.c3 * dt - tth)
    # derivatives of curvature and torsion
    dk_dth = -2.0 * s * co * iR
    dk_dR = -kap * iR
    dt_dth = (co * co - s * s) * iR
    dt_dR = -tau * iR
    db_de = -c.kap0 * c.nu
    Bc2 = c.B * c.c2
    dFT = (c.K11 * (1.0 + c.c1 * db_de), c.K11 * c.c1 * dk_dth + c.K12 * dt_dth,
           c.K11 * c.c1 * dk_dR + c.K12 * dt_dR)
    dMB = (Bc2 * db_de, Bc2 * dk_dth, Bc2 * dk_dR)
    dMT = (c.K21, c.K22 * c.c3 * dt_dth, c.K22 * c.c3 * dt_dR)
    sF = 1.0 / c.K11
    sM = 1.0 / (c.K22 * c.k0)
    r1 = (FT - F * s) * sF
    r2 = (MT * co - MB * s - F * R) * sM
    J1 = (dFT[0] * sF, (dFT[1] - F * co) * sF, dFT[2] * sF)
    J2 = ((dMT[0] * co - dMB[0] * s) * sM,
          (dMT[1] * co - MT * s - dMB[1] * s - MB * co) * sM,
          (dMT[2] * co - dMB[2] * s - F) * sM)
    if c.torque_free:
        r3 = (MB * co + MT * s) * sM
        J3 = ((dMB[0] * co + dMT[0] * s) * sM,
              (dMB[1] * co - MB * s + dMT[1] * s + MT * co) * sM,
              (dMB[2] * co + dMT[2] * s) * sM)
    else:
        q = 1.0 / (R * c.k0)
        r3 = (1.0 + eps) * co * q - 1.0
        J3 = (co * q, -(1.0 + eps) * s * q, -(1.0 + eps) * co * q * iR)
    dr_dF = (-s * sF, -R * sM, 0.0 * s)
    return (r1, r2, r3), (J1, J2, J3), dr_dF, MB, MT


def residual_temperature_derivative(c: SectionConstants, eps: Value, th: Value, R: Value,
                                    T: Value, xp: ModuleType = math) -> Vec3:
    """Partial derivatives of (r1, r2, r3) with respect to temperature [1/K]."""
    deth, dtth, de2 = rope_thermal_rates(c, T)
    s, co = xp.sin(th), xp.cos(th)
    db = c.kap0 * (de2 + c.nu * deth)
    dFT = c.K11 * (-deth + c.c1 * db) - c.K12 * dtth
    dMB = c.B * c.c2 * db
    dMT = -c.K21 * deth - c.K22 * dtth
    sM = 1.0 / (c.K22 * c.k0)
    r3 = (dMB * co + dMT * s) * sM if c.torque_free else 0.0 * s
    return dFT / c.K11, (dMT * co - dMB * s) * sM, r3


def solve3(J: Mat3, r: Vec3) -> Vec3:
    """Solve J dx = r for a 3x3 system by Cramer's rule (floats, arrays or symbols)."""
    (a, b, cc), (d, e, f), (g, h, i) = J
    A = e * i - f * h
    B = f * g - d * i
    C = d * h - e * g
    det = a * A + b * B + cc * C
    r1, r2, r3 = r
    x1 = (r1 * A + b * (f * r3 - r2 * i) + cc * (r2 * h - e * r3)) / det
    x2 = (a * (r2 * i - f * r3) + r1 * B + cc * (d * r3 - r2 * g)) / det
    x3 = (a * (e * r3 - r2 * h) + b * (r2 * g - d * r3) + r1 * C) / det
    return x1, x2, x3


# ---------------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CoilState:
    """Equilibrium of the coiled muscle (SI units).

    ``contraction`` is (fabricated length - length) / fabricated length, positive when shorter;
    ``actuation_strain`` is (L(T_ref, F) - L(T, F)) / L(T_ref, F) at the same load.
    ``stiffness`` is the tangent axial stiffness dF/dL of the whole coil [N/m].
    """

    temperature: float       # [K]
    load: float              # axial force F_c [N]
    length: float            # coil length L [m]
    contraction: float       # [1]
    actuation_strain: float  # [1]
    coil_radius: float       # R_c [m]
    coil_angle: float        # theta_c [rad]
    rope_strain: float       # eps_r [1]
    recovery_torque: float   # M_T^{r-c} [N m] (Eq. 55c)
    bending_moment: float    # M_B^{r-c} [N m] (Eq. 55b)
    end_torque: float        # M_c [N m]: reaction of rotation-fixed ends, 0 if torque-free
    stiffness: float         # dF/dL [N/m]
    residual: float          # max |scaled residual| [1]
    iterations: int
    reference_length: float  # L(T_ref, F) [m]

    @property
    def x(self) -> tuple[float, float, float]:
        """The unknowns (eps_r, theta_c, R_c), usable as a warm start."""
        return (self.rope_strain, self.coil_angle, self.coil_radius)


# ---------------------------------------------------------------------------------------------
# Scalar isotonic solve
# ---------------------------------------------------------------------------------------------


def _check_inputs(temperature: float, load: float, name_load: str = "load") -> None:
    if not (isinstance(temperature, (int, float, np.floating, np.integer))
            and math.isfinite(temperature) and T_MIN <= temperature <= T_MAX):
        raise ValueError(f"temperature = {temperature!r} K is out of range; allowed: "
                         f"[{T_MIN}, {T_MAX}] K (validity of the Table 1 CTE law)")
    if not (isinstance(load, (int, float, np.floating, np.integer)) and math.isfinite(load)
            and load >= 0.0):
        raise ValueError(f"{name_load} = {load!r} N is out of range; allowed: [0, inf) N "
                         "(a hanging load pulls)")


def _newton(c: SectionConstants, T: float, F: float, x0: Vec3
            ) -> tuple[Vec3, float, int, Evaluation]:
    """Damped Newton from ``x0``; returns (x, residual, iterations, full evaluation at x)."""
    eth, tth, e2 = rope_thermal_strains(c, T)
    eps, th, R = x0
    half_pi = 0.5 * math.pi
    ev = _residual_full(c, eps, th, R, F, eth, tth, e2)
    r = ev[0]
    res = max(abs(r[0]), abs(r[1]), abs(r[2]))
    for it in range(MAX_ITER):
        if res <= NEWTON_TOL:
            return (eps, th, R), res, it, ev
        try:
            dx = solve3(ev[1], r)
        except (ZeroDivisionError, OverflowError):
            break                     # singular Jacobian: classified by the caller
        if not math.isfinite(dx[0] + dx[1] + dx[2]):
            break
        lam = 1.0
        while not (0.0 < th - lam * dx[1] < half_pi and R - lam * dx[2] > 0.0):
            lam *= 0.5          # keep the angle inside (0, pi/2) and the radius positive
            if lam < 1e-9:
                break
        for _ in range(30):     # backtracking on the largest scaled residual
            e_n, th_n, R_n = eps - lam * dx[0], th - lam * dx[1], R - lam * dx[2]
            if not (-1.0 < e_n < 1.0 and R_n < R_RUNAWAY * c.length_rope):
                res_n = math.inf      # left the model's domain (runaway): give up
                break
            ev_n = _residual_full(c, e_n, th_n, R_n, F, eth, tth, e2)
            rn = ev_n[0]
            res_n = max(abs(rn[0]), abs(rn[1]), abs(rn[2]))
            if res_n < res or lam < 1e-6:
                break
            lam *= 0.5
        if not math.isfinite(res_n):
            break
        eps, th, R, ev, r, res = e_n, th_n, R_n, ev_n, rn, res_n
    return (eps, th, R), res, MAX_ITER, ev


def _reference_x(p: Params) -> tuple[float, float, float]:
    return (0.0, p.coil_angle, p.coil_radius)


def _solve_isotonic(p: Params, c: SectionConstants, T: float, F: float,
                    guess: Vec3 | None = None) -> tuple[Vec3, float, int, Evaluation]:
    x0 = guess if guess is not None else _reference_x(p)
    x, res, it, rj = _newton(c, T, F, x0)
    if res > RESIDUAL_GUARANTEE and guess is not None:
        x, res, it, rj = _newton(c, T, F, _reference_x(p))
    if res > RESIDUAL_GUARANTEE:
        # continuation in load and temperature from the stress-free state
        x = _reference_x(p)
        for k in range(1, 21):
            f = k / 20.0
            x, res, it, rj = _newton(c, c.T_ref + f * (T - c.T_ref), f * F, x)
            if res > RESIDUAL_GUARANTEE:
                break
    return x, res, it, rj


def _classify_failure(p: Params, c: SectionConstants, T: float, F: float, x: Vec3,
                      res: float) -> NoReturn:
    eps, th, R = x
    msg = (f"coil equilibrium did not converge at temperature = {T:.6g} K, load = {F:.6g} N: "
           f"scaled residual {res:.3g} > {RESIDUAL_GUARANTEE:g}")
    if th > 0.45 * math.pi or abs(eps) > c.strain_limit:   # no state: no length to report
        raise OverloadError(msg + "; the coil is pulled straight (load beyond capacity)",
                            T, F, res)
    raise ConvergenceError(msg, T, F, res)


def free_thermal_strain(c: SectionConstants, T: Value, xp: ModuleType = math) -> Value:
    """Largest free thermal strain of the rope at ``T`` [K]: axial, radial, or the surface
    shear of the free twist [1]; the small-strain model holds up to THERMAL_STRAIN_LIMIT."""
    eth, tth, e2 = rope_thermal_strains(c, T)
    axial, radial, twist = abs(eth), abs(e2), c.a * abs(tth)
    if xp is math:
        return max(axial, radial, twist)
    return xp.fmax(xp.fmax(axial, radial), twist)


def _check_thermal(c: SectionConstants, T: float) -> None:
    """Reject temperatures whose free thermal strain leaves the small-strain model."""
    worst = free_thermal_strain(c, T)
    if not worst <= THERMAL_STRAIN_LIMIT:
        raise ValueError(f"temperature = {T!r} K is out of range for these parameters: the "
                         f"rope's free thermal strain {worst:.3g} exceeds "
                         f"{THERMAL_STRAIN_LIMIT} (small-strain model); allowed: a temperature "
                         "closer to T_ref or smaller expansion coefficients")


# The per-solution quantities below are written once with arithmetic, ``abs`` and ``xp.*``
# only, like the residual, so that the native FMU backend generates C from the same code.


def surface_strains(c: SectionConstants, x: Vec3, T: Value, xp: ModuleType = math
                    ) -> tuple[Value, Value]:
    """(axial + bending, torsional) rope surface strains [1] at ``x`` and temperature ``T``
    [K] (closure 14); their maximum is compared with ``strain_limit``."""
    eps, th, R = x
    eth, tth, e2 = rope_thermal_strains(c, T)
    s, co = xp.sin(th), xp.cos(th)
    em = eps - eth
    b = co * co / R - c.kap0 + c.kap0 * (e2 - c.nu * em)
    return abs(em) + c.a * abs(b), c.a * abs(c.c3 * (s * co / R - c.tau0) - tth)


def _surface_strain(c: SectionConstants, T: Value, x: Vec3, xp: ModuleType = math) -> Value:
    """Largest rope surface strain [1] (floats or, with ``xp=np``, arrays)."""
    s1, s2 = surface_strains(c, x, T, xp)
    return max(s1, s2) if xp is math else xp.maximum(s1, s2)


def contact_margin(c: SectionConstants, x: Vec3, xp: ModuleType = math) -> Value:
    """pi R tan(theta_c) - a [m]: coil pitch per half turn minus the rope radius; adjacent
    turns touch when negative (closure 17)."""
    return xp.tan(x[1]) * math.pi * x[2] - c.a


def coil_length_of(c: SectionConstants, x: Vec3, xp: ModuleType = math) -> Value:
    """Coil length l (1 + eps_r) sin(theta_c) [m] of the unknowns ``x``."""
    return c.length_rope * (1.0 + x[0]) * xp.sin(x[1])


def tangent_stiffness_of(c: SectionConstants, x: Vec3, J: Mat3, dr_dF: Vec3,
                         xp: ModuleType = math) -> Value:
    """Tangent dF/dL [N/m] from the Jacobian ``J`` and ``dr_dF`` at a solution (implicit
    differentiation: dx/dF = -J^-1 dr/dF)."""
    return -1.0 / _dlength(c, x, solve3(J, dr_dF), xp)


def end_torque_of(c: SectionConstants, th: Value, MB: Value, MT: Value,
                  xp: ModuleType = math) -> Value:
    """End torque M_c = M_B cos th + M_T sin th [N m] of rotation-fixed ends, 0 if torque-free."""
    return 0.0 * th if c.torque_free else MB * xp.cos(th) + MT * xp.sin(th)


def _check_state(c: SectionConstants, T: float, F: float, x: Vec3, res: float,
                 mode: str = "isotonic", strain: bool = True, length: float | None = None
                 ) -> None:
    """Physical checks of a converged state: the coil pulled straight, the strain limit, coil
    contact. An isometric solve passes its prescribed ``length``; ``F`` is then the force."""
    eps, th, R = x
    L = _length(c, x) if length is None else length
    if length is None:
        what = f"temperature = {T:.6g} K, load = {F:.6g} N"
    else:
        what = f"temperature = {T:.6g} K, length = {length:.6g} m (force {F:.6g} N)"
    info = (T, F, res, mode, L)
    if length is None and L >= c.length_rope:
        raise OverloadError(f"{what}: the coil is pulled straight (length {L:.6g} m reaches the "
                            f"rope length {c.length_rope:.6g} m, rope strain {eps:.3g}); the "
                            "muscle cannot carry this load", *info)
    if R <= c.a:
        raise OverloadError(f"{what}: the coil is pulled straight (coil radius {R:.4g} m is not "
                            f"above the rope radius {c.a:.4g} m: the rope would cross the coil "
                            "axis); the muscle cannot carry this load", *info)
    surface = _surface_strain(c, T, x)
    if strain and surface > c.strain_limit:
        raise OverloadError(f"{what}: rope surface strain {surface:.4g} exceeds strain_limit "
                            f"{c.strain_limit:g}; the muscle cannot carry this load", *info)
    if contact_margin(c, x) < 0.0:
        raise CoilContactError(f"{what}: adjacent coil turns touch (coil angle "
                               f"{math.degrees(th):.4g} deg < contact angle "
                               f"{math.degrees(math.atan(c.a / (math.pi * R))):.4g} deg)", *info)


def surface_strain(p: Params, state: CoilState) -> float:
    """Largest rope surface strain of an equilibrium [1] (compared with ``strain_limit``)."""
    return _surface_strain(section_constants(p), state.temperature, state.x)


def _length(c: SectionConstants, x: Vec3) -> float:
    return coil_length_of(c, x)


def _dlength(c: SectionConstants, x: Vec3, dx: Vec3, xp: ModuleType = math) -> Value:
    return c.length_rope * (dx[0] * xp.sin(x[1]) + (1.0 + x[0]) * xp.cos(x[1]) * dx[1])


def _stiffness(c: SectionConstants, x: Vec3, ev: Evaluation) -> float:
    """Tangent dF/dL [N/m] from the Jacobian at the solution (implicit differentiation)."""
    return tangent_stiffness_of(c, x, ev[1], ev[2])


def _stable_stiffness(c: SectionConstants, x: Vec3, ev: Evaluation, T: float, F: float, res: float,
                      length: float | None = None) -> float:
    """The tangent stiffness, or ``ConvergenceError`` if the equilibrium is not a stable one.

    ``length`` is given for an isometric solve: the error then carries it as ``load``.
    """
    try:
        k = _stiffness(c, x, ev)
    except (ZeroDivisionError, OverflowError):
        k = math.nan
    if not (math.isfinite(k) and k > 0.0):
        what = f"load = {F:.6g} N" if length is None else \
            f"length = {length:.6g} m (force {F:.6g} N)"
        raise ConvergenceError(f"temperature = {T:.6g} K, {what}: the solve did not converge "
                               "to a stable equilibrium (tangent stiffness dF/dL = "
                               f"{k:.4g} N/m)", T, F, res,
                               "isotonic" if length is None else "isometric",
                               _length(c, x) if length is None else length)
    return k


def _reference_length(p: Params, c: SectionConstants, F: float, strain: bool = True) -> float:
    """L(T_ref, F) [m], cached per load (the reference of the actuation strain)."""
    cache = p.__dict__.setdefault("_ref_length_cache", {})
    key = (F, strain)
    L = cache.get(key)
    if L is None:
        x, res, _, _ = _solve_isotonic(p, c, c.T_ref, F)
        try:
            if res > RESIDUAL_GUARANTEE:
                _classify_failure(p, c, c.T_ref, F, x, res)
            _check_state(c, c.T_ref, F, x, res, strain=strain)
        except TCPModelError as e:   # say which state failed: not the one asked for
            raise type(e)(f"reference state of the actuation strain (T_ref): {e}",
                          e.temperature, e.load, e.residual, e.mode, e.length) from None
        L = _length(c, x)
        if len(cache) > 256:
            cache.clear()
        cache[key] = L
    return L


def coil_equilibrium(p: Params, temperature: float, load: float,
                     guess: CoilState | tuple[float, float, float] | None = None) -> CoilState:
    """Isotonic equilibrium: the coil at ``temperature`` [K] carrying ``load`` [N].

    Parameters
    ----------
    p : Params
        Parameter set.
    temperature : float
        Muscle temperature [K], in [233.15, 453.15].
    load : float
        Hanging load [N], >= 0.
    guess : CoilState or (eps_r, theta_c, R_c), optional
        Warm start (a previous solution); the stress-free state is used otherwise.

    Returns
    -------
    CoilState

    Raises
    ------
    ValueError
        Inputs out of range.
    OverloadError, CoilContactError, ConvergenceError
        The physical failures, each carrying temperature, load and residual.
    """
    _check_inputs(temperature, load)
    T, F = float(temperature), float(load)
    c = section_constants(p)
    _check_thermal(c, T)
    g = guess.x if isinstance(guess, CoilState) else guess
    x, res, it, ev = _solve_isotonic(p, c, T, F, g)
    if res > RESIDUAL_GUARANTEE:
        _classify_failure(p, c, T, F, x, res)
    _check_state(c, T, F, x, res)
    L = _length(c, x)
    Lref = _reference_length(p, c, F, strain=False)
    MB, MT = ev[3], ev[4]
    Mc = end_torque_of(c, x[1], MB, MT)
    k = _stable_stiffness(c, x, ev, T, F, res)
    return CoilState(T, F, L, (c.L0 - L) / c.L0, (Lref - L) / Lref, x[2], x[1], x[0], MT, MB,
                     Mc, k, res, it, Lref)


def state_sensitivity_of(c: SectionConstants, x: Vec3, T: Value, F: Value,
                         xp: ModuleType = math) -> tuple[Vec3, Vec3]:
    """(dx/dT [1/K], dx/dF [1/N]) of the unknowns x = (eps_r, theta_c, R_c) at a solution of
    the isotonic residual at temperature ``T`` [K] and load ``F`` [N], by implicit
    differentiation: dx/dq = -J^-1 dr/dq (floats, arrays or symbols; ``x`` an iterate
    converged to the residual tolerance)."""
    eth, tth, e2 = rope_thermal_strains(c, T)
    _, J, drdF = residual_jacobian(c, x[0], x[1], x[2], F, eth, tth, e2, xp=xp)
    drdT = residual_temperature_derivative(c, x[0], x[1], x[2], T, xp=xp)
    sT, sF = solve3(J, drdT), solve3(J, drdF)
    return (-sT[0], -sT[1], -sT[2]), (-sF[0], -sF[1], -sF[2])


def length_sensitivity_of(c: SectionConstants, x: Vec3, T: Value, F: Value,
                          xp: ModuleType = math) -> tuple[Value, Value]:
    """(dL/dT [m/K], dL/dF [m/N]) of the coil length at a solution ``x`` (the chain rule on
    :func:`state_sensitivity_of`)."""
    dxdT, dxdF = state_sensitivity_of(c, x, T, F, xp)
    return _dlength(c, x, dxdT, xp), _dlength(c, x, dxdF, xp)


def coil_sensitivity(p: Params, state: CoilState) -> tuple[float, float]:
    """(dL/dT [m/K], dL/dF [m/N]) at an equilibrium, by implicit differentiation."""
    dLdT, dLdF = length_sensitivity_of(section_constants(p), state.x, state.temperature,
                                       state.load)
    return float(dLdT), float(dLdF)


# ---------------------------------------------------------------------------------------------
# Isometric solve (length prescribed, force out)
# ---------------------------------------------------------------------------------------------


def isometric_residual_jacobian(c: SectionConstants, eps: Value, th: Value, R: Value, F: Value,
                                length: Value, eth: Value, tth: Value, e2: Value,
                                xp: ModuleType = math) -> tuple[Vec4, Mat4]:
    """Residuals of the isometric solve and their Jacobian rows with respect to (eps, th, R, F).

    The first three are those of :func:`residual_jacobian` with the force ``F`` [N] an
    unknown; the fourth holds the coil at ``length`` [m]: r4 = (l (1 + eps) sin th - L) / L_c0.
    Returns ``(r, M)``, ``r`` a 4-tuple and ``M`` a 4-tuple of 4-tuples.
    """
    r, J, drdF = residual_jacobian(c, eps, th, R, F, eth, tth, e2, xp)
    r4 = (coil_length_of(c, (eps, th, R), xp) - length) / c.L0
    g = (c.length_rope * xp.sin(th) / c.L0, c.length_rope * (1.0 + eps) * xp.cos(th) / c.L0,
         0.0 * th, 0.0 * th)
    M = ((*J[0], drdF[0]), (*J[1], drdF[1]), (*J[2], drdF[2]), g)
    return (r[0], r[1], r[2], r4), M


def coil_isometric(p: Params, temperature: float, length: float,
                   guess: CoilState | None = None, check_strain: bool = True) -> CoilState:
    """Isometric equilibrium: the axial force [N] needed to hold the coil at ``length`` [m].

    Unknowns (eps_r, theta_c, R_c, F); the fourth residual is (l (1+eps) sin th - L)/L_c0.
    A negative ``load`` in the result means the coil is pushed (compression).
    ``check_strain=False`` skips the strain-limit check (used for blocked-force metrics,
    which report whether the limit held); contact and convergence are always checked.
    """
    if not (isinstance(length, (int, float, np.floating, np.integer)) and math.isfinite(length)
            and length > 0.0):
        raise ValueError(f"length = {length!r} m is out of range; allowed: (0, inf) m")
    _check_inputs(temperature, 0.0)
    T, Ls = float(temperature), float(length)
    c = section_constants(p)
    _check_thermal(c, T)
    if Ls >= c.length_rope:
        raise OverloadError(f"temperature = {T:.6g} K, length = {Ls:.6g} m: the length is not "
                            f"below the rope length {c.length_rope:.6g} m; the coil cannot be "
                            "stretched straight", T, math.nan, mode="isometric", length=Ls)
    eth, tth, e2 = rope_thermal_strains(c, T)
    if guess is not None:
        eps, th, R, F = guess.rope_strain, guess.coil_angle, guess.coil_radius, guess.load
    else:
        eps, th, R = _reference_x(p)
        F = 0.0
        th = math.asin(min(0.999, Ls / c.length_rope))
    res = math.inf
    it = 0
    for it in range(MAX_ITER + 1):  # noqa: B007 (it is reported)
        r, M = isometric_residual_jacobian(c, eps, th, R, F, Ls, eth, tth, e2)
        res = max(abs(r[0]), abs(r[1]), abs(r[2]), abs(r[3]))
        if res <= NEWTON_TOL:
            break
        try:
            dx = np.linalg.solve(np.array(M), np.array(r))
        except np.linalg.LinAlgError:
            break                     # singular Jacobian: a ConvergenceError below
        lam = 1.0
        while lam > 1e-6 and not (0.0 < th - lam * dx[1] < 0.5 * math.pi and R - lam * dx[2] > 0):
            lam *= 0.5
        eps, th, R, F = (float(eps - lam * dx[0]), float(th - lam * dx[1]),
                         float(R - lam * dx[2]), float(F - lam * dx[3]))
    if not res <= RESIDUAL_GUARANTEE:
        raise ConvergenceError(f"isometric coil equilibrium did not converge at temperature = "
                               f"{T:.6g} K, length = {Ls:.6g} m: residual {res:.3g}", T,
                               F if math.isfinite(F) else math.nan, res, mode="isometric",
                               length=Ls)
    x = (eps, th, R)
    _check_state(c, T, F, x, res, mode="isometric", strain=check_strain, length=Ls)
    ev = _residual_full(c, eps, th, R, F, eth, tth, e2)
    MB, MT = ev[3], ev[4]
    Mc = MB * math.cos(th) + MT * math.sin(th)
    k = _stable_stiffness(c, x, ev, T, F, res, length=Ls)
    Lref = _reference_length(p, c, F, strain=False) if F >= 0.0 else float("nan")
    act = (Lref - Ls) / Lref if F >= 0.0 else 0.0
    return CoilState(T, F, Ls, (c.L0 - Ls) / c.L0, act, R, th, eps, MT, MB,
                     0.0 if c.torque_free else Mc, k, res, it,
                     Lref if F >= 0.0 else Ls)


# ---------------------------------------------------------------------------------------------
# Vectorised isotonic solve
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CoilBatch:
    """Vectorised isotonic equilibria (arrays broadcast from temperature and load)."""

    temperature: np.ndarray
    load: np.ndarray
    length: np.ndarray
    contraction: np.ndarray
    coil_angle: np.ndarray
    coil_radius: np.ndarray
    rope_strain: np.ndarray
    residual: np.ndarray


def coil_equilibrium_batch(p: Params, temperature: npt.ArrayLike, load: npt.ArrayLike,
                           iterations: int = 5,
                           chunk: int = 8192) -> CoilBatch:
    """Isotonic equilibria for arrays of temperature [K] and load [N] (broadcast).

    A fixed number of undamped Newton steps from the stress-free state, in cache-sized chunks;
    points whose residual is still above the guarantee are re-solved by the scalar path, which
    raises the library's errors. No NaN is returned.
    """
    T, F = np.broadcast_arrays(np.asarray(temperature, dtype=float),
                               np.asarray(load, dtype=float))
    shape = T.shape
    T, F = T.ravel(), F.ravel()
    if T.size and not (np.all(np.isfinite(T)) and T.min() >= T_MIN and T.max() <= T_MAX):
        bad = T[~(np.isfinite(T) & (T >= T_MIN) & (T <= T_MAX))][0]
        raise ValueError(f"temperature = {bad!r} K is out of range; allowed: [{T_MIN}, {T_MAX}] K")
    if F.size and not (np.all(np.isfinite(F)) and F.min() >= 0.0):
        bad = F[~(np.isfinite(F) & (F >= 0.0))][0]
        raise ValueError(f"load = {bad!r} N is out of range; allowed: [0, inf) N")
    c = section_constants(p)
    beyond = np.flatnonzero(~(free_thermal_strain(c, T, xp=np) <= THERMAL_STRAIN_LIMIT))
    if beyond.size:
        _check_thermal(c, float(T[beyond[0]]))            # raises the scalar path's error
    out = np.empty((4, T.size))
    for lo in range(0, T.size, chunk):
        t, f = T[lo:lo + chunk], F[lo:lo + chunk]
        eth, tth, e2 = rope_thermal_strains(c, t)
        eps = np.zeros_like(t)
        th = np.full_like(t, p.coil_angle)
        R = np.full_like(t, p.coil_radius)
        for _ in range(iterations):
            r, J, _ = residual_jacobian(c, eps, th, R, f, eth, tth, e2, xp=np)
            dx = solve3(J, r)
            eps, th, R = eps - dx[0], th - dx[1], R - dx[2]
        r, _, _ = residual_jacobian(c, eps, th, R, f, eth, tth, e2, xp=np)
        res = np.maximum(np.maximum(np.abs(r[0]), np.abs(r[1])), np.abs(r[2]))
        out[0, lo:lo + chunk], out[1, lo:lo + chunk] = eps, th
        out[2, lo:lo + chunk], out[3, lo:lo + chunk] = R, res
    bad = ~(out[3] <= RESIDUAL_GUARANTEE) | ~(out[1] > 0) | ~(out[1] < 0.5 * np.pi) | ~(out[2] > 0)
    for i in np.flatnonzero(bad):
        s = coil_equilibrium(p, float(T[i]), float(F[i]))
        out[:, i] = (s.rope_strain, s.coil_angle, s.coil_radius, s.residual)
    # physical checks on the converged points, as in the scalar path (which raises the error)
    x = (out[0], out[1], out[2])
    eps, th, R = x
    L = c.length_rope * (1.0 + eps) * np.sin(th)
    viol = ((L >= c.length_rope) | (R <= c.a) | (_surface_strain(c, T, x, xp=np) > c.strain_limit)
            | (np.tan(th) * np.pi * R < c.a))
    if np.any(viol):
        first = int(np.flatnonzero(viol)[0])
        coil_equilibrium(p, float(T[first]), float(F[first]))   # raises the specific error
    return CoilBatch(T.reshape(shape), F.reshape(shape), L.reshape(shape),
                     ((c.L0 - L) / c.L0).reshape(shape), th.reshape(shape), R.reshape(shape),
                     eps.reshape(shape), out[3].reshape(shape))

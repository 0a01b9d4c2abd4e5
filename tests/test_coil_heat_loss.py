"""Heat loss of a coil (model/thermal.py, model/convection.py, model/helix.py): the coil's
envelope and the blended natural convection, radiation with the helix's self view factor, the
heater on the surface node, the porous rope's internal conductance and the current drive's
limits.

Independent facts only: textbook correlations on tabulated air, a ray trace written here (not
the library's), the two-surface radiation network, closed forms of the linear two-node model and
of the current drive's steady state, energy conservation along integrated trajectories.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial import cKDTree

from tcp_muscle.model import electrical, helix, presets, thermal
from tcp_muscle.model.parameters import rope_envelope_radius

SIGMA = 5.670374419e-8
#: Incropera & DeWitt, Fundamentals of Heat and Mass Transfer, Table A.4, air at 350 K:
#: nu [m^2/s], k [W/(m K)], Pr
AIR_350 = (20.92e-6, 30.0e-3, 0.700)
T_S, T_A = 400.0, 300.0          # film temperature 350 K


def _natural(**kw):
    return presets.paper_3x3(heat_loss_model="natural", **kw)


def _coil_h(p):
    """The library's h of the coil envelope: its convection over A_coil (T_s - T_amb)."""
    h_on_rope = thermal.convection_coefficient(p, T_S, T_A)
    return h_on_rope * thermal.surface_area(p) / thermal.coil_envelope_area(p)


def _textbook_h(D, L, orientation):
    """Churchill & Chu (1975) horizontal cylinder on D, or vertical plate on L times Popiel,
    Wojtkowiak & Bober (2007)'s slender-cylinder factor, on Incropera's air at 350 K."""
    nu, k, Pr = AIR_350
    g, dT, beta = 9.80665, T_S - T_A, 1.0 / 350.0
    if orientation == "horizontal":
        Ra = g * beta * dT * D**3 / nu**2 * Pr
        Nu = (0.60 + 0.387 * Ra**(1 / 6) / (1 + (0.559 / Pr)**(9 / 16))**(8 / 27))**2
        return Nu * k / D, Ra, Nu
    Gr = g * beta * dT * L**3 / nu**2
    Nu = (0.825 + 0.387 * (Gr * Pr)**(1 / 6) / (1 + (0.492 / Pr)**(9 / 16))**(8 / 27))**2
    B = 0.0571322 + 0.20305 * 0.71**-0.43
    C = 0.9165 - 0.0043 * 0.71**0.5 + 0.01333 * math.log(0.71) + 0.0004809 / 0.71
    xi = 32**0.5 * Gr**-0.25 * L / D
    return Nu * (1 + B * xi**C) * k / L, Gr * Pr, Nu


# --------------------------------------------------------------------------------------------
# convection of the coil as a body
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("orientation", ["horizontal", "vertical"])
def test_coil_envelope_against_the_textbook(orientation):
    """convection_geometry 'coil': h on the envelope cylinder (D_o = 2 (R_c0 + a) = 3.96 mm,
    L = 0.1 m) within 1 % of Churchill-Chu (and Popiel, vertical) on tabulated air."""
    p = _natural(convection_geometry="coil", orientation=orientation, radiation_view="none")
    D_o = 2 * (p.coil_radius + rope_envelope_radius(p))
    assert thermal.coil_outer_diameter(p) == pytest.approx(D_o, rel=1e-15)
    assert thermal.coil_envelope_area(p) == pytest.approx(math.pi * D_o * p.coil_length,
                                                          rel=1e-15)
    h_ref, Ra, _ = _textbook_h(D_o, p.coil_length, orientation)
    assert _coil_h(p) == pytest.approx(h_ref, rel=0.01)
    if orientation == "horizontal":
        # Morgan (1975)'s table, C = 0.850, n = 0.188 for 1e2 < Ra_D < 1e4: the two
        # correlations differ by up to about 20 % in this range (docs/model.md)
        assert 1e2 < Ra < 1e4
        assert _coil_h(p) == pytest.approx(0.850 * Ra**0.188 * AIR_350[1] / D_o, rel=0.22)


@pytest.mark.parametrize("orientation", ["horizontal", "vertical"])
def test_rope_against_the_textbook(orientation):
    """convection_geometry 'rope' (the earlier model): the rope of diameter 2a, within 1 % of
    the textbook on tabulated air."""
    p = _natural(convection_geometry="rope", orientation=orientation, radiation_view="none")
    h_ref, _, _ = _textbook_h(2 * rope_envelope_radius(p), p.coil_length, orientation)
    assert thermal.convection_coefficient(p, T_S, T_A) == pytest.approx(h_ref, rel=0.01)


def _loss(p, T=T_S):
    return thermal.heat_loss(p, T, T_A)


@pytest.mark.parametrize("orientation", ["horizontal", "vertical"])
def test_blended_is_rope_far_apart_and_coil_touching(orientation):
    """Turns far apart (coil angle 85 deg: gap 91 mm against a 3 mm film): blended within 1 %
    of 'rope'; touching turns (gap 0): equal to 'coil'; nearly touching (gap 0.02 a) within
    1 % of 'coil'."""
    kw = dict(orientation=orientation, radiation_view="none")
    far = dict(coil_angle=math.radians(85.0), **kw)
    assert thermal.turn_gap(_natural(**far)) > 0.09
    assert _loss(_natural(convection_geometry="blended", **far)) == pytest.approx(
        _loss(_natural(convection_geometry="rope", **far)), rel=0.01)
    # rope and coil really differ there: the test can fail
    assert abs(_loss(_natural(convection_geometry="coil", **far))
               / _loss(_natural(convection_geometry="rope", **far)) - 1) > 0.05
    base = _natural(**kw)
    a, R = rope_envelope_radius(base), base.coil_radius
    for gap, rel in ((0.0, 1e-12), (0.02 * a, 0.01)):
        touching = dict(coil_angle=math.atan((2 * a + gap) / (2 * math.pi * R)), **kw)
        assert thermal.turn_gap(_natural(**touching)) == pytest.approx(gap, abs=1e-12)
        assert _loss(_natural(convection_geometry="blended", **touching)) == pytest.approx(
            _loss(_natural(convection_geometry="coil", **touching)), rel=rel)


def test_blend_weight_is_langmuirs_film_resistance_over_the_gaps():
    """w = rho^4 / (rho^4 + rho_s^4), rho = ln(1 + delta/a) the conduction resistance of
    Langmuir's film delta = a (exp(2/Nu_D) - 1) of the rope's horizontal Churchill-Chu Nusselt
    number (written out here on the library's air) and rho_s = ln(1 + s/a) that of a film
    filling the gap, and the blended loss (1 - w) Q_rope + w Q_coil; smooth: the complex-step
    slope equals a central difference."""
    p = _natural(radiation_view="none")
    a = rope_envelope_radius(p)
    h_rope = thermal.convection_coefficient(p.replace(convection_geometry="rope"), T_S, T_A)
    from tcp_muscle.model import convection
    k = convection.air_properties(350.0).conductivity
    Nu = convection.nusselt_horizontal(100.0, 350.0, 2 * a)
    delta = a * (math.exp(2 / Nu) - 1)
    s = thermal.turn_gap(p)
    rho, rho_s = math.log(1 + delta / a), math.log(1 + s / a)
    w = rho**4 / (rho**4 + rho_s**4)
    assert thermal.coil_weight(p, T_S, T_A) == pytest.approx(w, rel=1e-6)
    assert 0.5 < w < 0.95            # paper_3x3: the films of adjacent turns merge
    assert Nu * k / (2 * a) == pytest.approx(
        thermal.convection_coefficient(p.replace(convection_geometry="rope",
                                                 orientation="horizontal"), T_S, T_A),
        rel=1e-3)
    q_rope = _loss(p.replace(convection_geometry="rope"))
    q_coil = _loss(p.replace(convection_geometry="coil"))
    assert _loss(p) == pytest.approx((1 - w) * q_rope + w * q_coil, rel=1e-6)
    assert h_rope > 0
    for T in (300.5, 330.0, 400.0):
        cs = thermal._complex_step(lambda x: thermal.heat_loss(p, x, T_A), T)
        fd = (_loss(p, T + 1e-4) - _loss(p, T - 1e-4)) / 2e-4
        assert float(cs) == pytest.approx(fd, rel=1e-6)


def test_blend_weight_limits_and_midpoint():
    """The resistance weight of the film (convection.film_resistance_weight): exactly 1/2 where
    Langmuir's film is as thick as the gap (Nu_D = 2 / ln(1 + 2 s / d)), 1 for touching turns,
    -> 1 as the gap closes and -> 0 as it opens (as (rho / ln(2 s / d))^4), monotone in the
    gap and in the film's thickness, and inside (0, 1)."""
    from tcp_muscle.model import convection
    d = 1.39e-3
    for s in (1e-5, 1.45e-3, 2.5e-3, 0.09):
        Nu_half = 2 / math.log(1 + 2 * s / d)         # delta = (d/2)(exp(2/Nu) - 1) = s
        assert d / 2 * (math.exp(2 / Nu_half) - 1) == pytest.approx(s, rel=1e-12)
        assert convection.film_resistance_weight(Nu_half, d, s) == pytest.approx(0.5,
                                                                                  rel=1e-14)
    Nu = np.array([0.5, 1.0, 1.2, 2.0, 4.0])
    assert np.all(convection.film_resistance_weight(Nu, d, 0.0) == 1.0)
    m = (0.5 * math.log(1 + 2e-5 / d) * Nu)**4      # (rho_s / rho)^4 at a 10 um gap
    w_tight = convection.film_resistance_weight(Nu, d, 1e-5)
    np.testing.assert_allclose(1.0 - w_tight, m / (1 + m), rtol=1e-5)
    assert np.all(1.0 - w_tight < 1e-5)
    gaps = np.geomspace(1e-6, 1e3, 40)
    for nu in Nu:
        w = np.array([convection.film_resistance_weight(float(nu), d, float(g)) for g in gaps])
        assert np.all(np.diff(w) < 0) and np.all((w > 0) & (w < 1))
        far = (2 / nu / np.log(1 + 2 * gaps[-1] / d))**4
        assert w[-1] == pytest.approx(far / (1 + far), rel=1e-12) and w[-1] < 0.01
    # a thicker film (smaller Nu) weighs the coil more
    assert np.all(np.diff(convection.film_resistance_weight(Nu, d, 1.45e-3)) < 0)


def _printed_blend(dT, Tf, d, D, L, orientation, gap, rf, cf):
    """(1 - w) h_rope rf + w h_coil cf as printed: Churchill-Chu with its powers, Popiel's
    slender-cylinder factor, Gr = g beta dT L^3 / nu^2 on the library's air (Sutherland),
    w = rho^4 / (rho^4 + rho_s^4), rho = ln(1 + 2 delta / d) of Langmuir's film
    delta = (d/2) (exp(2/Nu_D) - 1) of the rope's horizontal Nusselt number, rho_s =
    ln(1 + 2 s / d)."""
    from tcp_muscle.model import convection
    air = convection.air_properties(Tf)
    k, nu, Pr = air.conductivity, air.kinematic_viscosity, air.prandtl

    def Ra(length):
        return 9.80665 / Tf * dT * length**3 / nu**2 * Pr

    def cylinder(Dx):
        return (0.60 + 0.387 * Ra(Dx)**(1 / 6) / (1 + (0.559 / Pr)**(9 / 16))**(8 / 27))**2

    B, C = convection.thin_cylinder_coefficients(0.71)

    def h(Dx):
        if orientation == "horizontal":
            return cylinder(Dx) * k / Dx
        plate = (0.825 + 0.387 * Ra(L)**(1 / 6) / (1 + (0.492 / Pr)**(9 / 16))**(8 / 27))**2
        xi = 32**0.5 * (Ra(L) / Pr)**-0.25 * L / Dx
        return plate * (1 + B * xi**C) * k / L

    delta = d / 2 * (np.exp(2 / cylinder(d)) - 1)
    rho, rho_s = np.log(1 + 2 * delta / d), np.log(1 + 2 * gap / d)
    w = rho**4 / (rho**4 + rho_s**4)
    return (1 - w) * h(d) * rf + w * h(D) * cf


@pytest.mark.parametrize("orientation", ["horizontal", "vertical"])
@pytest.mark.parametrize("gap", [0.0, 1.45e-3, 0.09])
def test_blend_in_its_short_form_is_the_printed_formula(orientation, gap):
    """The library's one-division form of the blend ((Q + Nu^4 P) / (1 + c Nu^4), no
    exponential after the Nusselt number) against the printed formula within 1e-12 relative:
    floats over 1-300 K of excess, arrays, and the complex-step slope (the native FMU's partials
    come from the same expression) against the printed formula's own complex step."""
    from tcp_muscle.model import convection
    d, D, L = 1.39e-3, 3.96e-3, 0.1
    Ta = 300.0

    def lib(Ts, rf=0.7, cf=0.3):
        dT, Tf = Ts - Ta, 0.5 * (Ts + Ta)
        return convection.blended_natural_convection(dT, Tf, d, D, L, orientation, gap, rf, cf)

    def printed(Ts, rf=0.7, cf=0.3):
        return _printed_blend(Ts - Ta, 0.5 * (Ts + Ta), d, D, L, orientation, gap, rf, cf)

    Ts = np.array([301.0, 310.0, 350.0, 400.0, 450.0, 600.0])
    for T in Ts:
        assert lib(float(T)) == pytest.approx(printed(float(T)), rel=1e-12, abs=0)
    np.testing.assert_allclose(lib(Ts), printed(Ts), rtol=1e-12, atol=0)
    rf, cf = np.array([0.2, 1.0, 3.0]), np.array([1.0, 0.5, 0.0])
    np.testing.assert_allclose(lib(400.0, rf, cf), printed(400.0, rf, cf), rtol=1e-12, atol=0)
    hstep = 1e-30
    for T in (305.0, 400.0):
        slope = lib(complex(T, hstep)).imag / hstep
        assert slope == pytest.approx(printed(complex(T, hstep)).imag / hstep, rel=1e-11)
        assert slope != 0.0


def test_coil_loses_less_than_the_rope_at_120C():
    """paper_3x3 at 120 degC, vertical: the rope model needs 3.70 W; the blended coil with the
    self-viewing radiation about a third less, and the time constant grows accordingly."""
    rope = _natural(convection_geometry="rope", radiation_view="none")
    new = _natural()
    P_rope = thermal.power_for_temperature(rope, 393.15, 298.15)
    P_new = thermal.power_for_temperature(new, 393.15, 298.15)
    assert P_rope == pytest.approx(3.70, abs=0.01)
    assert 0.55 < P_new / P_rope < 0.8
    assert thermal.time_constant(new) > 1.2 * thermal.time_constant(rope)


# --------------------------------------------------------------------------------------------
# radiation with the self view factor
# --------------------------------------------------------------------------------------------


def _trace_here(C, P, n, seed):
    """Self view factor of the helical tube (radius 1, centreline radius C, pitch P) by a ray
    march written for this test: points uniform by area on one cross-section (rejection on
    1 - kappa cos psi), cosine-weighted directions, steps of 0.04 along each ray, a hit where a
    sample lies within the tube (nearest of 2000 centreline points per turn, a k-d tree)."""
    rng = np.random.default_rng(seed)
    h = P / (2 * np.pi)
    zeta = math.hypot(C, h)
    kappa = C / zeta**2
    turns = 30
    t = np.linspace(-2 * np.pi * turns, 2 * np.pi * turns, 4000 * turns + 1)
    tree = cKDTree(np.stack([C * np.cos(t), C * np.sin(t), h * t], axis=1))
    psi = []
    while len(psi) < n:
        x = rng.uniform(0, 2 * np.pi)
        if rng.uniform(0, 1 + kappa) < 1 - kappa * math.cos(x):
            psi.append(x)
    psi = np.array(psi)
    T = np.array([0.0, C, h]) / zeta
    N = np.array([-1.0, 0.0, 0.0])
    B = np.cross(T, N)
    nrm = np.cos(psi)[:, None] * N + np.sin(psi)[:, None] * B
    o = np.array([C, 0.0, 0.0]) + nrm
    # a random direction on the hemisphere, weighted by cos: the normalised sum of the normal
    # and a uniform unit vector (Lambertian by the sphere construction)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    d = nrm + v
    d /= np.linalg.norm(d, axis=1)[:, None]
    hit = np.zeros(n, bool)
    alive = np.ones(n, bool)
    step = 0.04
    pos = o + 0.02 * d
    for _ in range(int(12 * P / step) + int(4 * (C + 1) / step)):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        dist, _ = tree.query(pos[idx])
        inside = dist < 1.0
        hit[idx[inside]] = True
        pos[idx] += step * d[idx]
        q = pos[idx]
        out = (np.hypot(q[:, 0], q[:, 1]) > C + 1) & (q[:, 0] * d[idx, 0] + q[:, 1] * d[idx, 1] > 0)
        far = np.abs(q[:, 2]) > 12 * P
        alive[idx[inside | out | far]] = False
    return hit.mean()


@pytest.mark.parametrize("C,P", [(1.842105, 4.212697), (2.42, 5.534), (3.1, 2.7)])
def test_self_view_factor_against_a_ray_trace(C, P):
    """The tabulated self view factor within 0.01 of an independent ray march of 6000 rays
    (binomial standard error about 0.006 at F = 0.3)."""
    F = helix.coil_self_view_factor(C, P)
    assert F == pytest.approx(_trace_here(C, P, 6000, seed=7), abs=0.01 + 0.006)
    assert 0.0 < F < 1.0


def test_self_view_factor_of_the_presets():
    """paper_3x3 (spring index 1.84, pitch/a 4.21): F_ss = 0.26 (the value of an independent
    ray trace); it falls as the turns spread and as the coil opens."""
    F = thermal.self_view_factor(_natural())
    assert F == pytest.approx(0.26, abs=0.01)
    assert helix.coil_self_view_factor(1.84, 8.0) < F < helix.coil_self_view_factor(1.84, 3.0)
    assert thermal.self_view_factor(_natural(radiation_view="none")) == 0.0
    with pytest.raises(ValueError, match="spring index"):
        helix.coil_self_view_factor(30.0, 5.0)


@pytest.mark.parametrize("eps", [0.9, 0.05, 1.0, 0.0])
def test_effective_emissivity_is_the_two_surface_network(eps):
    """eps_eff from the radiation network written out: surface resistance (1 - eps)/(eps A)
    in series with the space resistance 1/(A F_se), F_se = 1 - F_ss; 0.684 for eps = 0.9,
    F_ss = 0.26; radiation_loss = eps_eff sigma A (T^4 - T_a^4)."""
    p = _natural(emissivity=eps)
    F = thermal.self_view_factor(p)
    A = thermal.surface_area(p)
    if eps == 0.0:
        ref = 0.0
    else:
        ref = 1.0 / ((1 - eps) / (eps * A) + 1 / (A * (1 - F))) / A
    assert thermal.effective_emissivity(p) == pytest.approx(ref, rel=1e-13, abs=1e-300)
    if eps == 0.9:
        assert thermal.effective_emissivity(p.replace(coil_angle=p.coil_angle)) == \
            pytest.approx(0.684, abs=0.008)
    assert thermal.radiation_loss(p, T_S, T_A) == pytest.approx(
        ref * SIGMA * A * (T_S**4 - T_A**4), rel=1e-13, abs=1e-300)


def test_documented_emissivities_are_presets():
    """The documented emissivity values are named and valid parameter values."""
    for name, eps in presets.EMISSIVITY.items():
        assert 0.0 < eps <= 1.0, name
        _natural(emissivity=eps)
    assert presets.EMISSIVITY["silver_plated"] < 0.1 < presets.EMISSIVITY["nylon"]


# --------------------------------------------------------------------------------------------
# the heater on the surface, the porous rope
# --------------------------------------------------------------------------------------------


def _two_matrix(p):
    C = thermal.heat_capacity(p)
    Cc, Cs = p.core_fraction * C, (1 - p.core_fraction) * C
    Gi, Gs = p.internal_conductance, p.h_conv * thermal.surface_area(p)
    return Cc, Cs, Gi, Gs, np.array([[-Gi / Cc, Gi / Cc], [Gi / Cs, -(Gi + Gs) / Cs]])


def test_surface_heater_linear_closed_form():
    """heater_node 'surface', linear: the input matrix is [0, 1/C_s]; the steady state solves
    A x = -B P (both nodes at T_a + P / G_s), the time constants are the core heater's."""
    p = presets.paper_3x3(thermal_nodes="two", heater_node="surface", core_fraction=0.3,
                          internal_conductance=0.05)
    Cc, Cs, Gi, Gs, A = _two_matrix(p)
    P = 0.7
    x_ss = np.linalg.solve(A, -np.array([0.0, P / Cs]))
    got = thermal.steady_state(p, P, T_A)
    assert got[0] - T_A == pytest.approx(x_ss[0], rel=1e-12)
    assert got[1] - T_A == pytest.approx(x_ss[1], rel=1e-12)
    assert thermal.conductance(p) == pytest.approx(Gs, rel=1e-13)
    core = p.replace(heater_node="core")
    assert thermal.time_constants(p) == pytest.approx(thermal.time_constants(core), rel=1e-13)
    rhs = thermal.state_rhs(p, [T_A + 1.0, T_A + 3.0], P, T_A)
    assert rhs == pytest.approx(list(A @ [1.0, 3.0] + [0.0, P / Cs]), rel=1e-13)


@pytest.mark.parametrize("loss", ["linear", "natural"])
def test_surface_heater_energy_balance(loss):
    """The surface-heated two-node model conserves energy: the heat in equals the stored heat
    plus the integrated loss (to 1e-9 of the input)."""
    p = presets.paper_3x3(thermal_nodes="two", heater_node="surface", heat_loss_model=loss,
                          internal_conductance=0.2)
    C = np.array(thermal.node_capacities(p))
    P, t_end = 2.0, 30.0

    def f(t, y):
        d = thermal.state_rhs(p, y[:2], P, T_A)
        return [d[0], d[1], float(thermal.heat_loss(p, y[1], T_A))]

    sol = solve_ivp(f, (0, t_end), [T_A, T_A, 0.0], method="LSODA", rtol=1e-12, atol=1e-12)
    stored = float(C @ (sol.y[:2, -1] - T_A))
    assert stored + sol.y[2, -1] == pytest.approx(P * t_end, rel=1e-9)
    assert sol.y[1, -1] > sol.y[0, -1] > T_A + 20     # the surface leads the core


def test_porous_rope():
    """The fill fraction of paper_3x3 (9 filaments of 0.15 mm at 75/75 deg in a 0.696 mm
    envelope: 9 r_f^2 / (a^2 sin^2 75 deg) = 0.4475); Rayleigh's conductivity tends to the
    fibre's at phi = 1 and lies between the series and parallel bounds; the mode-matched G_i
    makes the two-node fast time constant the slowest radial mode of the porous cylinder,
    rho c phi a^2 / (j_1^2 k), within 5 %."""
    p = presets.paper_3x3()
    a = rope_envelope_radius(p)
    phi = 9 * p.filament_radius**2 / (a**2 * math.sin(p.filament_angle)
                                      * math.sin(p.bundle_angle))
    assert thermal.fill_fraction(p) == pytest.approx(phi, rel=1e-12)
    assert thermal.fill_fraction(presets.monofilament()) == pytest.approx(1.0, rel=1e-12)
    k = thermal.porous_conductivity(p)
    from tcp_muscle.model import convection
    k_a, k_f = float(convection.air_properties(p.T_ref).conductivity), 0.25
    assert 1 / (phi / k_f + (1 - phi) / k_a) < k < phi * k_f + (1 - phi) * k_a
    assert thermal.porous_conductivity(presets.monofilament()) == pytest.approx(k_f, rel=1e-12)
    Gi = thermal.porous_internal_conductance(p)
    two = p.replace(thermal_nodes="two", internal_conductance=Gi)
    tau_mode = p.density * p.specific_heat * phi * a**2 / (3.8317059702075125**2 * k)
    assert thermal.time_constants(two)[1] == pytest.approx(tau_mode, rel=0.05)
    steady = thermal.porous_internal_conductance(p, match="steady")
    rope_length = p.coil_length / math.sin(p.coil_angle)
    assert steady == pytest.approx(8 * math.pi * k * rope_length, rel=1e-12)
    with pytest.raises(ValueError, match="match"):
        thermal.porous_internal_conductance(p, match="bogus")


# --------------------------------------------------------------------------------------------
# current drive: critical and safe currents
# --------------------------------------------------------------------------------------------


def test_critical_current_of_the_linear_loss():
    """I_crit = (G / (R_ref alpha_R))^(1/2) = 1.154 A for paper_3x3: below it the steady state
    T - T_a = I^2 R_ref (1 + alpha_R (T_a - T_ref)) / (G - I^2 R_ref alpha_R) solves the
    balance; above it the net heating I^2 R(T) - G (T - T_a) is positive at every T."""
    p = presets.paper_3x3()
    G = thermal.conductance(p)
    I_c = electrical.critical_current(p)
    assert I_c == pytest.approx(math.sqrt(G / (p.R_ref * p.alpha_R)), rel=1e-14)
    assert I_c == pytest.approx(1.154, abs=1e-3)
    Ta = p.T_ref
    for current in (0.5, 1.0, 1.15):
        rise = current**2 * p.R_ref / (G - current**2 * p.R_ref * p.alpha_R)
        P = electrical.power_from_current(p, current, Ta + rise)
        assert P == pytest.approx(G * rise, rel=1e-12)
        assert electrical.steady_current(p, Ta + rise, Ta) == pytest.approx(current, rel=1e-12)
    T = np.linspace(Ta, Ta + 1e4, 200)
    net = electrical.power_from_current(p, 1.16, T) - G * (T - Ta)
    assert np.all(net > 0)
    assert electrical.critical_current(p.replace(alpha_R=-1e-3)) == math.inf
    assert electrical.critical_current(_natural()) == math.inf


@pytest.mark.parametrize("loss", ["linear", "natural"])
def test_safe_current_reaches_the_material_limit(loss):
    """At the safe current the steady state of the current drive (solved here from the heat
    balance I^2 R(T) = P_steady(T)) is the material limit 453.15 K; the steady current rises
    with the temperature up to it (no fold below the limit)."""
    from scipy.optimize import brentq

    p = presets.paper_3x3(heat_loss_model=loss)
    I_s = electrical.safe_current(p)
    Ta = p.T_ref
    T_ss = brentq(lambda T: electrical.power_from_current(p, I_s, T)
                  - thermal.power_for_temperature(p, T, Ta), Ta + 1e-6, 453.15 + 1.0,
                  xtol=1e-10)
    assert T_ss == pytest.approx(453.15, abs=1e-6)
    Ts = np.linspace(Ta + 1, 453.15, 40)
    currents = [electrical.steady_current(p, float(T), Ta) for T in Ts]
    assert np.all(np.diff(currents) > 0)
    if loss == "linear":
        assert I_s < electrical.critical_current(p)
    with pytest.raises(ValueError, match="temperature_limit"):
        electrical.safe_current(p, temperature_limit=Ta - 1.0)

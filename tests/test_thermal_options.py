"""Thermal options of model/thermal.py: natural convection + radiation, two nodes.

Independent facts only: hand computations, textbook worked examples and tables, the closed
form of the two-node linear system, the one-node limit, energy conservation along integrated
trajectories, finite differences against CasADi's automatic derivatives.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from tcp_muscle.model import convection, presets, thermal
from tcp_muscle.model.parameters import rope_envelope_radius
from tcp_muscle.runtime.library_plant import LibraryPlant

T_AMB = 298.15
T_HOT = 393.15           # 120 degC
SIGMA = 5.670374419e-8

OPTIONS = [dict(heat_loss_model=m, thermal_nodes=n, orientation=o)
           for m in ("linear", "natural") for n in ("one", "two")
           for o in (("vertical", "horizontal") if m == "natural" else ("vertical",))]


def _id(kw):
    return "-".join(kw.values())


def _hand_area(p):
    return 2 * math.pi * rope_envelope_radius(p) * p.coil_length / math.sin(p.coil_angle)


# --------------------------------------------------------------------------------------------
# radiation and the correlation
# --------------------------------------------------------------------------------------------


def test_radiation_by_hand():
    """eps sigma A (T^4 - T_amb^4) at 120 degC over 25 degC, eps = 0.9: by hand
    393.15^4 = 2.38907e10, 298.15^4 = 7.90196e9 K^4, so q'' = 0.9 * 5.670374e-8 * 1.59888e10
    = 815.95 W/m^2."""
    p = presets.paper_3x3(heat_loss_model="natural", emissivity=0.9, radiation_view="none")
    A = _hand_area(p)
    assert thermal.radiation_loss(p, T_HOT, T_AMB) == pytest.approx(815.95 * A, rel=1e-4)
    # with the convection switched off (factor -> 0) the loss is the radiation alone
    q = thermal.heat_loss(p.replace(convection_factor=1e-12), T_HOT, T_AMB)
    assert q == pytest.approx(815.95 * A, rel=1e-4)
    # about a third of what convection at h = 30 W/(m^2 K) carries at 120 degC
    assert 0.25 < 815.95 / (30.0 * (T_HOT - T_AMB)) < 0.35
    assert thermal.radiation_loss(p.replace(emissivity=0.0), T_HOT, T_AMB) == 0.0


def test_air_properties_against_incropera_table_a4():
    """Incropera & DeWitt, Fundamentals of Heat and Mass Transfer, Table A.4 (air, 1 atm):
    300 K: nu 15.89e-6 m^2/s, k 26.3e-3 W/(m K), Pr 0.707; 350 K: 20.92e-6, 30.0e-3, 0.700;
    400 K: 26.41e-6, 33.8e-3, 0.690. The table's densities lie 1.3 % below the ideal gas at
    101325 Pa, hence 2.5 % on nu."""
    for T, nu, k, pr in ((300.0, 15.89e-6, 26.3e-3, 0.707), (350.0, 20.92e-6, 30.0e-3, 0.700),
                         (400.0, 26.41e-6, 33.8e-3, 0.690)):
        air = convection.air_properties(T)
        assert air.kinematic_viscosity == pytest.approx(nu, rel=0.025)
        assert air.conductivity == pytest.approx(k, rel=0.015)
        assert air.prandtl == pytest.approx(pr, rel=0.015)


def test_churchill_chu_against_worked_examples():
    """Incropera & DeWitt (6th ed.) Example 9.3, a horizontal steam pipe: Ra_D = 5.08e6,
    Pr = 0.697, Nu_D = 23.3 (Churchill-Chu, Eq. 9.34); Example 9.2, a vertical glass door:
    Ra_L = 1.813e9, Pr = 0.690, Nu_L = 147 (Churchill-Chu, Eq. 9.26)."""
    assert convection.nusselt_horizontal_cylinder(5.08e6, 0.697) == pytest.approx(23.3,
                                                                                 rel=0.01)
    assert convection.nusselt_vertical_plate(1.813e9, 0.690) == pytest.approx(147.0, rel=0.01)


def test_horizontal_cylinder_against_morgan_table():
    """Morgan (1975) tabulates Nu_D = C Ra_D^n for horizontal cylinders (C = 1.02, n = 0.148
    for 1e-2 < Ra < 1e2; 0.850, 0.188 for 1e2 < Ra < 1e4; 0.480, 0.250 for 1e4 < Ra < 1e7),
    an independent review of the data; Churchill-Chu lies within 10 % of it above Ra = 1e4 and
    within 20 % (below it) down to Ra = 1, the spread between the two correlations."""
    for Ra, C, n, tol in ((1.0, 1.02, 0.148, 0.2), (10.0, 1.02, 0.148, 0.2),
                          (1e3, 0.850, 0.188, 0.2), (1e5, 0.480, 0.250, 0.1),
                          (1e6, 0.480, 0.250, 0.1)):
        nu = convection.nusselt_horizontal_cylinder(Ra, 0.71)
        assert nu == pytest.approx(C * Ra**n, rel=tol)


def test_thin_cylinder_correction():
    """The correction tends to 1 for a thick cylinder (L/D -> 0) and, at the Prandtl number of
    air, its coefficients are Cebeci's (1974) B = 0.300, C = 0.909 (Pr = 0.72, as quoted by
    Popiel 2008)."""
    assert convection.thin_cylinder_factor(1e8, 1e-9) == pytest.approx(1.0, abs=1e-6)
    xi = 32**0.5 * 1e6**-0.25 * 50.0
    assert convection.thin_cylinder_factor(1e6, 50.0) - 1.0 == pytest.approx(
        0.300 * xi**0.909, rel=0.03)


def test_natural_convection_size_at_120C():
    """At 120 degC the correlations give h of the order of the default 25 W/(m^2 K) for this
    1.4 mm rope (thin-wire natural convection in air: 10-50 W/(m^2 K)), and h grows with dT."""
    for o in ("vertical", "horizontal"):
        p = presets.paper_3x3(heat_loss_model="natural", orientation=o)
        h = thermal.convection_coefficient(p, T_HOT, T_AMB)
        assert 10.0 < h < 50.0
        assert thermal.convection_coefficient(p, T_AMB + 20.0, T_AMB) < h
        assert thermal.convection_coefficient(p.replace(convection_factor=2.0), T_HOT,
                                              T_AMB) == pytest.approx(2 * h, rel=1e-14)


# --------------------------------------------------------------------------------------------
# two nodes against the closed form of the 2x2 linear system
# --------------------------------------------------------------------------------------------


def _modal_solution(A, det, x0, x_ss, t):
    """x(t) = x_ss + sum_k c_k v_k exp(lambda_k t) with the 2x2 eigenvalues from the
    quadratic formula (the slow one as det / fast, free of cancellation when stiff; ``det``
    by hand, G_i G / (C_c C_s)) and eigenvectors v = [A01, lambda - A00]."""
    tr = A[0, 0] + A[1, 1]
    fast = 0.5 * (tr - math.sqrt(tr * tr - 4 * det))
    lam = np.array([det / fast, fast])
    V = np.array([[A[0, 1], A[0, 1]], [lam[0] - A[0, 0], lam[1] - A[0, 0]]])
    c = np.linalg.solve(V, x0 - x_ss)
    return x_ss + V @ (c * np.exp(lam * t))


def _two_node_matrix(p):
    C = p.density * p.specific_heat * thermal.material_volume(p)
    Cc, Cs = p.core_fraction * C, (1 - p.core_fraction) * C
    G, Gi = p.h_conv * p.surface_factor * _hand_area(p), p.internal_conductance
    A = np.array([[-Gi / Cc, Gi / Cc], [Gi / Cs, -(Gi + G) / Cs]])
    return A, np.array([1 / Cc, 0.0]), np.array([0.0, G / Cs])


@pytest.mark.parametrize("fraction,Gi", [(0.5, 1.8), (0.2, 0.05), (0.8, 0.01)])
def test_two_node_linear_closed_form(fraction, Gi):
    p = presets.paper_3x3(thermal_nodes="two", core_fraction=fraction, internal_conductance=Gi)
    A, b, e = _two_node_matrix(p)
    P = 0.8
    x_ss = np.linalg.solve(A, -(b * P + e * T_AMB))
    np.testing.assert_allclose(thermal.steady_state(p, P, T_AMB), x_ss, rtol=1e-13)
    assert thermal.steady_temperature(p, P, T_AMB) == pytest.approx(x_ss[0], rel=1e-13)
    assert thermal.power_for_temperature(p, x_ss[0], T_AMB) == pytest.approx(P, rel=1e-12)
    taus = sorted(-1.0 / np.linalg.eigvals(A).real, reverse=True)
    np.testing.assert_allclose(thermal.time_constants(p), taus, rtol=1e-12)
    assert thermal.time_constant(p) == pytest.approx(taus[0], rel=1e-12)
    # the trajectory: x(t) = x_ss + expm(A t) (x0 - x_ss) against solve_ivp of state_rhs
    t = np.linspace(0.0, 3 * taus[0], 13)
    x0 = np.array([T_AMB, T_AMB])
    sol = solve_ivp(lambda _t, x: thermal.state_rhs(p, x, P, T_AMB), (0, t[-1]), x0,
                    t_eval=t, rtol=1e-11, atol=1e-11, method="LSODA")
    exact = np.array([x_ss + expm(A * ti) @ (x0 - x_ss) for ti in t]).T
    np.testing.assert_allclose(sol.y, exact, rtol=0, atol=1e-7 * (x_ss[0] - T_AMB))


def test_two_node_limit_is_the_one_node_model():
    """G_i -> inf: the core follows the one-node model (steady state, dominant time constant,
    trajectory) to 1e-9; the fast time constant vanishes."""
    one = presets.paper_3x3()
    two = one.replace(thermal_nodes="two", internal_conductance=1e9)
    P = 1.3
    assert thermal.steady_temperature(two, P, T_AMB) == pytest.approx(
        thermal.steady_temperature(one, P, T_AMB), rel=1e-9)
    assert thermal.time_constant(two) == pytest.approx(thermal.time_constant(one), rel=1e-9)
    assert thermal.time_constants(two)[1] < 1e-9 * thermal.time_constant(one)
    assert thermal.conductance(two) == pytest.approx(thermal.conductance(one), rel=1e-9)
    A, b, e = _two_node_matrix(two)
    x_ss = np.array(thermal.steady_state(two, P, T_AMB))
    tau, T_inf = thermal.time_constant(one), thermal.steady_temperature(one, P, T_AMB)
    for t in (0.5, 3.0, 10.0, 40.0):
        C = thermal.heat_capacity(two)
        det = two.internal_conductance * thermal.conductance(one) / (0.25 * C * C)
        core = _modal_solution(A, det, np.array([T_AMB, T_AMB]), x_ss, t)[0]
        old = T_inf + (T_AMB - T_inf) * math.exp(-t / tau)
        assert core == pytest.approx(old, rel=1e-9)
    # the natural option has the same limit
    nat1 = one.replace(heat_loss_model="natural")
    nat2 = nat1.replace(thermal_nodes="two", internal_conductance=1e9)
    assert thermal.steady_temperature(nat2, P, T_AMB) == pytest.approx(
        thermal.steady_temperature(nat1, P, T_AMB), rel=1e-9)
    assert thermal.time_constant(nat2) == pytest.approx(thermal.time_constant(nat1), rel=1e-7)


# --------------------------------------------------------------------------------------------
# every option: energy balance, steady state, derivatives
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kw", OPTIONS, ids=_id)
def test_energy_balance(kw):
    """int P dt = sum_i C_i (x_i(t) - x_i(0)) + int Q dt along a trajectory with a varying
    power (the loss integral is carried as an extra state)."""
    p = presets.paper_3x3(**kw)
    n = thermal.n_states(p)
    caps = np.array(thermal.node_capacities(p))
    assert caps.sum() == pytest.approx(thermal.heat_capacity(p), rel=1e-14)

    def power(t):
        return 0.6 * (1.0 + math.sin(0.3 * t))

    def rhs(t, y):
        dx = thermal.state_rhs(p, y[:n], power(t), T_AMB)
        return [*dx, thermal.heat_loss(p, y[n - 1], T_AMB)]

    t_end = 60.0
    sol = solve_ivp(rhs, (0, t_end), [*thermal.initial_state(p, T_AMB), 0.0], rtol=1e-11,
                    atol=1e-11, method="LSODA")
    assert sol.success
    energy_in = 0.6 * (t_end + (1.0 - math.cos(0.3 * t_end)) / 0.3)
    stored = float(caps @ (sol.y[:n, -1] - T_AMB))
    assert stored + sol.y[n, -1] == pytest.approx(energy_in, rel=1e-8)
    assert sol.y[n, -1] > 0.1 * energy_in        # the loss is not negligible on this run


@pytest.mark.parametrize("kw", OPTIONS, ids=_id)
def test_steady_state_is_a_rest_point_and_inverts(kw):
    p = presets.paper_3x3(**kw)
    for P in (0.0, 0.4, 2.0):
        x = thermal.steady_state(p, P, T_AMB)
        assert len(x) == thermal.n_states(p)
        C = thermal.heat_capacity(p)
        assert max(abs(v) for v in thermal.state_rhs(p, list(x), P, T_AMB)) * C < 1e-10
        assert thermal.power_for_temperature(p, x[0], T_AMB) == pytest.approx(P, abs=1e-12)
        assert thermal.steady_temperature(p, P, T_AMB) == x[0]
    Ps = np.array([0.3, 0.9])
    np.testing.assert_allclose(thermal.steady_temperature(p, Ps, T_AMB),
                               [thermal.steady_temperature(p, float(v), T_AMB) for v in Ps],
                               rtol=1e-14)


@pytest.mark.parametrize("kw", OPTIONS, ids=_id)
def test_time_constants_and_tangent_against_finite_differences(kw):
    """The time constants are -1/eigenvalues of the finite-difference Jacobian of state_rhs at
    the steady state; conductance_at is the finite-difference slope of power_for_temperature."""
    p = presets.paper_3x3(**kw)
    T_core = T_AMB + thermal.OPERATING_RISE
    P = thermal.power_for_temperature(p, T_core, T_AMB)
    x = np.array(thermal.steady_state(p, P, T_AMB))
    n, d = len(x), 1e-4
    J = np.zeros((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = d
        J[:, j] = (np.array(thermal.state_rhs(p, x + e, P, T_AMB))
                   - np.array(thermal.state_rhs(p, x - e, P, T_AMB))) / (2 * d)
    taus = sorted(-1.0 / np.linalg.eigvals(J).real, reverse=True)
    np.testing.assert_allclose(thermal.time_constants(p), taus, rtol=1e-6)
    slope = (thermal.power_for_temperature(p, T_core + d, T_AMB)
             - thermal.power_for_temperature(p, T_core - d, T_AMB)) / (2 * d)
    assert thermal.conductance_at(p, T_core, T_AMB) == pytest.approx(slope, rel=1e-6)
    assert thermal.conductance(p) == pytest.approx(P / (T_core - T_AMB), rel=1e-12)


@pytest.mark.parametrize("orientation", ["vertical", "horizontal"])
@pytest.mark.parametrize("sym", [ca.SX, ca.MX], ids=["SX", "MX"])
def test_heat_loss_derivative_casadi_vs_finite_difference(orientation, sym):
    """CasADi's automatic derivative of the natural heat loss equals central differences,
    also at dT = 0, where the smooth magnitude keeps it finite."""
    p = presets.paper_3x3(heat_loss_model="natural", orientation=orientation)
    T, Ta = sym.sym("T"), sym.sym("Ta")
    q = thermal.heat_loss(p, T, Ta)
    f = ca.Function("dq", [T, Ta], [q, ca.jacobian(q, T), ca.jacobian(q, Ta)])
    for Ts in (T_AMB - 5.0, T_AMB, T_AMB + 0.05, T_AMB + 30.0, T_HOT, 450.0):
        val, dT, dTa = (float(v) for v in f(Ts, T_AMB))
        assert val == pytest.approx(thermal.heat_loss(p, Ts, T_AMB), rel=1e-12, abs=1e-15)
        h = 1e-4
        fd = (thermal.heat_loss(p, Ts + h, T_AMB) - thermal.heat_loss(p, Ts - h, T_AMB)) / (2 * h)
        fd_a = (thermal.heat_loss(p, Ts, T_AMB + h) - thermal.heat_loss(p, Ts, T_AMB - h)) / (
            2 * h)
        assert math.isfinite(dT) and dT == pytest.approx(fd, rel=1e-6)
        assert dTa == pytest.approx(fd_a, rel=1e-6)


@pytest.mark.parametrize("kw", OPTIONS, ids=_id)
def test_state_rhs_on_casadi_symbols(kw):
    p = presets.paper_3x3(**kw)
    n = thermal.n_states(p)
    x, P = ca.SX.sym("x", n), ca.SX.sym("P")
    r = ca.vertcat(*thermal.state_rhs(p, [x[i] for i in range(n)], P, T_AMB))
    f = ca.Function("f", [x, P], [r, ca.jacobian(r, x)])
    x0 = [T_HOT - 3.0 * i for i in range(n)]
    rv, Jv = f(x0, 0.7)
    np.testing.assert_allclose(np.array(rv).ravel(), thermal.state_rhs(p, x0, 0.7, T_AMB),
                               rtol=1e-13)
    assert np.all(np.isfinite(np.array(Jv)))


# --------------------------------------------------------------------------------------------
# parameters, defaults and the library plant
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name,value,fragment", [
    ("heat_loss_model", "cubic", "'linear', 'natural'"),
    ("orientation", "diagonal", "'vertical', 'horizontal'"),
    ("thermal_nodes", "three", "'one', 'two'"),
    ("emissivity", 1.2, "[0, 1]"),
    ("convection_factor", 0.0, "(0, 100]"),
    ("core_fraction", 1.0, "(0, 1)"),
    ("internal_conductance", -1.0, "(0, 1e+12)"),
    ("internal_conductance", math.inf, "(0, 1e+12)"),
])
def test_bad_thermal_parameters_are_refused(name, value, fragment):
    with pytest.raises(ValueError) as exc:
        presets.paper_3x3(**{name: value})
    msg = str(exc.value)
    assert f"'{name}'" in msg and repr(value) in msg and fragment in msg, msg


def test_thermal_rhs_refuses_two_nodes():
    with pytest.raises(ValueError, match="thermal_nodes"):
        thermal.thermal_rhs(presets.paper_3x3(thermal_nodes="two"), 300.0, 0.1, T_AMB)


def test_default_is_the_linear_one_node_model():
    """The defaults reproduce h A_s (T - T_amb) and C / (h A_s) computed by hand."""
    p = presets.paper_3x3()
    assert (p.heat_loss_model, p.thermal_nodes) == ("linear", "one")
    G = p.h_conv * p.surface_factor * _hand_area(p)
    assert thermal.n_states(p) == 1 and thermal.initial_state(p, 310.0) == [310.0]
    assert thermal.heat_loss(p, T_HOT, T_AMB) == pytest.approx(G * (T_HOT - T_AMB), rel=1e-14)
    assert thermal.conductance_at(p, T_HOT, T_AMB) == thermal.conductance(p)
    assert thermal.time_constants(p) == (thermal.time_constant(p),)
    assert thermal.state_rhs(p, [T_HOT], 0.5, T_AMB) == [
        thermal.thermal_rhs(p, T_HOT, 0.5, T_AMB)]


def test_library_plant_two_nodes_against_closed_form():
    p = presets.paper_3x3(thermal_nodes="two", internal_conductance=0.02, core_fraction=0.3)
    plant = LibraryPlant(p, {"T": T_AMB, "P_heat": 1.0},
                         outputs=("length", "T", "T_surface"))
    A, b, e = _two_node_matrix(p)
    x_ss = np.array(thermal.steady_state(p, 1.0, T_AMB))
    m = plant.measure()
    assert m["T"] == m["T_surface"] == T_AMB
    for _ in range(5):
        m = plant.step(2.0)
    exact = x_ss + expm(A * 10.0) @ (np.array([T_AMB, T_AMB]) - x_ss)
    assert m["T"] == pytest.approx(exact[0], abs=1e-6)
    assert m["T_surface"] == pytest.approx(exact[1], abs=1e-6)
    assert m["T"] > m["T_surface"] + 1.0           # heated core above the cooled surface
    assert plant.read("T_surface")["T_surface"] == m["T_surface"]
    with pytest.raises(ValueError, match="T_surface"):
        LibraryPlant(presets.paper_3x3()).read("T_surface")


def test_library_plant_natural_reaches_the_steady_state():
    p = presets.paper_3x3(heat_loss_model="natural")
    P = thermal.power_for_temperature(p, T_HOT, T_AMB)
    plant = LibraryPlant(p, {"T": T_AMB, "P_heat": P})
    for _ in range(12):
        m = plant.step(10 * thermal.time_constant(p) / 12 * 1.2)
    assert m["T"] == pytest.approx(T_HOT, abs=1e-3)


def _textbook_natural_loss(p, T, Ta):
    """The natural heat loss written plainly with math.pow, as the literature prints it
    (White's Sutherland laws, Churchill & Chu 1975, Popiel et al. 2007, grey-body radiation)."""
    dT = math.pow((T - Ta) ** 2 + thermal.DT_SMOOTH ** 2, 0.5)
    Tf = 0.5 * (T + Ta)
    mu = 1.716e-5 * math.pow(Tf / 273.0, 1.5) * (273.0 + 111.0) / (Tf + 111.0)
    k = 0.0241 * math.pow(Tf / 273.0, 1.5) * (273.0 + 194.0) / (Tf + 194.0)
    nu = mu / (101325.0 / (287.05 * Tf))
    Pr = mu * 1007.0 / k
    D, L = 2.0 * rope_envelope_radius(p), p.coil_length
    if p.orientation == "horizontal":
        Ra = 9.80665 * dT * math.pow(D, 3) / (Tf * nu * nu) * Pr
        Nu = math.pow(0.60 + 0.387 * math.pow(Ra, 1 / 6)
                      / math.pow(1 + math.pow(0.559 / Pr, 9 / 16), 8 / 27), 2)
        h = Nu * k / D
    else:
        Gr = 9.80665 * dT * math.pow(L, 3) / (Tf * nu * nu)
        Nu = math.pow(0.825 + 0.387 * math.pow(Gr * Pr, 1 / 6)
                      / math.pow(1 + math.pow(0.492 / Pr, 9 / 16), 8 / 27), 2)
        B = 0.0571322 + 0.20305 * math.pow(0.71, -0.43)
        C = (0.9165 - 0.0043 * math.pow(0.71, 0.5) + 0.01333 * math.log(0.71)
             + 0.0004809 / 0.71)
        xi = math.pow(32.0, 0.5) * math.pow(Gr, -0.25) * L / D
        h = Nu * (1 + B * math.pow(xi, C)) * k / L
    area = _hand_area(p)
    return (p.convection_factor * h * area * (T - Ta)
            + p.emissivity * SIGMA * area * (math.pow(T, 4) - math.pow(Ta, 4)))


@pytest.mark.parametrize("orientation", ["vertical", "horizontal"])
def test_natural_loss_equals_textbook_form(orientation):
    """The library's natural heat loss (written for few library calls in generated C) is the
    textbook correlation to rounding, over 250-450 K, below and above ambient."""
    p = presets.paper_3x3(heat_loss_model="natural", orientation=orientation,
                          convection_geometry="rope", radiation_view="none")
    for T in np.linspace(250.0, 450.0, 41):
        ref = _textbook_natural_loss(p, float(T), T_AMB)
        got = thermal.heat_loss(p, float(T), T_AMB)
        assert got == pytest.approx(ref, rel=1e-12, abs=1e-300), T


def test_churchill_chu_equal_textbook_form_over_the_range():
    """Both Churchill-Chu correlations equal their printed form, math.pow throughout, from
    Ra = 1e-40 to the stated limit 1e12 and far beyond (1e60): the library's form (one
    exponential of logarithms) is finite for every Ra > 0."""
    for Ra in np.logspace(-40.0, 60.0, 101):
        for Pr in (0.68, 0.71, 0.75):
            plate = math.pow(0.825 + 0.387 * math.pow(Ra, 1 / 6)
                             / math.pow(1 + math.pow(0.492 / Pr, 9 / 16), 8 / 27), 2)
            cyl = math.pow(0.60 + 0.387 * math.pow(Ra, 1 / 6)
                           / math.pow(1 + math.pow(0.559 / Pr, 9 / 16), 8 / 27), 2)
            assert convection.nusselt_vertical_plate(Ra, Pr) == pytest.approx(plate, rel=1e-13)
            assert convection.nusselt_horizontal_cylinder(Ra, Pr) == pytest.approx(cyl, rel=1e-13)


def _sutherland_air(T):
    """mu [Pa s], k [W/(m K)] and nu [m^2/s] of air at T [K] as White (2006) prints them:
    Sutherland's laws with math.pow, ideal-gas density at 101325 Pa."""
    t15 = math.pow(T / 273.0, 1.5)
    mu = 1.716e-5 * t15 * (273.0 + 111.0) / (T + 111.0)
    k = 0.0241 * t15 * (273.0 + 194.0) / (T + 194.0)
    return mu, k, mu / (101325.0 / (287.05 * T))


def test_prandtl_and_grashof_equal_their_definitions():
    """Pr and Gr, evaluated as rational functions of the film temperature (the Sutherland
    factors t^1.5 cancel), equal mu c_p / k and g beta dT L^3 / nu^2 (beta = 1/T) of the
    printed laws over their whole range of validity, 160-2000 K."""
    for T in np.linspace(160.0, 2000.0, 47):
        mu, k, nu = _sutherland_air(float(T))
        assert convection.prandtl_number(T) == pytest.approx(mu * 1007.0 / k, rel=1e-14)
        assert convection.air_properties(T).prandtl == pytest.approx(mu * 1007.0 / k,
                                                                     rel=1e-14)
        assert convection.air_properties(T).kinematic_viscosity == pytest.approx(nu, rel=1e-14)
        for dT in (1e-3, 1.0, 100.0):
            for L in (1e-4, 0.1, 10.0):
                Gr = 9.80665 * dT * math.pow(L, 3) / (T * nu * nu)
                assert convection.grashof(dT, T, L) == pytest.approx(Gr, rel=1e-13)


def test_thin_cylinder_factor_equals_popiel_form():
    """The thin-cylinder factor, evaluated as (32^0.5 L/D)^C exp(-(C/4) ln Gr), is Popiel's
    1 + B xi^C, xi = 32^0.5 Gr^-0.25 L/D, with math.pow, over Gr 1e-4-1e14 and L/D 1e-3-1e4."""
    B = 0.0571322 + 0.20305 * math.pow(0.71, -0.43)
    C = 0.9165 - 0.0043 * math.pow(0.71, 0.5) + 0.01333 * math.log(0.71) + 0.0004809 / 0.71
    for Gr in np.logspace(-4.0, 14.0, 37):
        for lod in (1e-3, 1.0, 71.4, 1e4):
            xi = math.pow(32.0, 0.5) * math.pow(Gr, -0.25) * lod
            assert convection.thin_cylinder_factor(Gr, lod) == pytest.approx(
                1.0 + B * math.pow(xi, C), rel=1e-13)


def _printed_prandtl_factor(Pr, c):
    """Pr^(1/6) [1 + (c/Pr)^(9/16)]^(-8/27), the Prandtl dependence of Churchill-Chu's
    Ra^(1/6) / [1 + (c/Pr)^(9/16)]^(8/27) at fixed Gr = Ra/Pr, with math.pow."""
    return math.pow(Pr, 1 / 6) * math.pow(1 + math.pow(c / Pr, 9 / 16), -8 / 27)


@pytest.mark.parametrize("c", [0.492, 0.559])
def test_prandtl_factor_against_printed_form(c):
    """The Pade form of the Churchill-Chu Prandtl factor is the printed power form of the
    Sutherland Pr (White's laws as printed) within its stated bounds: 1.4e-15 relative (here
    3e-15, the reference's own rounding included) over 150-5000 K, 1.1e-11 down to 1 K."""
    for lo, hi, rel in ((150.0, 5000.0, 3e-15), (1.0, 150.0, 1.1e-11)):
        for Tf in np.linspace(lo, hi, 97):
            mu, k, _ = _sutherland_air(float(Tf))
            ref = _printed_prandtl_factor(mu * 1007.0 / k, c)
            assert convection.prandtl_factor(float(Tf), c) == pytest.approx(ref, rel=rel), Tf


def test_prandtl_factor_of_another_constant_is_refused():
    with pytest.raises(ValueError, match=r"c = 0.5 .*allowed: 0.492 .*0.559"):
        convection.prandtl_factor(350.0, 0.5)


@pytest.mark.parametrize("c", [0.492, 0.559])
def test_prandtl_factor_series_sums_to_the_printed_form(c):
    """The Taylor series the Pade approximant is built from sums, inside its radius of
    convergence |z| < 1 (Pr = S / (1 - z), S = Pr as z -> 0, i.e. T -> infinity), to the printed
    factor: 25 terms at |z| = 0.2 leave a truncation far below 1e-13."""
    S = 1007.0 * 1.716e-5 * (273.0 + 111.0) / (0.0241 * (273.0 + 194.0))
    a = convection.prandtl_factor_series(c, 24)
    for z in (-0.2, -0.05, 0.05, 0.2):
        got = float(np.polynomial.polynomial.polyval(z, a))
        assert got == pytest.approx(_printed_prandtl_factor(S / (1 - z), c), rel=1e-13), z


@pytest.mark.parametrize("kw", [dict(thermal_nodes=n, orientation=o) for n in ("one", "two")
                                for o in ("vertical", "horizontal")], ids=_id)
def test_natural_rates_are_the_heat_balance(kw):
    """The natural option's rates (the 1/C multiplied into the correlation) equal the heat
    balance (P - Q) / C and (G_i (T_c - T_s) - Q(T_s)) / C_s of :func:`thermal.heat_loss`
    to rounding, heating and cooling."""
    p = presets.paper_3x3(heat_loss_model="natural", **kw)
    for T, P in ((T_HOT, 0.5), (T_AMB + 3.0, 0.0), (280.0, 1.2)):
        if kw["thermal_nodes"] == "one":
            ref = [(P - thermal.heat_loss(p, T, T_AMB)) / thermal.heat_capacity(p)]
            got = thermal.state_rhs(p, [T], P, T_AMB)
        else:
            Ts = T - 0.7
            Cc, Cs = thermal.node_capacities(p)
            q = p.internal_conductance * (T - Ts)
            ref = [(P - q) / Cc, (q - thermal.heat_loss(p, Ts, T_AMB)) / Cs]
            got = thermal.state_rhs(p, [T, Ts], P, T_AMB)
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("orientation", ["vertical", "horizontal"])
def test_natural_loss_on_arrays_and_complex_step(orientation):
    """The heat loss evaluates elementwise on arrays (equal to the float evaluation) and its
    complex-step slope (the Python core's partials) equals central differences."""
    p = presets.paper_3x3(heat_loss_model="natural", orientation=orientation)
    Ts = np.linspace(250.0, 450.0, 9)
    np.testing.assert_allclose(thermal.heat_loss(p, Ts, T_AMB),
                               [thermal.heat_loss(p, float(T), T_AMB) for T in Ts], rtol=1e-15)
    for T in (260.0, T_AMB + 0.05, T_HOT):
        dT, dTa = thermal.heat_loss_partials(p, T, T_AMB)
        h = 1e-4
        fd = (thermal.heat_loss(p, T + h, T_AMB) - thermal.heat_loss(p, T - h, T_AMB)) / (2 * h)
        fd_a = (thermal.heat_loss(p, T, T_AMB + h) - thermal.heat_loss(p, T, T_AMB - h)) / (
            2 * h)
        assert dT == pytest.approx(fd, rel=1e-6)
        assert dTa == pytest.approx(fd_a, rel=1e-6)

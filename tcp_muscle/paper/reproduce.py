# ruff: noqa: E501  (the report tables below are Markdown rows, kept one per line)
"""Reproduction of the paper's Sec. 5 claims (Figs. 12-24 and the conclusions) with the library.

``run(out_dir, quick=False)`` regenerates the analogues of Figs. 12-24 as PNG files (the paper's
claimed values marked on each) and writes ``out_dir/reproduction.md``: one row per headline
claim with the paper's value, the model's value, their ratio, a verdict and the reason, plus a
sensitivity table for the inputs the paper does not state.

Nothing here is tuned to a claim. Every input the paper leaves open takes the documented
default of :func:`tcp_muscle.model.presets.paper_3x3` (or ``monofilament``), and the claims that
depend on it get a sensitivity row (+-20 % of that input, both bending closures, the rope's
extension-twist coupling).

Conventions (written into the report):

* Load 100 g (0.981 N) for Figs. 15-24 (the paper does not state it); heating from
  T_ref = 298.15 K to 393.15 K (120 degC). Fig. 12 uses its own loads and the 35-120 degC cycle.
* When filament radius, n or m change, the rope envelope radius ``a`` changes; the coil radius
  follows it at the Sec. 4.2 FEM spring index ``R_c0 = presets.FEM_SPRING_INDEX * a``.
* "eta = -1" (heterochiral) is ``eta_f = -1, eta_b = +1``: the filament-in-bundle helix of the
  opposite hand to the bundle-in-rope helix (flipping both is a mirror image).
* Compared metrics: the consistent ones of :func:`actuation_metrics` (actuation strain =
  stroke / cold loaded length; effective stiffness = (dF/dL) L / A_r; actuation stress = blocked
  force rise / A_r) and ``W = sigma * eps`` (the paper's Eq. 59 evaluated with them). The
  paper-literal Eqs. 59-62 values are reported beside them.

Verdict rule: *reproduced* = the model value is within +-25 % of the paper's (ratio in
[0.75, 1.25]) and every trend the claim states holds; *qualitative trend only* = the trend and
sign hold but the magnitude is outside +-25 %; *not reproduced* = a stated trend or the sign
fails, or the model cannot evaluate the claim. Pure trend claims (no number) are reproduced
when the trend holds. "Nearly equal" claims use a +-10 % band.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from tcp_muscle.model import presets
from tcp_muscle.model.coil import coil_equilibrium, coil_equilibrium_batch
from tcp_muscle.model.errors import CoilContactError, ConvergenceError, OverloadError
from tcp_muscle.model.hierarchy import rope_response
from tcp_muscle.model.metrics import actuation_metrics
from tcp_muscle.model.parameters import Params, rope_envelope_radius
from tcp_muscle.model.section import rope_thermal_strains, section_constants

DEG = math.pi / 180.0
T_REF = 298.15
T_HOT = 393.15
LOAD = 0.1 * 9.80665           # 100 g [N]
LOAD_10G = 0.01 * 9.80665      # 10 g [N]
T_CYCLE_LO, T_CYCLE_HI = 308.15, 393.15   # Fig. 12: 35-120 degC
TOL = 0.25
TOL_EQUAL = 0.10
PHYSICAL = (OverloadError, CoilContactError, ConvergenceError)

VERDICTS = ("reproduced", "qualitative trend only", "not reproduced")


# ---------------------------------------------------------------------------------------------
# Inputs the paper does not state: one variant object, varied for the sensitivity table
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Variant:
    """The unstated inputs. Scales multiply the preset's value (coil radius: the spring index)."""

    spring_index: float = presets.FEM_SPRING_INDEX
    bias_scale: float = 1.0
    coil_angle_scale: float = 1.0
    load_scale: float = 1.0
    bending: str = "solid"
    rope_coupling: bool = False
    label: str = "baseline"


BASE = Variant()


def sensitivity_variants() -> list[Variant]:
    k = presets.FEM_SPRING_INDEX
    return [BASE,
            Variant(spring_index=0.8 * k, label="R_c0 -20%"),
            Variant(spring_index=1.2 * k, label="R_c0 +20%"),
            Variant(bias_scale=0.8, label="bias -20%"),
            Variant(bias_scale=1.2, label="bias +20%"),
            Variant(coil_angle_scale=0.8, label="theta_c0 -20%"),
            Variant(coil_angle_scale=1.2, label="theta_c0 +20%"),
            Variant(load_scale=0.8, label="load -20%"),
            Variant(load_scale=1.2, label="load +20%"),
            Variant(bending="wire_rope", label="bending=wire_rope"),
            Variant(rope_coupling=True, label="rope_coupling"),
            ]


def build(v: Variant = BASE, base: Callable[..., Params] = presets.paper_3x3,
          **geometry) -> Params:
    """The preset ``base`` with ``geometry`` changes and the variant's unstated inputs.

    The coil radius is ``v.spring_index`` times the rope envelope radius of the final geometry.
    """
    p0 = base()
    p = p0.replace(coil_radius=0.9, bending=v.bending, rope_coupling=v.rope_coupling,
                   bias_angle=p0.bias_angle * v.bias_scale,
                   coil_angle=p0.coil_angle * v.coil_angle_scale, **geometry)
    return p.replace(coil_radius=v.spring_index * rope_envelope_radius(p))


def heterochiral(eta: int) -> dict:
    """Handedness changes for the paper's chirality index eta (see the module notes)."""
    return dict(eta_f=1, eta_b=1) if eta == 1 else dict(eta_f=-1, eta_b=1)


# ---------------------------------------------------------------------------------------------
# One evaluation point
# ---------------------------------------------------------------------------------------------


@dataclass
class Point:
    """Metrics of one heating from T_cold to T_hot at one load. ``None`` = not evaluable."""

    strain: float | None = None      # consistent actuation strain [1]
    stiffness: float | None = None   # consistent effective stiffness [Pa]
    torque: float | None = None      # M_T^{r-c} at T_hot [N m]
    bending: float | None = None     # M_B^{r-c} at T_hot [N m]
    stress: float | None = None      # consistent blocked actuation stress [Pa]
    W: float | None = None           # stress * strain (Eq. 59 with consistent inputs) [Pa]
    energy_iso: float | None = None  # isotonic work per rope volume [Pa]
    eps61: float | None = None
    E62: float | None = None
    s60: float | None = None
    W59: float | None = None
    errors: list = field(default_factory=list)


def _err(e: Exception) -> str:
    return f"{type(e).__name__}: {str(e).split(';')[0]}"


def evaluate(p: Params, load: float, T_hot: float = T_HOT, T_cold: float = T_REF) -> Point:
    """Isotonic metrics (coil_equilibrium) and, when they solve, the actuation_metrics ones."""
    pt = Point()
    area = section_constants(p).area
    try:
        cold = coil_equilibrium(p, T_cold, load)
        pt.stiffness = cold.stiffness * cold.length / area
    except PHYSICAL as e:
        pt.errors.append(f"cold: {_err(e)}")
        return pt
    try:
        hot = coil_equilibrium(p, T_hot, load, guess=cold)
        pt.strain = (cold.length - hot.length) / cold.length
        pt.torque, pt.bending = hot.recovery_torque, hot.bending_moment
    except PHYSICAL as e:
        pt.errors.append(f"hot: {_err(e)}")
        return pt
    try:
        m = actuation_metrics(p, T_hot, load, T_cold=T_cold)
        pt.stress, pt.energy_iso = m.actuation_stress, m.energy_density
        pt.W = m.actuation_stress * m.actuation_strain
        pt.eps61, pt.E62, pt.s60, pt.W59 = (m.strain_eq61, m.stiffness_eq62, m.stress_eq60,
                                            m.energy_eq59)
    except PHYSICAL as e:
        pt.errors.append(f"blocked: {_err(e)}")
    return pt


def _arr(points, name, scale=1.0):
    return np.array([np.nan if getattr(q, name) is None else getattr(q, name) * scale
                     for q in points])


def _failures(points) -> str:
    bad = [q.errors[0] for q in points if q.errors]
    if not bad:
        return ""
    kinds = sorted({b.split(":")[0] + ":" + b.split(":")[1] for b in bad})
    return f"{len(bad)}/{len(points)} sweep points failed ({'; '.join(kinds)}): gaps in the curve"


# ---------------------------------------------------------------------------------------------
# Rows and verdicts
# ---------------------------------------------------------------------------------------------


@dataclass
class Row:
    fig: str
    claim: str
    paper: float | None       # numeric claim in display units, None for a pure trend claim
    paper_text: str
    model: float | None       # display units
    unit: str
    verdict: str
    reason: str
    literal: str = ""         # paper-literal Eqs. 59-62 value, when relevant

    @property
    def ratio(self) -> float | None:
        if self.paper is None or self.model is None or self.paper == 0 or not np.isfinite(
                self.model):
            return None
        return self.model / self.paper


def judge(paper: float | None, model: float | None, trend: bool | None = None,
          tol: float = TOL) -> str:
    """The verdict rule of the module docstring."""
    if model is None or not np.isfinite(model):
        return "not reproduced"
    if trend is False:
        return "not reproduced"
    if paper is None:
        return "reproduced" if trend else "not reproduced"
    r = model / paper
    if r <= 0:
        return "not reproduced"
    return "reproduced" if abs(r - 1.0) <= tol else "qualitative trend only"


def row(fig, claim, paper, model, unit, reason, trend=None, tol=TOL, paper_text=None,
        literal="") -> Row:
    m = None if model is None or not np.isfinite(model) else float(model)
    return Row(fig, claim, paper, paper_text if paper_text is not None else f"{paper:g}", m,
               unit, judge(paper, m, trend, tol), reason, literal)


def _nanmax(a):
    a = np.asarray(a, float)
    return float(np.nanmax(a)) if np.any(np.isfinite(a)) else float("nan")


def _nanmin(a):
    a = np.asarray(a, float)
    return float(np.nanmin(a)) if np.any(np.isfinite(a)) else float("nan")


def _monotone(y, sign: int) -> bool:
    y = np.asarray(y, float)
    y = y[np.isfinite(y)]
    if y.size < 2:
        return False
    d = np.diff(y)
    return bool(np.all(sign * d > -1e-12 * np.max(np.abs(y))))


def _fmt(x, unit=""):
    if x is None or not np.isfinite(x):
        return "n/a"
    return f"{x:.3g}"


# ---------------------------------------------------------------------------------------------
# Context: grids, progress, plotting
# ---------------------------------------------------------------------------------------------


class Context:
    def __init__(self, out_dir: str, quick: bool, progress: bool = True):
        self.out = out_dir
        self.quick = quick
        self.progress = progress
        self.figures: list[str] = []
        self.notes: dict[str, str] = {}

    def grid(self, lo, hi, n_full, n_quick):
        return np.linspace(lo, hi, n_quick if self.quick else n_full)

    def bar(self, iterable, desc):
        if not self.progress:
            return iterable
        from tqdm import tqdm

        return tqdm(iterable, desc=desc, file=sys.stderr, leave=False)

    def sweep(self, params, load, desc, T_hot=T_HOT, T_cold=T_REF):
        out = []
        for p in self.bar(params, desc):
            out.append(evaluate(p, load, T_hot, T_cold))
        return out

    def save(self, fig, name):
        path = os.path.join(self.out, name)
        fig.tight_layout()
        fig.savefig(path, dpi=70 if self.quick else 90)
        import matplotlib.pyplot as plt

        plt.close(fig)
        self.figures.append(name)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _mark(ax, x, y, text):
    ax.plot([x], [y], marker="*", ms=13, color="gold", mec="k", zorder=5, ls="none")
    ax.annotate(f"paper: {text}", (x, y), textcoords="offset points", xytext=(6, 6),
                fontsize=7, color="k")


def _hline(ax, y, text):
    ax.axhline(y, color="gold", ls="--", lw=1.2)
    ax.annotate(f"paper: {text}", (0.02, y), xycoords=("axes fraction", "data"), fontsize=7,
                xytext=(0, 3), textcoords="offset points")


# ---------------------------------------------------------------------------------------------
# Fig. 12: experiments
# ---------------------------------------------------------------------------------------------


def twoply_straight_contraction(v: Variant = BASE, T_cold=T_CYCLE_LO, T_hot=T_CYCLE_HI):
    """Stand-in for the uncoiled 2-ply helix (not in the model): the free axial thermal
    contraction of a straight twisted fibre (the monofilament preset's section, bias 30 deg),
    with no coil amplification and no ply untwisting."""
    p = build(v, presets.monofilament)
    c = section_constants(p)
    e0 = rope_thermal_strains(c, T_cold)[0]
    e1 = rope_thermal_strains(c, T_hot)[0]
    return -(e1 - e0) / (1.0 + e0)


def hier_2ply(v: Variant = BASE) -> Params:
    """Fig. 12d stand-in: a 2-bundle coil, 2 x 2 of 0.15 mm filaments (the hierarchy needs
    m >= 2), the paper_3x3 angles and unstated inputs."""
    return build(v, n_bundles=2, m_filaments=2)


def _last_solved(p: Params, load: float, T_cold=T_CYCLE_LO, T_hot=T_CYCLE_HI) -> str:
    """When the hot state fails: the contraction at the hottest temperature that solves."""
    try:
        coil_equilibrium(p, T_hot, load)
        return ""
    except PHYSICAL:
        pass
    try:
        cold = coil_equilibrium(p, T_cold, load)
    except PHYSICAL as e:
        return f" (cold state fails too: {_err(e)})"
    g, last = cold, None
    for t in np.linspace(T_cold, T_hot, 86):
        try:
            g = coil_equilibrium(p, float(t), load, guess=g)
            last = (t, (cold.length - g.length) / cold.length)
        except PHYSICAL:
            break
    if last is None:
        return ""
    return (f"; before the failure the contraction reaches {100 * last[1]:.3g} % at "
            f"{last[0] - 273.15:.0f} degC")


def fig12_values(v: Variant = BASE):
    mono = build(v, presets.monofilament)
    s1 = evaluate(mono, LOAD_10G * v.load_scale, T_CYCLE_HI, T_CYCLE_LO)
    s2 = evaluate(hier_2ply(v), LOAD * v.load_scale, T_CYCLE_HI, T_CYCLE_LO)
    return twoply_straight_contraction(v), s1, s2


def fig12(ctx: Context) -> list[Row]:
    plt = _plt()
    helix, s1, s2 = fig12_values()
    # three quasi-static 35-120-35 degC cycles at 2 degC/min
    rate = 2.0 / 60.0
    half = (T_CYCLE_HI - T_CYCLE_LO) / rate
    t = np.linspace(0.0, 6 * half, 121 if ctx.quick else 601)
    phase = (t / half) % 2.0
    T = T_CYCLE_LO + (T_CYCLE_HI - T_CYCLE_LO) * np.where(phase < 1.0, phase, 2.0 - phase)
    curves, notes = {}, []
    for name, p, load in (("single-ply coiled (10 g)", build(BASE, presets.monofilament),
                           LOAD_10G), ("2x2 hierarchical coiled (100 g)", hier_2ply(), LOAD)):
        try:
            b = coil_equilibrium_batch(p, T, load)
            Lc = coil_equilibrium(p, T_CYCLE_LO, load).length
            curves[name] = (Lc - b.length) / Lc
        except PHYSICAL as e:
            notes.append(f"{name}: {_err(e)}")
    # straight-fibre stand-in
    p = build(BASE, presets.monofilament)
    c = section_constants(p)
    e = np.array([rope_thermal_strains(c, x)[0] for x in T])
    e0 = rope_thermal_strains(c, T_CYCLE_LO)[0]
    curves["2-ply helical stand-in (straight twisted fibre)"] = -(e - e0) / (1 + e0)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    claims = [0.008, 0.05, 0.08]
    order = ["2-ply helical stand-in (straight twisted fibre)", "single-ply coiled (10 g)",
             "2x2 hierarchical coiled (100 g)"]
    for ax, name, cl in zip(axes, order, claims, strict=True):
        if name in curves:
            ax.plot(t / 60, 100 * curves[name], "k-")
        _hline(ax, 100 * cl, f"peak {100 * cl:g} %")
        ax2 = ax.twinx()
        ax2.plot(t / 60, T - 273.15, "r-", lw=0.8)
        ax2.set_ylabel("T [degC]", color="r")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("time [min]")
        ax.set_ylabel("contraction strain [%]")
    ctx.save(fig, "fig12_cycles.png")
    cyc = curves.get("single-ply coiled (10 g)")
    drift = float("nan")
    if cyc is not None:
        n = len(t) // 3
        drift = float(np.max(np.abs(cyc[:n] - cyc[2 * n:3 * n])))
    rows = [
        row("12e", "2-ply helical (uncoiled) peak contraction, 10 g", 0.8, 100 * helix, "%",
            "NOT IN THE MODEL (no uncoiled ply; hierarchy needs m >= 2). Stand-in: free axial "
            "thermal contraction of a straight twisted fibre, bias 30 deg, 35->120 degC, no "
            "untwisting or ply mechanics; sign right, magnitude is the fibre's own "
            "e1 cos^2 + e2 sin^2"),
        row("12f", "single-ply coiled peak contraction, 10 g", 5.0,
            None if s1.strain is None else 100 * s1.strain, "%",
            "presets.monofilament() (0.15 mm, bias 30 deg, coil 20 deg, FEM spring index), "
            "35->120 degC; depends on the unstated coil radius, bias and pitch (see "
            "sensitivity). " + "; ".join(s1.errors)),
        row("12g", "hierarchical 2-ply coiled peak contraction, 100 g", 8.0,
            None if s2.strain is None else 100 * s2.strain, "%",
            "structure choice: 2 x 2 of 0.15 mm filaments (n = 2 bundles; the model needs "
            "m >= 2), paper_3x3 angles, FEM spring index, 35->120 degC. " + "; ".join(s2.errors)
            + _last_solved(hier_2ply(), LOAD)),
        row("12e-g", "strain tracks the 35-120 degC cycles (repeatable)", None,
            100 * drift if np.isfinite(drift) else None, "% (cycle 1 - 3 drift)",
            "single-ply coil at 10 g, three 35-120-35 degC cycles at 2 degC/min; "
            "quasi-static, rate-independent model: strain is a single-valued function of T, so "
            "it tracks the cycles with zero drift; no hysteresis, creep or thermal lag (the "
            "paper's curves show some). " + "; ".join(notes),
            trend=bool(np.isfinite(drift) and drift < 1e-9),
            paper_text="tracks T"),
    ]
    return rows


# ---------------------------------------------------------------------------------------------
# Figs. 13-14: straight rope
# ---------------------------------------------------------------------------------------------


def fig13_14(ctx: Context) -> list[Row]:
    plt = _plt()
    eps = np.linspace(0.0, 0.02, 11 if ctx.quick else 41)
    p3 = presets.paper_3x3

    def resp(**ch):
        return rope_response(p3(coil_radius=0.9, **ch), eps, 0.0)

    panels = {
        "a": [(f"{a} deg", dict(filament_angle=a * DEG, bundle_angle=a * DEG))
              for a in (70, 75, 80)],
        "b": [(f"{n}x{m}", dict(n_bundles=n, m_filaments=m))
              for n, m in ((2, 2), (2, 3), (3, 3), (3, 4), (4, 4))],
        "c": [(f"r_f = {r} mm", dict(filament_radius=r * 1e-3)) for r in (0.085, 0.15)],
        "d": [(f"eta = {e:+d}", heterochiral(e)) for e in (1, -1)],
    }
    res = {k: [(lab, resp(**ch)) for lab, ch in v] for k, v in panels.items()}
    titles = {"a": "3x3, eta=1, theta_f0=theta_b0", "b": "sizes, 75 deg",
              "c": "filament radius, 3x3, 75 deg", "d": "handedness, 3x3, 75 deg"}
    for which, name, attr, scale, unit in (("force", "fig13_rope_force.png", "force", 1.0,
                                            "F_T^r [N]"),
                                           ("torque", "fig14_rope_torque.png", "torque", 1e3,
                                            "M_T^r [N mm]")):
        fig, axes = plt.subplots(1, 4, figsize=(15, 3.4))
        for ax, k in zip(axes, "abcd", strict=True):
            for lab, r in res[k]:
                ax.plot(100 * eps, scale * getattr(r, attr), label=lab)
            ax.set_title(f"({k}) {titles[k]}", fontsize=9)
            ax.set_xlabel("axial strain [%]")
            ax.set_ylabel(unit)
            ax.legend(fontsize=7)
        axes[0].annotate("paper: slope rises 80 -> 70 deg", (0.05, 0.9),
                         xycoords="axes fraction", fontsize=7, color="darkgoldenrod")
        axes[1].annotate("paper: rises 2x2 -> 4x4", (0.05, 0.9), xycoords="axes fraction",
                         fontsize=7, color="darkgoldenrod")
        axes[2].annotate("paper: larger for 0.15 mm", (0.05, 0.9), xycoords="axes fraction",
                         fontsize=7, color="darkgoldenrod")
        axes[3].annotate("paper: " + ("forces overlap" if which == "force" else
                                      "torques differ"), (0.05, 0.9), xycoords="axes fraction",
                         fontsize=7, color="darkgoldenrod")
        ctx.save(fig, name)

    def end(k, i, attr):
        return float(getattr(res[k][i][1], attr)[-1])

    rows = []
    for attr, fig, sym in (("force", "13", "F"), ("torque", "14", "M")):
        r_ang = end("a", 0, attr) / end("a", 2, attr)
        sizes = [end("b", i, attr) * (1e3 if attr == "torque" else 1.0) for i in range(5)]
        r_rad = end("c", 1, attr) / end("c", 0, attr)
        rows += [
            row(f"{fig}a", f"{sym}(2 %) at 70 deg / at 80 deg (slope rises as angle falls)",
                None, r_ang, "ratio", "closed-form rope (Eqs. 40-48), torsional strain 0"
                + ("; the model's axial force FALLS with more twist (70 deg is the more "
                   "twisted helix: the helical-spring result the paper itself invokes); the "
                   "paper's trend would need angles read from the axis" if r_ang <= 1 else ""),
                trend=r_ang > 1.0, paper_text="> 1"),
            row(f"{fig}b", f"{sym}(2 %) rises monotonically 2x2 -> 2x3 -> 3x3 -> 3x4 -> 4x4; "
                "4x4 / 2x2", None, sizes[-1] / sizes[0], "ratio",
                "3x4 read as n = 3 bundles x m = 4 filaments; values [N or N mm] "
                + ", ".join(f"{s:.3g}" for s in sizes),
                trend=_monotone(sizes, +1), paper_text="monotonic rise"),
            row(f"{fig}c", f"{sym}(2 %) for r_f 0.15 mm / 0.085 mm", None, r_rad, "ratio",
                "same E_1 for both radii (the paper's Fig. 13c also changes E_1, value not "
                "given)", trend=r_rad > 1.0, paper_text="> 1"),
        ]
    rf = end("d", 1, "force") / end("d", 0, "force")
    rm = end("d", 1, "torque") / end("d", 0, "torque")
    rows += [
        row("13d", "F(2 %) eta=-1 / eta=+1: forces nearly equal", 1.0, rf, "ratio",
            "eta = -1 read as eta_f = -1, eta_b = +1; 'nearly equal' band +-10 %",
            tol=TOL_EQUAL),
        row("14d", "M(2 %) eta=-1 / eta=+1: torques differ", None, rm, "ratio",
            "differs = outside +-25 % of 1 (or opposite sign)",
            trend=abs(rm - 1.0) > TOL, paper_text="!= 1"),
    ]
    return rows


# ---------------------------------------------------------------------------------------------
# Fig. 15: coil geometry
# ---------------------------------------------------------------------------------------------


def bias_grid(quick):
    return np.linspace(10, 80, 15 if quick else 57)


def fig15_bias_peak(v: Variant = BASE, quick=False, ctx=None) -> tuple[float, list]:
    b = bias_grid(quick)
    ps = [build(v).replace(bias_angle=x * DEG) for x in b]
    pts = [evaluate(p, LOAD * v.load_scale) for p in ps] if ctx is None else ctx.sweep(
        ps, LOAD * v.load_scale, "Fig. 15c bias")
    s = _arr(pts, "strain")
    if not np.any(np.isfinite(s)):
        return float("nan"), pts
    i = int(np.nanargmax(s))
    if 0 < i < len(b) - 1 and np.all(np.isfinite(s[i - 1:i + 2])):
        y0, y1, y2 = s[i - 1:i + 2]                 # parabolic refinement of the peak
        h = b[1] - b[0]
        den = y0 - 2 * y1 + y2
        return float(b[i] + (0.5 * h * (y0 - y2) / den if den != 0 else 0.0)), pts
    return float(b[i]), pts


def fig15(ctx: Context) -> list[Row]:
    plt = _plt()
    thc = ctx.grid(12, 36, 25, 7)
    idx = ctx.grid(1.3, 3.5, 23, 7)
    pc = ctx.sweep([build().replace(coil_angle=x * DEG) for x in thc], LOAD, "Fig. 15a")
    pr = ctx.sweep([build(Variant(spring_index=k)) for k in idx], LOAD, "Fig. 15b")
    peak, pb = fig15_bias_peak(BASE, ctx.quick, ctx)
    a = rope_envelope_radius(build())
    xs = [(thc, pc, "theta_c0 [deg]"), (1e3 * a * idx, pr, "R_c0 [mm]"),
          (bias_grid(ctx.quick), pb, "bias angle [deg]")]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, (x, pts, lab) in zip(axes, xs, strict=True):
        ax.plot(x, 100 * _arr(pts, "strain"), "k.-")
        ax.set_xlabel(lab)
        ax.set_ylabel("actuation strain [%]")
        ax2 = ax.twinx()
        ax2.plot(x, _arr(pts, "stiffness", 1e-6), "r.-")
        ax2.set_ylabel("E_c^eff [MPa]", color="r")
    axes[2].axvline(53, color="gold", ls="--")
    axes[2].annotate("paper: peak 53 deg", (53, 0.9), xycoords=("data", "axes fraction"),
                     fontsize=7)
    axes[0].annotate("paper: strain falls, stiffness rises", (0.05, 0.05),
                     xycoords="axes fraction", fontsize=7)
    axes[1].annotate("paper: strain rises, stiffness falls", (0.05, 0.05),
                     xycoords="axes fraction", fontsize=7)
    ctx.save(fig, "fig15_coil_geometry.png")
    sc, ec = _arr(pc, "strain"), _arr(pc, "stiffness")
    sr, er = _arr(pr, "strain"), _arr(pr, "stiffness")
    eb = _arr(pb, "stiffness")
    b = bias_grid(ctx.quick)
    ib = int(np.nanargmin(eb)) if np.any(np.isfinite(eb)) else -1
    flat = np.nanmax(eb) - np.nanmin(eb) < 1e-6 * np.nanmax(eb)
    return [
        row("15a", f"strain falls, stiffness rises with theta_c0 ({thc[0]:g}-{thc[-1]:g} deg); "
            "strain ratio last/first", None, sc[np.isfinite(sc)][-1] / sc[np.isfinite(sc)][0],
            "ratio", "3x3 at 100 g. " + _failures(pc),
            trend=_monotone(sc, -1) and _monotone(ec, +1), paper_text="falls / rises"),
        row("15b", "strain rises, stiffness falls with R_c0 (spring index "
            f"{idx[0]:g}-{idx[-1]:g}); stiffness ratio last/first", None,
            er[np.isfinite(er)][-1] / er[np.isfinite(er)][0], "ratio",
            "3x3 at 100 g. " + _failures(pr),
            trend=_monotone(sr, +1) and _monotone(er, -1), paper_text="rises / falls"),
        row("15c", "actuation strain peaks at a bias angle near 53 deg", 53.0, peak, "deg",
            "parabolic refinement of the sweep maximum; bias enters only the thermal strains "
            "(closure 9, 12). " + _failures(pb)),
        row("15c", "stiffness minimum near the strain optimum (bias angle)", 53.0,
            float(b[ib]) if ib >= 0 and not flat else None, "deg",
            "NOT REPRODUCED: the hierarchical rope's moduli come from the filament hierarchy, "
            "so E_c^eff does not depend on the bias angle at all (flat curve)" if flat else
            "location of the stiffness minimum"),
    ]


# ---------------------------------------------------------------------------------------------
# Fig. 16: thermal response
# ---------------------------------------------------------------------------------------------


def fig16_values(v: Variant = BASE, n: int = 39):
    p = build(v)
    load = LOAD * v.load_scale
    T = np.linspace(T_REF, T_HOT, n)
    strain, torque, bend = (np.full(n, np.nan) for _ in range(3))
    err = ""
    try:
        cold = coil_equilibrium(p, T_REF, load)
        g = cold
        for i, t in enumerate(T):
            try:
                g = coil_equilibrium(p, float(t), load, guess=g)
            except PHYSICAL as e:
                err = err or f"{t - 273.15:.0f} degC: {_err(e)}"
                continue
            strain[i] = (cold.length - g.length) / cold.length
            torque[i], bend[i] = g.recovery_torque, g.bending_moment
    except PHYSICAL as e:
        err = f"cold: {_err(e)}"
    return T, strain, torque, bend, err


def _local_max_T(T, y):
    """Temperature of the first interior local maximum of y(T), or None."""
    for i in range(1, len(y) - 1):
        if np.isfinite(y[i - 1:i + 2]).all() and y[i] > y[i - 1] and y[i] >= y[i + 1]:
            return float(T[i])
    return None


def fig16(ctx: Context) -> list[Row]:
    plt = _plt()
    T, s, M, B, err = fig16_values(BASE, 20 if ctx.quick else 96)
    p = build()
    lit = ""
    try:
        m = actuation_metrics(p, T_HOT, LOAD)
        lit = f"Eq. 61: {100 * m.strain_eq61:.3g} %"
    except PHYSICAL as e:
        lit = _err(e)
    Tc = T - 273.15
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(Tc, 100 * s, "k-", label="actuation strain")
    ax.set_xlabel("T [degC]")
    ax.set_ylabel("actuation strain (contraction) [%]")
    _mark(ax, 120, 22, "22 %")
    ax2 = ax.twinx()
    ax2.plot(Tc, 1e3 * M, "r-", label="M_T")
    ax2.plot(Tc, 1e3 * B, "b-", label="M_B")
    _mark(ax2, 120, 2.9, "M_T 2.9 N mm")
    _mark(ax2, 120, -0.10, "M_B -0.10 N mm")
    ax2.axvline(60, color="b", ls=":", lw=0.8)
    ax2.set_ylabel("M_T (red), M_B (blue) [N mm]")
    ax.set_title("3x3 paper muscle, 100 g (M_B local max claimed near 60 degC)", fontsize=9)
    ctx.save(fig, "fig16_thermal.png")
    tmax = _local_max_T(Tc, B)
    return [
        row("16", "contraction at 120 degC, 100 g", 22.0, 100 * s[-1], "%",
            "consistent actuation strain (stroke / loaded cold length); unstated coil radius, "
            "bias, pitch, bending closure (see sensitivity). " + err, literal=lit),
        row("16", "recovery torque at 120 degC (quasi-linear rise)", 2.9, 1e3 * M[-1], "N mm",
            f"M_T^r-c (Eq. 55c) at 120 degC; it is {1e3 * M[0]:.3g} N mm at 25 degC under the "
            f"load, so the rise is {1e3 * (M[-1] - M[0]):.3g} N mm",
            trend=_monotone(M, +1)),
        row("16", "bending moment local maximum near 60 degC", 60.0, tmax, "degC",
            "NOT REPRODUCED: the model's M_B rises monotonically over 25-120 degC (no interior "
            "maximum)" if tmax is None else "first interior maximum of M_B(T)"),
        row("16", "bending moment at 120 degC", -0.10, 1e3 * B[-1], "N mm",
            f"M_B^r-c (Eq. 55b): {1e3 * B[0]:.3g} N mm at 25 degC rising to the value shown; "
            "opposite sign to the paper"),
    ]


# ---------------------------------------------------------------------------------------------
# Figs. 17, 20, 21, 24: helix angles and handedness
# ---------------------------------------------------------------------------------------------


def angle_grid(quick):
    return np.linspace(50, 80, 7 if quick else 31)


def sweep_theta_f(v: Variant, theta_b, eta=1, quick=False, ctx=None, desc=""):
    ps = [build(v, filament_angle=x * DEG, bundle_angle=theta_b * DEG, **heterochiral(eta))
          for x in angle_grid(quick)]
    if ctx is None:
        return [evaluate(p, LOAD * v.load_scale) for p in ps]
    return ctx.sweep(ps, LOAD * v.load_scale, desc)


THETA_B = (50, 60, 70, 80)


def fig17_21(ctx: Context) -> list[Row]:
    plt = _plt()
    x = angle_grid(ctx.quick)
    data = {tb: sweep_theta_f(BASE, tb, 1, ctx.quick, ctx, f"Figs. 17/21 theta_b={tb}")
            for tb in THETA_B}
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.4))
    for key, ax, sc, lab in (("strain", axes[0], 100, "actuation strain [%]"),
                             ("stiffness", axes[1], 1e-6, "E_c^eff [MPa]"),
                             ("torque", axes[2], 1e3, "M_T [N mm]"),
                             ("bending", axes[3], 1e3, "M_B [N mm]")):
        for tb in THETA_B:
            ax.plot(x, _arr(data[tb], key, sc), ".-", label=f"theta_b0={tb}")
        ax.set_xlabel("theta_f0 [deg]")
        ax.set_ylabel(lab)
        ax.legend(fontsize=7)
    _mark(axes[0], 80, 24, "peak 0.24")
    _mark(axes[2], 80, 4.0, "4.0 N mm")
    _mark(axes[3], 80, -0.18, "-0.18 N mm")
    ctx.save(fig, "fig17_helix_angles.png")
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for tb in THETA_B:
        axes[0].plot(x, _arr(data[tb], "stress", 1e-6), ".-", label=f"theta_b0={tb}")
        axes[1].plot(x, _arr(data[tb], "W", 1e-6), ".-", label=f"theta_b0={tb}")
    _mark(axes[0], 80, 3.6, "peak 3.6 MPa")
    _mark(axes[1], 50, 0.18, "0.18 MPa")
    _mark(axes[1], 80, 0.87, "0.87 MPa")
    axes[0].set_ylabel("actuation stress [MPa]")
    axes[1].set_ylabel("W = sigma eps [MPa]")
    for ax in axes:
        ax.set_xlabel("theta_f0 [deg]")
        ax.legend(fontsize=7)
    ctx.save(fig, "fig21_stress_energy_angles.png")

    allp = [q for tb in THETA_B for q in data[tb]]
    fails = _failures(allp)
    s80 = _arr(data[80], "strain")
    e50, e80 = _arr(data[50], "stiffness"), _arr(data[80], "stiffness")
    trend_s = _monotone(s80, +1)
    stress = np.concatenate([_arr(data[tb], "stress", 1e-6) for tb in THETA_B])
    W = np.concatenate([_arr(data[tb], "W", 1e-6) for tb in THETA_B])
    lit_s = np.concatenate([_arr(data[tb], "s60", 1e-6) for tb in THETA_B])
    lit_W = np.concatenate([_arr(data[tb], "W59", 1e-6) for tb in THETA_B])
    up_s = all(_monotone(_arr(data[tb], "stress"), +1) for tb in THETA_B)
    up_W = all(_monotone(_arr(data[tb], "W"), +1) for tb in THETA_B)
    up_M = all(_monotone(_arr(data[tb], "torque"), +1) for tb in THETA_B)
    tq = np.concatenate([_arr(data[tb], "torque", 1e3) for tb in THETA_B])
    bm = np.concatenate([_arr(data[tb], "bending", 1e3) for tb in THETA_B])
    return [
        row("17a", "peak actuation strain (theta_b0 = 80 deg), rising with theta_f0", 0.24,
            _nanmax(s80), "1",
            ("strain FALLS with theta_f0 in the model (more filament twist = more stroke). "
             if not trend_s else "") + fails, trend=trend_s),
        row("17b", "stiffness at the largest theta_f0: theta_b0 80 / 50 deg ('nearly doubles')",
            2.0, e80[-1] / e50[-1] if np.isfinite(e80[-1] * e50[-1]) else None, "ratio",
            "consistent E_c^eff at the cold loaded state, theta_f0 = 80 deg"),
        row("17c", "maximum recovery torque", 4.0, _nanmax(tq), "N mm",
            "max over theta_f0 50-80 and theta_b0 50-80 deg at 120 degC; rising with "
            f"theta_f0 for every theta_b0: {up_M}. " + fails, trend=up_M),
        row("17d", "most negative recovery bending moment", -0.18, _nanmin(bm), "N mm",
            "min over the grid; the model's M_B is positive at 120 degC"),
        row("21a", "peak actuation stress (stress rising with theta_f0)", 3.6, _nanmax(stress),
            "MPa", ("model stress FALLS with theta_f0 (peak at the most twisted corner). "
                    if not up_s else "") + "consistent blocked stress, max over the grid. "
            + fails, trend=up_s,
            literal=f"Eq. 60 range {_nanmin(lit_s):.3g}..{_nanmax(lit_s):.3g} MPa"),
        row("21b", "energy density, low end of the range", 0.18, _nanmin(W), "MPa",
            "W = sigma eps (Eq. 59, consistent inputs), min over the grid",
            literal=f"Eq. 59 min {_nanmin(lit_W):.3g} MPa"),
        row("21b", "energy density, high end of the range (rising with theta_f0)", 0.87,
            _nanmax(W), "MPa", ("model W FALLS with theta_f0. " if not up_W else "")
            + "W = sigma eps, max over the grid", trend=up_W,
            literal=f"Eq. 59 max {_nanmax(lit_W):.3g} MPa"),
    ]


def fig20_24(ctx: Context) -> list[Row]:
    plt = _plt()
    x = angle_grid(ctx.quick)
    d = {e: sweep_theta_f(BASE, 75, e, ctx.quick, ctx, f"Figs. 20/24 eta={e:+d}")
         for e in (1, -1)}
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.4))
    for ax, key, sc, lab in ((axes[0], "strain", 100, "actuation strain [%]"),
                             (axes[0].twinx(), "stiffness", 1e-6, "E_c^eff [MPa] (red)"),
                             (axes[1], "torque", 1e3, "M_T [N mm]"),
                             (axes[1].twinx(), "bending", 1e3, "M_B [N mm] (red)")):
        col = "r" if "red" in lab else "k"
        for e, ls in ((1, "-"), (-1, "--")):
            ax.plot(x, _arr(d[e], key, sc), col + ls, label=f"{key} eta={e:+d}")
        ax.set_ylabel(lab)
    for e, ls in ((1, "-"), (-1, "--")):
        axes[2].plot(x, _arr(d[e], "stress", 1e-6), "k" + ls, label=f"eta={e:+d}")
        axes[3].plot(x, _arr(d[e], "W", 1e-6), "k" + ls, label=f"eta={e:+d}")
    _mark(axes[1], 80, 3.5, "M_T peak 3.5")
    _mark(axes[2], 80, 3.3, "3.3 (eta=1)")
    _mark(axes[2], 80, 3.1, "3.1 (eta=-1)")
    _mark(axes[3], 80, 0.78, "0.78")
    axes[2].set_ylabel("actuation stress [MPa]")
    axes[3].set_ylabel("W = sigma eps [MPa]")
    for ax in axes:
        ax.set_xlabel("theta_f0 [deg]")
    axes[2].legend(fontsize=7)
    ctx.save(fig, "fig20_24_handedness.png")
    s1, s2 = _arr(d[1], "strain"), _arr(d[-1], "strain")
    k1, k2 = _arr(d[1], "stiffness"), _arr(d[-1], "stiffness")
    m1, m2 = _arr(d[1], "torque", 1e3), _arr(d[-1], "torque", 1e3)
    b1, b2 = _arr(d[1], "bending", 1e3), _arr(d[-1], "bending", 1e3)
    st1, st2 = _arr(d[1], "stress", 1e-6), _arr(d[-1], "stress", 1e-6)
    w1 = _arr(d[1], "W", 1e-6)
    fails = _failures(d[1] + d[-1])
    rs = _nanmax(s2) / _nanmax(s1)
    rk = _nanmax(k1) / _nanmax(k2)
    rt = _nanmax(m2) / _nanmax(m1)
    slope1 = (b1[-1] - b1[0]) if np.isfinite(b1[[0, -1]]).all() else float("nan")
    slope2 = (b2[-1] - b2[0]) if np.isfinite(b2[[0, -1]]).all() else float("nan")
    return [
        row("20a", "max strain eta=-1 / eta=+1 ('marginally enhanced' for eta=-1)", None, rs,
            "ratio", "theta_b0 = 75 deg. " + fails, trend=rs > 1.0, paper_text="> 1"),
        row("20a", "max stiffness eta=+1 / eta=-1 (maximised for eta=+1)", None, rk, "ratio",
            "consistent E_c^eff", trend=rk > 1.0, paper_text="> 1"),
        row("20b", "peak recovery torque (eta=+1)", 3.5, _nanmax(m1), "N mm",
            f"eta=-1 / eta=+1 peak ratio {rt:.3g} (paper: curves overlap). " + fails,
            trend=abs(rt - 1) <= TOL_EQUAL),
        row("20b", "bending moment declines more steeply for eta=+1", None,
            slope1 / slope2 if slope2 else None, "ratio of M_B changes",
            f"M_B(80)-M_B(50): eta=+1 {slope1:.3g}, eta=-1 {slope2:.3g} N mm; the paper's "
            "'decline' needs a negative change. " + fails, trend=slope1 < slope2 < 0 or slope1 < 0 <= slope2,
            paper_text="steeper fall, eta=+1"),
        row("24a", "actuation stress at theta_f0 = 80 deg, eta=+1 (rising with theta_f0)", 3.3,
            st1[-1], "MPa", ("model stress FALLS with theta_f0. " if not _monotone(st1, +1)
                             else "") + "consistent blocked stress. "
            + ("; ".join(d[1][-1].errors)), trend=_monotone(st1, +1)),
        row("24a", "actuation stress at theta_f0 = 80 deg, eta=-1", 3.1, st2[-1], "MPa",
            "consistent blocked stress. " + ("; ".join(d[-1][-1].errors)),
            ),
        row("24b", "energy density peak, eta=+1", 0.78, _nanmax(w1), "MPa",
            "W = sigma eps, max over theta_f0",
            literal=f"Eq. 59 max {_nanmax(_arr(d[1], 'W59', 1e-6)):.3g} MPa"),
        row("24", "homochiral (eta=+1) outperforms heterochiral in stress", None,
            _nanmax(st1) / _nanmax(st2), "ratio", "max stress eta=+1 / eta=-1. " + fails,
            trend=_nanmax(st1) > _nanmax(st2), paper_text="> 1"),
    ]


# ---------------------------------------------------------------------------------------------
# Figs. 18 and 22: strand counts
# ---------------------------------------------------------------------------------------------


N_LIST = (2, 3, 4, 5, 10, 15)


def m_grid(quick):
    return np.array([2, 4, 6, 9, 12, 15]) if quick else np.arange(2, 16)


def sweep_nm(v: Variant, quick=False, ctx=None, ns=N_LIST):
    out = {}
    for n in ns:
        ps = [build(v, n_bundles=int(n), m_filaments=int(m)) for m in m_grid(quick)]
        out[n] = (ctx.sweep(ps, LOAD * v.load_scale, f"Figs. 18/22 n={n}") if ctx else
                  [evaluate(p, LOAD * v.load_scale) for p in ps])
    return out


def _argmax(x, y):
    return (float(x[int(np.nanargmax(y))]), _nanmax(y)) if np.any(np.isfinite(y)) else (
        float("nan"), float("nan"))


def fig18_22(ctx: Context) -> list[Row]:
    plt = _plt()
    m = m_grid(ctx.quick)
    d = sweep_nm(BASE, ctx.quick, ctx)
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.4))
    for key, ax, sc, lab in (("strain", axes[0], 1, "actuation strain"),
                             ("stiffness", axes[1], 1e-6, "E_c^eff [MPa]"),
                             ("torque", axes[2], 1e3, "M_T [N mm]"),
                             ("bending", axes[3], 1e3, "M_B [N mm]")):
        for n in N_LIST:
            ax.plot(m, _arr(d[n], key, sc), ".-", label=f"n={n}")
        ax.set_xlabel("m")
        ax.set_ylabel(lab)
    axes[0].set_yscale("log")
    axes[0].legend(fontsize=7)
    _mark(axes[2], m[-1], 600, "600 N mm (n=15)")
    _mark(axes[3], m[-1], -100, "-100 N mm (n=15)")
    ctx.save(fig, "fig18_strand_counts.png")
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for n in N_LIST:
        axes[0].plot(m, _arr(d[n], "stress", 1e-6), ".-", label=f"n={n}")
        axes[1].plot(m, _arr(d[n], "W", 1e-6), ".-", label=f"n={n}")
    _mark(axes[0], 9, 2.8, "2.8 MPa (n=3)")
    _mark(axes[1], 6, 0.6, "0.6 MPa (n=3)")
    _hline(axes[1], 0.5, "n=15 below 0.5")
    axes[0].set_ylabel("actuation stress [MPa]")
    axes[1].set_ylabel("W = sigma eps [MPa]")
    for ax in axes:
        ax.set_xlabel("m")
        ax.legend(fontsize=7)
    ctx.save(fig, "fig22_stress_energy_counts.png")
    allp = [q for n in N_LIST for q in d[n]]
    fails = _failures(allp)
    best = {n: _nanmax(_arr(d[n], "stress")) for n in N_LIST}
    n_opt = max(best, key=lambda k: best[k] if np.isfinite(best[k]) else -1)
    m_s, s3 = _argmax(m, _arr(d[3], "stress", 1e-6))
    m_w, w3 = _argmax(m, _arr(d[3], "W", 1e-6))
    w15 = _nanmax(_arr(d[15], "W", 1e-6))
    strain_dec = all(_monotone(_arr(d[n], "strain"), -1) for n in N_LIST)
    return [
        row("18a", "actuation strain decays monotonically with m (every n)", None,
            _arr(d[3], "strain")[-1] / _arr(d[3], "strain")[1], "ratio n=3, m=15/m=4",
            "model strain RISES with m (the coil radius grows with the rope at fixed spring "
            "index and fixed load). " + fails if not strain_dec else fails,
            trend=strain_dec, paper_text="decays"),
        row("18c", "recovery torque at n = 15 (max over m)", 600.0,
            _nanmax(_arr(d[15], "torque", 1e3)), "N mm",
            "coil radius scales with the rope (spring index), 100 g"),
        row("18d", "recovery bending moment at n = 15 (most negative)", -100.0,
            _nanmin(_arr(d[15], "bending", 1e3)), "N mm", "model M_B is positive"),
        row("22", "optimal bundle count n (max stress over m)", 3.0, float(n_opt), "n",
            "frictionless model: the paper's 'jamming' (friction) is not modelled (closure 18); "
            "max stress by n: " + ", ".join(f"{k}: {1e-6 * best[k]:.3g}" for k in N_LIST)),
        row("22a", "peak stress at n = 3", 2.8, s3, "MPa", f"located at m = {m_s:g}"),
        row("22a", "m of the peak stress at n = 3", 9.0, m_s, "m", "sweep argmax"),
        row("22b", "peak energy density at n = 3", 0.6, w3, "MPa",
            f"W = sigma eps, located at m = {m_w:g}"),
        row("22b", "m of the peak energy density at n = 3", 6.0, m_w, "m", "sweep argmax"),
        row("22b", "energy density at n = 15 below 0.5 MPa (max over m)", None, w15, "MPa",
            "trend check: value < 0.5 MPa", trend=bool(np.isfinite(w15) and w15 < 0.5),
            paper_text="< 0.5"),
    ]


# ---------------------------------------------------------------------------------------------
# Figs. 19 and 23: filament radius
# ---------------------------------------------------------------------------------------------


def rf_grid(quick):
    return np.linspace(0.10, 0.25, 6 if quick else 31)


def sweep_rf(v: Variant, quick=False, ctx=None):
    ps = [build(v, filament_radius=r * 1e-3) for r in rf_grid(quick)]
    return ctx.sweep(ps, LOAD * v.load_scale, "Figs. 19/23 r_f") if ctx else [
        evaluate(p, LOAD * v.load_scale) for p in ps]


def _first(y):
    y = y[np.isfinite(y)]
    return float(y[0]) if y.size else float("nan")


def _last(y):
    y = y[np.isfinite(y)]
    return float(y[-1]) if y.size else float("nan")


def fig19_23(ctx: Context) -> list[Row]:
    plt = _plt()
    r = rf_grid(ctx.quick)
    d = sweep_rf(BASE, ctx.quick, ctx)
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.4))
    axes[0].plot(r, _arr(d, "strain"), "k.-")
    axes[0].set_ylabel("actuation strain")
    a2 = axes[0].twinx()
    a2.plot(r, _arr(d, "stiffness", 1e-6), "r.-")
    a2.set_ylabel("E_c^eff [MPa]", color="r")
    _mark(axes[0], 0.10, 0.33, "0.33")
    _mark(axes[0], 0.25, 0.12, "0.12")
    _mark(a2, 0.25, 42, "peak 42 MPa")
    axes[1].plot(r, _arr(d, "torque", 1e3), "k.-")
    axes[1].set_ylabel("M_T [N mm]")
    b2 = axes[1].twinx()
    b2.plot(r, _arr(d, "bending", 1e3), "r.-")
    b2.set_ylabel("M_B [N mm]", color="r")
    _mark(axes[1], 0.25, 13.5, "13.5")
    _mark(b2, 0.25, -1.2, "-1.2")
    axes[2].plot(r, _arr(d, "stress", 1e-6), "k.-")
    _mark(axes[2], 0.10, 1.6, "1.6")
    _mark(axes[2], 0.25, 5.0, "5.0")
    axes[2].set_ylabel("actuation stress [MPa]")
    axes[3].plot(r, _arr(d, "W", 1e-6), "k.-")
    _hline(axes[3], 0.60, "~0.60 MPa")
    axes[3].set_ylabel("W = sigma eps [MPa]")
    for ax in axes:
        ax.set_xlabel("r_f0 [mm]")
    ctx.save(fig, "fig19_23_filament_radius.png")
    s = _arr(d, "strain")
    st = _arr(d, "stress", 1e-6)
    W = _arr(d, "W", 1e-6)
    fails = _failures(d)
    sdec = _monotone(s, -1)
    return [
        row("19a", "actuation strain at r_f0 = 0.10 mm", 0.33, s[0], "1",
            "; ".join(d[0].errors) or "3x3, coil radius at the FEM spring index",
            trend=sdec),
        row("19a", "actuation strain at r_f0 = 0.25 mm (monotonic decay)", 0.12, s[-1], "1",
            ("model strain RISES with r_f0 (coil radius scales with the rope). "
             if not sdec else "") + fails, trend=sdec),
        row("19a", "peak effective stiffness", 42.0, _nanmax(_arr(d, "stiffness", 1e-6)),
            "MPa", "consistent E_c^eff (cold, loaded)",
            literal=f"Eq. 62 max {_nanmax(_arr(d, 'E62', 1e-6)):.3g} MPa"),
        row("19b", "recovery torque at r_f0 = 0.25 mm", 13.5, _arr(d, "torque", 1e3)[-1],
            "N mm", "M_T at 120 degC"),
        row("19b", "recovery bending moment at r_f0 = 0.25 mm", -1.2,
            _arr(d, "bending", 1e3)[-1], "N mm", "model M_B is positive"),
        row("23a", "actuation stress at r_f0 = 0.10 mm", 1.6, _first(st), "MPa",
            "consistent blocked stress. " + fails),
        row("23a", "actuation stress at r_f0 = 0.25 mm (~5.0, 'tripling')", 5.0, st[-1], "MPa",
            f"model last/first = {_last(st) / _first(st):.3g} (paper ~3)",
            trend=_last(st) > _first(st)),
        row("23b", "energy density plateau (mean over r_f0)", 0.60, float(np.nanmean(W)),
            "MPa", f"W = sigma eps; max/min over r_f0 = {_nanmax(W) / _nanmin(W):.3g}",
            trend=_nanmax(W) / _nanmin(W) < 1 + TOL),
    ]


# ---------------------------------------------------------------------------------------------
# Conclusions
# ---------------------------------------------------------------------------------------------


def conclusions(rows: list[Row]) -> list[Row]:
    def find(fig, start):
        for r in rows:
            if r.fig == fig and r.claim.startswith(start):
                return r
        raise KeyError((fig, start))

    out = []
    for src, fig, start, txt in (("5.0 MPa isometric actuation stress", "23a",
                                  "actuation stress at r_f0 = 0.25", "= Fig. 23a row"),
                                 ("~22 % contraction stroke", "16", "contraction at 120",
                                  "= Fig. 16 row"),
                                 ("~0.60 MPa size-invariant energy density", "23b",
                                  "energy density plateau", "= Fig. 23b row"),
                                 ("n = 3 topological threshold", "22",
                                  "optimal bundle count", "= Fig. 22 row")):
        r = find(fig, start)
        out.append(replace(r, fig="concl.", claim=src, reason=f"{txt}: {r.reason}"))
    return out


# ---------------------------------------------------------------------------------------------
# Sensitivity to the unstated inputs
# ---------------------------------------------------------------------------------------------


def _sens_claims(quick: bool):
    """(label, paper value, unit, function of a Variant returning the model value)."""

    def pct(pt):
        if pt.strain is None:
            return pt.errors[0].split(":")[1].strip() if pt.errors else None
        return 100 * pt.strain

    def f16(key, scale):
        def fn(v):
            T, s, M, B, err = fig16_values(v, 5)
            y = scale * {"s": s, "M": M, "B": B}[key][-1]
            if not np.isfinite(y) and err:
                return err.split(": ")[1]
            return y
        return fn

    def or_err(x, pts):
        if np.isfinite(x):
            return x
        errs = [q.errors[0] for q in pts if q.errors]
        return errs[0].split(":")[1].strip() if errs else x

    def fstress_rf(v):
        pts = sweep_rf(v, True)
        return or_err(_arr(pts, "stress", 1e-6)[-1], pts[-1:])

    def fW_rf(v):
        pts = sweep_rf(v, True)
        W = _arr(pts, "W", 1e-6)
        return or_err(float(np.nanmean(W)) if np.any(np.isfinite(W)) else float("nan"), pts)

    def f21(v):
        pts = [q for tb in THETA_B for q in sweep_theta_f(v, tb, 1, True)]
        return or_err(_nanmax(_arr(pts, "stress", 1e-6)), pts)

    def fnopt(v):
        d = sweep_nm(v, True)
        best = {n: _nanmax(_arr(d[n], "stress")) for n in N_LIST}
        return float(max(best, key=lambda k: best[k] if np.isfinite(best[k]) else -1))

    return [
        ("Fig. 12f single-ply 10 g [%]", 5.0, lambda v: pct(fig12_values(v)[1])),
        ("Fig. 12g 2x2 coil 100 g [%]", 8.0, lambda v: pct(fig12_values(v)[2])),
        ("Fig. 15c bias-angle peak [deg]", 53.0, lambda v: fig15_bias_peak(v, True)[0]),
        ("Fig. 16 strain at 120 degC [%]", 22.0, f16("s", 100)),
        ("Fig. 16 M_T at 120 degC [N mm]", 2.9, f16("M", 1e3)),
        ("Fig. 16 M_B at 120 degC [N mm]", -0.10, f16("B", 1e3)),
        ("Fig. 21a peak stress [MPa]", 3.6, f21),
        ("Fig. 23a stress at 0.25 mm [MPa]", 5.0, fstress_rf),
        ("Fig. 23b mean W [MPa]", 0.60, fW_rf),
        ("Fig. 22 optimal n", 3.0, fnopt),
    ]


def sensitivity(ctx: Context) -> tuple[list[str], list[tuple]]:
    variants = sensitivity_variants()
    claims = _sens_claims(ctx.quick)
    if ctx.quick:
        claims = [c for c in claims if "12" in c[0] or "16" in c[0] or "15c" in c[0]]
    table = []
    for label, paper, fn in ctx.bar(claims, "sensitivity"):
        vals = []
        for v in variants:
            try:
                x = fn(v)
                vals.append(x if isinstance(x, str) else float("nan") if x is None
                            else float(x))
            except PHYSICAL as e:
                vals.append(type(e).__name__)
            except ValueError as e:      # e.g. a coil angle below the contact angle
                vals.append("invalid: " + str(e).split(";")[0][:40])
        table.append((label, paper, vals))
    return [v.label for v in variants], table


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------


INPUTS = """\
| input | value used | source |
|---|---|---|
| structure (Figs. 15-24) | 3 x 3, r_f0 = 0.15 mm, theta_f0 = theta_b0 = 75 deg, eta = +1 | `presets.paper_3x3()` (paper) |
| load (Figs. 15-24) | 100 g = 0.981 N | **not stated**; assumed (Fig. 12g's load) |
| heating (Figs. 15-24) | 298.15 K -> 393.15 K (25 -> 120 degC) | T_ref not stated; 120 degC from Fig. 16 |
| Fig. 12 loads / cycle | 10 g, 100 g; 35 -> 120 degC | paper |
| coil radius R_c0 | FEM spring index 1.842 x rope envelope radius (1.28 mm for 3x3) | **not stated**; kept at that index whenever r_f0, n or m change |
| coil angle theta_c0 | 20 deg | **not stated** (Sec. 4.2 FEM coil) |
| bias angle | 45 deg (3x3), 30 deg (monofilament) | **not stated** (FEM coil / Sec. 2 twisted sample) |
| coil length | 100 mm | not stated; the strains do not depend on it |
| bending closure | `solid` | closure 8; `wire_rope` in the sensitivity table |
| rope_coupling | off | Eq. 55 has none; on in the sensitivity table |
| eta = -1 | eta_f = -1, eta_b = +1 | reading of the paper's single chirality index |
"""

METRICS = """\
| quantity | compared value (consistent) | paper-literal (Eqs. 59-62), reported beside |
|---|---|---|
| actuation strain | stroke / loaded length at T_cold | Eq. 61: (delta(T1)-delta(T0)) / (L_c0 sin theta_c0), signed (contraction < 0) |
| effective stiffness | (dF/dL) L(T_cold) / (pi a^2) | Eq. 62: F L_c0 sin^2 theta_c0 / (pi a^2 delta(T0)) |
| actuation stress | blocked (isometric) force rise at L(T_cold) when heated, / (pi a^2) | Eq. 60: E_c eps_c |
| energy density W | sigma * eps (Eq. 59 with the two consistent values above) | Eq. 59: E_c eps_c^2 |
| recovery torque / bending moment | M_T^r-c, M_B^r-c (Eq. 55) at T_hot under the load | same |
"""


def _cell(x, digits=3):
    if isinstance(x, str):
        return x
    if x is None or not np.isfinite(x):
        return "n/a"
    return f"{x:.{digits}g}"


def write_report(ctx: Context, rows: list[Row], sens, elapsed: float) -> str:
    counts = {v: sum(r.verdict == v for r in rows) for v in VERDICTS}
    lines = [
        "# Reproduction of the paper's Sec. 5 claims",
        "",
        f"Generated by `tcp-muscle reproduce{' --quick' if ctx.quick else ''}` "
        f"(`tcp_muscle.paper.reproduce`) in {elapsed:.1f} s. "
        + ("**Reduced grid (--quick)**: coarse sweeps, values approximate. " if ctx.quick
           else "") +
        f"Verdicts: {counts['reproduced']} reproduced, {counts['qualitative trend only']} "
        f"qualitative trend only, {counts['not reproduced']} not reproduced "
        f"(of {len(rows)} rows).",
        "",
        "**Verdict rule.** *reproduced*: model within +-25 % of the paper (ratio 0.75-1.25) and "
        "every trend the claim states holds; *qualitative trend only*: trend and sign right, "
        "magnitude outside +-25 %; *not reproduced*: a stated trend or the sign fails, or the "
        "model cannot evaluate the claim. Trend-only claims (paper column in words) are "
        "reproduced when the trend holds; 'nearly equal' claims use +-10 %. Nothing was tuned "
        "to a claim.",
        "",
        "## Inputs",
        "",
        INPUTS,
        "## Metrics",
        "",
        METRICS,
        "## Claims",
        "",
        "| fig | claim | paper | model | unit | ratio | verdict | reason / notes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        note = r.reason.strip().rstrip(".")
        if r.literal:
            note += f" [paper-literal: {r.literal}]"
        lines.append(f"| {r.fig} | {r.claim} | {r.paper_text} | {_cell(r.model)} | {r.unit} | "
                     f"{_cell(r.ratio)} | {r.verdict} | {note.replace('|', '/')} |")
    labels, table = sens
    lines += [
        "",
        "## Sensitivity to the inputs the paper does not state",
        "",
        "Each column changes one input from the baseline (coil radius through the spring index; "
        "bias and coil angle relative to the preset's value; the load of the claim; the bending "
        "closure; the rope's extension-twist coupling). A failure name means the model reports "
        "that physical failure at that input (e.g. OverloadError: the rope surface strain "
        "exceeds `strain_limit` = 0.1)."
        + (" Quick mode: only a subset of claims, on reduced grids." if ctx.quick else
           " Sweep-based claims use the reduced grids here."),
        "",
        "| claim | paper | " + " | ".join(labels) + " |",
        "|---|---|" + "---|" * len(labels),
    ]
    for label, paper, vals in table:
        lines.append(f"| {label} | {paper:g} | " + " | ".join(_cell(v) for v in vals) + " |")
    lines += ["", "## Figures", ""]
    lines += [f"- `{f}`" for f in ctx.figures]
    text = "\n".join(lines) + "\n"
    with open(os.path.join(ctx.out, "reproduction.md"), "w", encoding="utf-8") as fh:
        fh.write(text)
    return text


def run(out_dir: str = "reproduction", quick: bool = False, progress: bool = True
        ) -> list[Row]:
    """Regenerate the figures and ``out_dir/reproduction.md``; return the rows."""
    t0 = time.perf_counter()
    os.makedirs(out_dir, exist_ok=True)
    ctx = Context(out_dir, quick, progress)
    rows: list[Row] = []
    for section in (fig12, fig13_14, fig15, fig16, fig17_21, fig18_22, fig19_23, fig20_24):
        rows += section(ctx)
    rows += conclusions(rows)
    sens = sensitivity(ctx)
    write_report(ctx, rows, sens, time.perf_counter() - t0)
    return rows

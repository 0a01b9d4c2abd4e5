"""An antagonistic pair: two TCP muscles on a pulley joint with inertia and damping
(:mod:`tcp_muscle.model.pulley`), each muscle under its own controller FMU, run in the
project's runtime.

The muscles are the isotonic native muscle FMU (load in, length out): each one's load
``F_load`` is its tendon's force, computed by the joint from the joint angle and the muscle's
length. Per sample of ``dt`` (Gauss-Seidel): each controller FMU gets its muscle's measured
length and reference and gives a power; the tendon forces at the joint's state and the
muscles' lengths are the muscles' loads for the step; the muscles step; the joint is
integrated over the step with the muscles' new lengths held. The coupling is explicit (the
load a muscle sees is the one of the step's start), so it is stable only while the tendon is
softer than the muscle (``k`` below the muscle's stiffness dF/dL, about 80-110 N/m for
``paper_3x3``): the loop gain of the lag is k / (dF/dL) (checked: ``ValueError``).

``python -m tcp_muscle.experiments.antagonistic DIR`` writes ``antagonistic_pair.png`` (the
example of docs/controller-fmu.md) into ``DIR``.
"""

from __future__ import annotations

import math
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

Reference = Callable[[np.ndarray], np.ndarray]


def muscle_stiffness(params, T: float, F: float, dF: float = 1e-3) -> float:
    """The muscle's stiffness dF/dL [N/m] at ``T`` [K] and load ``F`` [N] (central
    difference of the model's contraction)."""
    from tcp_muscle.controllers.prediction import prediction

    pr = prediction(params)
    dc = float(pr.contraction(T, F + dF)) - float(pr.contraction(T, F - dF))
    return abs(2 * dF / (pr.L0 * dc))


def stiffness_bound(params, F_pre: float, T_amb: float, T_max: float) -> float:
    """The muscle's smallest stiffness dF/dL [N/m] at the pretension ``F_pre`` [N] over the
    loop's temperatures (``T_amb`` and ``T_max`` - 5 K): the tendon stiffness of an explicitly
    coupled pair must stay below it."""
    return min(muscle_stiffness(params, T, F_pre) for T in (T_amb, T_max - 5.0))


def check_tendon(k: float, K_m: float) -> None:
    """``ValueError`` unless 0 < ``k`` < ``K_m`` [N/m] (:func:`stiffness_bound`)."""
    if not (0 < k < K_m):
        raise ValueError(f"tendon stiffness k = {k!r} N/m: allowed: (0, {K_m:.4g}) N/m, below "
                         "the muscle's stiffness (the explicit coupling's stability)")


def run_pair(duration: float, references: Sequence[Reference], params=None, *, dt: float = 0.2,
             r: float = 0.01, J: float = 2e-4, b: float = 2e-3, k: float = 40.0,
             F_pre: float = 0.981, T_amb: float = 298.15, T_max: float = 393.15,
             fmi_version: int = 3, workdir: Path | None = None) -> dict[str, np.ndarray]:
    """Run the pair for ``duration`` [s] with the contraction ``references`` of muscle 1 and
    muscle 2 (module docstring); the pulley of radius ``r`` [m], inertia ``J`` [kg m^2],
    damping ``b`` [N m s/rad], tendon stiffness ``k`` [N/m] and pretension ``F_pre`` [N]
    (each muscle's told load). Rows at the samples' starts: ``time`` [s], ``theta`` [rad],
    ``omega`` [rad/s], ``L1``, ``L2`` [m], ``F1``, ``F2`` [N], ``P1``, ``P2`` [W], ``T1``,
    ``T2`` [K], ``c1``, ``c2`` and ``ref1``, ``ref2`` [1]; shape (n,)."""
    from tcp_muscle.controllers.controller_fmu import FMUController, build_pid_fmu
    from tcp_muscle.fmu_build.core_build import build_native_fmu
    from tcp_muscle.model import presets
    from tcp_muscle.model import pulley as pl
    from tcp_muscle.runtime.plant import FMUPlant

    from .loop import make_controller

    p = params if params is not None else presets.paper_3x3()
    if len(references) != 2:
        raise ValueError(f"references: {len(references)} given; allowed: two (muscle 1, 2)")
    check_tendon(k, stiffness_bound(p, F_pre, T_amb, T_max))
    n = int(round(duration / dt))
    keys = ("time", "theta", "omega", "L1", "L2", "F1", "F2", "P1", "P2", "T1", "T2", "c1",
            "c2", "ref1", "ref2")
    rows: dict[str, Any] = {key: np.full(n, math.nan) for key in keys}
    with tempfile.TemporaryDirectory(prefix="tcpm_pair_", dir=workdir) as td:
        muscle = build_native_fmu(Path(td) / "m" / "TCPMuscle.fmu", p, fmi_version)
        ctrl_py = make_controller("pid", p, dt, T_max, None, T_amb, F_pre)
        cfmu = build_pid_fmu(Path(td) / "c" / "Controller.fmu", ctrl_py, fmi_version)
        start = {"T": T_amb, "T_amb": T_amb, "F_load": F_pre, "P_heat": 0.0}
        plants = [FMUPlant(muscle, start=start, outputs=("length", "contraction", "T"))
                  for _ in range(2)]
        ctrls = [FMUController.for_loop(cfmu, dt) for _ in range(2)]
        try:
            meas = [pm.measure() for pm in plants]
            L = (meas[0]["length"], meas[1]["length"])
            joint = pl.Pulley(r=r, J=J, b=b, k=k, F_pre=F_pre, L_ref=L)
            x = np.zeros(2)
            for i in range(n):
                t = i * dt
                u = [c.control(t, m, ref, T_amb) for c, m, ref in zip(ctrls, meas, references,
                                                                       strict=True)]
                F = pl.tendon_forces(joint, float(x[0]), L)
                truth = [pm.read("T", "contraction") for pm in plants]
                for key, v in (("time", t), ("theta", x[0]), ("omega", x[1]), ("L1", L[0]),
                               ("L2", L[1]), ("F1", F[0]), ("F2", F[1]), ("P1", u[0]),
                               ("P2", u[1]), ("T1", truth[0]["T"]), ("T2", truth[1]["T"]),
                               ("c1", truth[0]["contraction"]),
                               ("c2", truth[1]["contraction"]),
                               ("ref1", float(references[0](np.array([t]))[0])),
                               ("ref2", float(references[1](np.array([t]))[0]))):
                    rows[key][i] = v
                for pm, Fi, ui in zip(plants, F, u, strict=True):
                    pm.set_inputs(F_load=Fi, P_heat=ui)
                meas = [pm.step(dt) for pm in plants]
                L = (meas[0]["length"], meas[1]["length"])
                x = pl.step(joint, x, L, dt)
        finally:
            for pm in plants:
                pm.close()
            for c in ctrls:
                c.close()
    return rows


PAIR_KEYS = ("time", "theta", "omega", "L1", "L2", "F1", "F2", "P1", "P2", "T1", "T2", "c1",
             "c2", "ref1", "ref2")


def run_pair_jacobi(duration: float, references: Sequence[Reference], params=None, *,
                    dt: float = 0.2, r: float = 0.01, J: float = 2e-4, b: float = 2e-3,
                    k: float = 40.0, F_pre: float = 0.981, T_amb: float = 298.15,
                    T_max: float = 393.15, fmi_version: int = 3,
                    workdir: Path | None = None) -> dict[str, np.ndarray]:
    """:func:`run_pair` with the coupling of a Jacobi co-simulation master (ecos, libcosim):
    per sample every part steps from the values of the last exchange (the controllers from
    the muscles' lengths, the muscles with the commands and tendon forces, the joint with the
    lengths held), then the outputs read after the steps are passed on; a one-sample delay on
    every connection. The muscles run their Co-Simulation interface (as in a master). Rows
    after each step (``time`` = (k + 1) ``dt``; the keys of :func:`run_pair`; lengths,
    contractions and forces read after the exchange, as a master reads them; ``ref`` the
    reference the step used)."""
    from tcp_muscle.controllers.controller_fmu import FMUController, build_pid_fmu
    from tcp_muscle.fmu_build.core_build import build_native_fmu
    from tcp_muscle.model import presets
    from tcp_muscle.model import pulley as pl
    from tcp_muscle.runtime.plant import FMUPlant

    from .loop import make_controller

    p = params if params is not None else presets.paper_3x3()
    if len(references) != 2:
        raise ValueError(f"references: {len(references)} given; allowed: two (muscle 1, 2)")
    check_tendon(k, stiffness_bound(p, F_pre, T_amb, T_max))
    n = int(round(duration / dt))
    rows: dict[str, Any] = {key: np.full(n, math.nan) for key in PAIR_KEYS}
    with tempfile.TemporaryDirectory(prefix="tcpm_pair_", dir=workdir) as td:
        muscle = build_native_fmu(Path(td) / "m" / "TCPMuscle.fmu", p, fmi_version)
        ctrl_py = make_controller("pid", p, dt, T_max, None, T_amb, F_pre)
        cfmu = build_pid_fmu(Path(td) / "c" / "Controller.fmu", ctrl_py, fmi_version)
        start = {"T": T_amb, "T_amb": T_amb, "F_load": F_pre, "P_heat": 0.0}
        plants = [FMUPlant(muscle, start=start, outputs=("length", "contraction", "T"),
                           interface="CoSimulation") for _ in range(2)]
        ctrls = [FMUController.for_loop(cfmu, dt) for _ in range(2)]
        try:
            meas = [pm.measure() for pm in plants]
            L = (meas[0]["length"], meas[1]["length"])
            joint = pl.Pulley(r=r, J=J, b=b, k=k, F_pre=F_pre, L_ref=L)
            x = np.zeros(2)
            F = pl.tendon_forces(joint, 0.0, L)
            u = [0.0, 0.0]                      # the controllers' output before a step
            for pm, Fi, ui in zip(plants, F, u, strict=True):
                pm.set_inputs(F_load=Fi, P_heat=ui)
            for i in range(n):
                t = i * dt
                ref = [float(rf(np.array([t]))[0]) for rf in references]
                u = [c.control(t, m, rf, T_amb) for c, m, rf in zip(ctrls, meas, references,
                                                                     strict=True)]
                meas = [pm.step(dt) for pm in plants]
                x = pl.step(joint, x, L, dt)
                F = pl.tendon_forces(joint, float(x[0]), L)     # read before the exchange
                L = (meas[0]["length"], meas[1]["length"])
                for pm, Fi, ui in zip(plants, F, u, strict=True):
                    pm.set_inputs(F_load=Fi, P_heat=ui)
                after = [pm.read("length", "contraction", "T") for pm in plants]
                Fr = pl.tendon_forces(joint, float(x[0]), L)    # the joint's outputs now
                for key, v in (("time", (i + 1) * dt), ("theta", x[0]), ("omega", x[1]),
                               ("L1", after[0]["length"]), ("L2", after[1]["length"]),
                               ("F1", Fr[0]), ("F2", Fr[1]), ("P1", u[0]), ("P2", u[1]),
                               ("T1", after[0]["T"]), ("T2", after[1]["T"]),
                               ("c1", after[0]["contraction"]),
                               ("c2", after[1]["contraction"]), ("ref1", ref[0]),
                               ("ref2", ref[1])):
                    rows[key][i] = v
        finally:
            for pm in plants:
                pm.close()
            for c in ctrls:
                c.close()
    return rows


def example_references() -> tuple[Reference, Reference]:
    """The example's contraction references [1]: muscle 1 steps from -0.05 to 0.02 at 20 s and
    to -0.04 at 80 s, muscle 2 mirrored about -0.03 (co-contraction held)."""
    def ref1(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        return np.where(t < 20.0, -0.05, np.where(t < 80.0, 0.02, -0.04))

    def ref2(t: np.ndarray) -> np.ndarray:
        return -0.06 - ref1(t)

    return ref1, ref2


TITLE = ("antagonistic pair: two paper_3x3 muscle FMUs on a pulley (r = 10 mm, J = 2e-4 kg m², "
         "b = 2e-3 N m s,\ntendons 40 N/m, 0.981 N pretension), one PID controller FMU each")


def plot_pair(d: dict[str, np.ndarray], path: Path, title: str = TITLE) -> Path:
    """The rows ``d`` of a pair run (:func:`run_pair` or a master's) as ``path``: angle,
    contractions, tendon forces, powers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    axs[0, 0].plot(d["time"], d["theta"], "k")
    axs[0, 0].set_ylabel("joint angle θ [rad]")
    for i, c in ((1, "C0"), (2, "C3")):
        axs[0, 1].plot(d["time"], d[f"c{i}"], c, label=f"muscle {i}")
        axs[0, 1].plot(d["time"], d[f"ref{i}"], c + "--", lw=0.8)
        axs[1, 0].plot(d["time"], d[f"F{i}"], c, label=f"tendon {i}")
        axs[1, 1].plot(d["time"], d[f"P{i}"], c, label=f"controller {i}")
    axs[0, 1].set_ylabel("contraction [1] (dashed: reference)")
    axs[1, 0].set_ylabel("tendon force [N]")
    axs[1, 1].set_ylabel("heating power [W]")
    for a in axs.ravel():
        a.grid(alpha=0.3)
    for a in (axs[0, 1], axs[1, 0], axs[1, 1]):
        a.legend(fontsize=8)
    for a in axs[1]:
        a.set_xlabel("time [s]")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_figure(out: Path, duration: float = 140.0) -> Path:
    """The example (:func:`example_references`, the defaults of :func:`run_pair`) as
    ``out/antagonistic_pair.png``: angle, contractions, tendon forces, powers."""
    return plot_pair(run_pair(duration, example_references()), out / "antagonistic_pair.png")


if __name__ == "__main__":  # pragma: no cover
    print(write_figure(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/figures")))

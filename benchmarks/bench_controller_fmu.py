"""Benchmark of the controller FMUs (the PID and the MPC of ``tcp-muscle track`` in C), every
ratio measured in one run (the MPC's rows: :func:`mpc_rows`).

The standard scenario (library plant, seed 0) is run once with the Python PID
(:func:`~tcp_muscle.experiments.loop.run_loop`), which records the controller's time per
sample and the measured length and reference it was given at every sample. The same inputs
are then replayed through the controller FMU's host binary by a C driver
(``controller_step.c``: set ``length`` and ``contraction_ref``, ``fmi3DoStep``, get the
command; no interpreter in between), in a loop up to 1e5 samples (1e4 with ``quick``): the
step's p50 and p99 against the Python PID's, and the driver's peak resident memory after
1e3 samples and at the end (its timing array is allocated and touched before the first
step, so any growth is the FMU's).

``python -m tcp_muscle.benchmarks.bench_controller_fmu`` prints the table; ``tcp-muscle
bench`` includes it.
"""

from __future__ import annotations

import subprocess
import tempfile
import time
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
DT = 0.2          # [s] the sample time the driver steps with (the FMU's, compiled in)


def record_standard(params=None) -> dict[str, Any]:
    """The standard scenario under the Python PID (library plant, seed 0): the controller's
    inputs per sample, ``length`` [m] and ``contraction_ref`` [1], its command ``u`` [W] and
    time per sample ``seconds`` [s] (the first, which includes set-up, left out), shape (n,);
    and the controller (``controller``)."""
    from tcp_muscle.experiments.loop import make_controller, make_plant, run_loop
    from tcp_muscle.experiments.scenarios import standard_for
    from tcp_muscle.model import presets

    p = params if params is not None else presets.paper_3x3()
    sc = standard_for(p)
    ctrl = make_controller("pid", p, DT, 393.15, None, sc.T_amb, sc.load)
    seen: list[tuple[float, float]] = []
    inner = ctrl.control

    def control(t, meas, reference, T_amb=None):
        seen.append((float(meas["length"]), float(reference(np.array([t]))[0])))
        return inner(t, meas, reference, T_amb)

    ctrl.control = control                              # the recording wrapper
    plant = make_plant("library", p, sc.T_amb, sc.T_amb, sc.load, 1e-5, 0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run_loop(plant, ctrl, sc.reference, sc.duration, DT, sc.load, sc.load_steps,
                     sc.T_amb)
    finally:
        close = getattr(plant, "close", None)
        if close:
            close()
    ins = np.asarray(seen)
    return dict(length=ins[:, 0], contraction_ref=ins[:, 1],
                u=np.asarray([row["u"] for row in ctrl.log]),
                seconds=np.asarray(ctrl.solve_times[1:]), controller=ctrl)


def record_standard_mpc(params=None, solver: str = "gn") -> dict[str, Any]:
    """The standard scenario under the Python MPC of ``track --controller mpc`` (``solver``,
    library plant, seed 0), as :func:`record_standard`: the inputs per sample, the commands
    ``u`` [W], the MPC's solve time per sample ``seconds`` [s] (its first left out) and the
    controller."""
    from tcp_muscle.experiments.loop import make_controller, make_plant, run_loop
    from tcp_muscle.experiments.scenarios import standard_for
    from tcp_muscle.model import presets

    p = params if params is not None else presets.paper_3x3()
    sc = standard_for(p)
    ctrl = make_controller("mpc", p, DT, 393.15, None, sc.T_amb, sc.load, solver=solver)
    fresh = make_controller("mpc", p, DT, 393.15, None, sc.T_amb, sc.load)
    seen: list[tuple[float, float]] = []
    cpu: list[float] = []
    inner = ctrl.control

    def control(t, meas, reference, T_amb=None):
        seen.append((float(meas["length"]), float(reference(np.array([t]))[0])))
        t0 = time.thread_time()
        u = inner(t, meas, reference, T_amb)
        cpu.append(time.thread_time() - t0)
        return u

    ctrl.control = control                              # the recording wrapper
    plant = make_plant("library", p, sc.T_amb, sc.T_amb, sc.load, 1e-5, 0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run_loop(plant, ctrl, sc.reference, sc.duration, DT, sc.load, sc.load_steps,
                     sc.T_amb)
    finally:
        plant.close()
    ins = np.asarray(seen)
    return dict(length=ins[:, 0], contraction_ref=ins[:, 1],
                u=np.asarray([row["u"] for row in ctrl.log]),
                seconds=np.asarray(ctrl.solve_times[1:]), cpu_seconds=np.asarray(cpu[1:]),
                controller=ctrl, fresh=fresh)


def mpc_rows(quick: bool = False) -> list[dict]:
    """The MPC controller FMU's rows: the standard scenario under the Python MPC (solver
    "gn": the Gauss-Newton iterations with qpOASES) records the inputs, the MPC's solve time
    per sample (wall clock) and the whole sample's thread CPU time (``control``: EKF and
    solve). The FMU built from a fresh controller of the same settings with the scenario's
    reference as its preview table replays the recorded inputs in the C driver, one pass of
    the 1200 samples per process (each pass the run itself), in 5 processes (2 with
    ``quick``), timed by the wall clock and by the thread's CPU time (on a loaded machine the
    wall clock's p99 is another process's time slice): the median over the passes of each
    pass's p50 and p99. doStep is the whole sample (the EKF's update and prediction, the
    limits, the solve). Memory: the FMU without a table over 1e5 samples (1e4 with ``quick``;
    the recording repeats, each repetition a jump of the measured length back to the cold
    start)."""
    from tcp_muscle.controllers.controller_fmu import build_mpc_fmu, preview_table
    from tcp_muscle.experiments.scenarios import standard_for

    n = 10_000 if quick else 100_000
    passes = 2 if quick else 5
    rec = record_standard_mpc()
    sc = standard_for(rec["controller"].mpc.params)
    table = preview_table(sc.reference, sc.duration + 40.0, DT, sc.reference.steps)
    with tempfile.TemporaryDirectory(prefix="tcpm_bench_mpcctl_") as tmp:
        td = Path(tmp)
        inputs = write_inputs(rec, td / "inputs.txt")
        wall, cpu = _driver(td), _driver(td, cpu_time=True)
        fmu = build_mpc_fmu(td / "ctrl" / "Controller.fmu", rec["fresh"], 3, reference=table)
        m = len(rec["length"])
        runs = {k: [step_times(fmu, inputs, m, td, exe) for _ in range(passes)]
                for k, exe in (("wall", wall), ("cpu", cpu))}
        hold = build_mpc_fmu(td / "hold" / "Controller.fmu", rec["fresh"], 3)
        mem = step_times(hold, inputs, n, td, wall)

    def med(kind: str, q: str) -> float:
        return float(np.median([r[q] for r in runs[kind]]))

    py50, py99 = (float(np.percentile(rec["seconds"], q)) * 1e9 for q in (50, 99))
    pc50, pc99 = (float(np.percentile(rec["cpu_seconds"], q)) * 1e9 for q in (50, 99))
    rows = []
    for kind, base50, base99, what in (
            ("cpu", pc50, pc99, "Python MPCController.control per sample (EKF + solve), "
             "thread CPU time"),
            ("wall", py50, py99, "Python MPC solve per sample (gn, qpOASES), wall clock")):
        p50, p99 = med(kind, "p50_ns"), med(kind, "p99_ns")
        rows += [dict(name=f"MPC controller FMU doStep p50 ({kind} time, C driver)",
                      value=p50 / 1e3, unit="us", target="<= 200", baseline=what,
                      baseline_value=base50 / 1e3, ratio=base50 / p50),
                 dict(name=f"MPC controller FMU doStep p99 ({kind} time, C driver)",
                      value=p99 / 1e3, unit="us", target="<= 500", baseline=what + ", p99",
                      baseline_value=base99 / 1e3, ratio=base99 / p99)]
    rows += [
        dict(name="MPC controller FMU speed-up over the Python MPC's solve (p50, wall)",
             value=py50 / med("wall", "p50_ns"), unit="x", target=">= 5", baseline="",
             baseline_value=None, ratio=None),
        dict(name=f"MPC controller FMU peak RSS after {n:.0e} steps",
             value=mem["rss_end_kb"] / 1e3, unit="MB", target="<= 1.05x",
             baseline="peak RSS after 1e3 steps", baseline_value=mem["rss_1e3_kb"] / 1e3,
             ratio=mem["rss_end_kb"] / mem["rss_1e3_kb"])]
    return rows


def _driver(td: Path, cpu_time: bool = False) -> Path:
    """The C driver ``controller_step.c`` compiled into ``td``; ``cpu_time``: timing the
    thread's CPU time (``CLOCK_THREAD_CPUTIME_ID``) instead of the monotonic clock, so that
    another process's time slice on a loaded machine does not enter a step's time."""
    from tcp_muscle.fmu_build.core_build import fmi_headers

    exe = td / ("controller_step_cpu" if cpu_time else "controller_step")
    clock = ["-DSAMPLE_CLOCK=CLOCK_THREAD_CPUTIME_ID"] if cpu_time else []
    subprocess.run(["cc", "-O2", *clock, f"-I{fmi_headers()}", str(HERE / "controller_step.c"),
                    "-o", str(exe), "-ldl", "-lm"], check=True)
    return exe


def write_inputs(rec: dict[str, Any], path: Path) -> Path:
    """The recorded inputs as the driver's text file (one ``length contraction_ref`` line per
    sample, exact decimal representations)."""
    path.write_text("".join(f"{float(a)!r} {float(b)!r}\n"
                            for a, b in zip(rec["length"], rec["contraction_ref"],
                                                strict=True)))
    return path


def step_times(fmu: Path, inputs: Path, n: int, td: Path, exe: Path | None = None
               ) -> dict[str, float]:
    """The C driver (compiled into ``td`` unless ``exe``) over ``inputs`` for ``n`` >= 1000
    samples: ``p50_ns``, ``p99_ns``, ``rss_1e3_kb``, ``rss_end_kb``, ``sum`` (the sum of
    the commands [W])."""
    from fmpy import read_model_description

    exe = exe or _driver(td)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    x = td / "x"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(x)
    lib = x / "binaries" / "x86_64-linux" / f"{md.coSimulation.modelIdentifier}.so"
    r = subprocess.run([str(exe), str(lib), md.guid, str(vr["length"]),
                        str(vr["contraction_ref"]), str(vr["P_heat"]), str(inputs), str(n)],
                       capture_output=True, text=True, timeout=600)
    line = next((s for s in r.stdout.splitlines() if s.startswith("STEPS")), None)
    if r.returncode != 0 or line is None:
        raise RuntimeError(f"controller_step failed ({r.returncode}): {r.stdout} {r.stderr}")
    _, _, p50, p99, rss1, rss2, total = line.split()
    return dict(p50_ns=float(p50), p99_ns=float(p99), rss_1e3_kb=float(rss1),
                rss_end_kb=float(rss2), sum=float(total))


def run(quick: bool = False) -> list[dict]:
    """Record the scenario, build the FMU, time it; rows in the format of ``tcp-muscle
    bench``."""
    from tcp_muscle.controllers.controller_fmu import build_pid_fmu

    n = 10_000 if quick else 100_000
    rec = record_standard()
    py_s = rec["seconds"]
    with tempfile.TemporaryDirectory(prefix="tcpm_bench_ctrl_") as tmp:
        td = Path(tmp)
        inputs = write_inputs(rec, td / "inputs.txt")
        fmu = build_pid_fmu(td / "ctrl" / "Controller.fmu", rec["controller"], 3)
        c = step_times(fmu, inputs, n, td)
    py50, py99 = float(np.median(py_s)) * 1e9, float(np.percentile(py_s, 99)) * 1e9
    return [
        dict(name="controller FMU doStep p50 (PID, C driver)", value=c["p50_ns"] / 1e3,
             unit="us", target="<= 200", baseline="Python PID per sample, same inputs",
             baseline_value=py50 / 1e3, ratio=py50 / c["p50_ns"]),
        dict(name="controller FMU doStep p99 (PID, C driver)", value=c["p99_ns"] / 1e3,
             unit="us", target="<= 500", baseline="Python PID per sample p99",
             baseline_value=py99 / 1e3, ratio=py99 / c["p99_ns"]),
        dict(name="controller FMU speed-up over Python PID (p50)", value=py50 / c["p50_ns"],
             unit="x", target=">= 5", baseline="", baseline_value=None, ratio=None),
        dict(name=f"controller FMU peak RSS after {n:.0e} steps", value=c["rss_end_kb"] / 1e3,
             unit="MB", target="<= 1.05x", baseline="peak RSS after 1e3 steps",
             baseline_value=c["rss_1e3_kb"] / 1e3, ratio=c["rss_end_kb"] / c["rss_1e3_kb"]),
    ] + mpc_rows(quick)


def main() -> int:
    from tcp_muscle.benchmarks.suite import format_table

    print(format_table(run()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

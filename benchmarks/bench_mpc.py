"""Benchmark of the contraction NMPC against its targets, and against do-mpc in the same run.

Run: ``python benchmarks/bench_mpc.py [--quick] [--no-dompc]`` (prints a table); ``run()``
returns the rows for ``tcp-muscle bench``. Every controller runs the same closed loop (standard
scenario, the muscle FMU as plant, the same EKF, seed 0):

* ``pid``: the SIMC-tuned PI baseline (RMSE reference);
* ``mpc-gn``: this project's NMPC, Gauss-Newton SQP on the condensed problem with qpOASES
  (the default);
* ``mpc-gn-natural``: the same MPC with the ``natural`` heat loss (natural convection and
  radiation, ``Params(heat_loss_model="natural")``) in the prediction and in the FMU plant:
  the temperatures are then nonlinear in the power, and Gauss-Newton linearises them along
  the plan as well; the linear MPC solves the same samples in the same run
  (:class:`ShadowSolves`), the baseline of its solve time;
* ``mpc-sqpmethod`` / ``mpc-ipopt``: the same NLP through CasADi ``sqpmethod`` (qpOASES) and
  IPOPT, for the solver choice;
* ``bound-causal`` / ``bound-clairvoyant``: not controllers but the offline optimum of the
  same run under the same limits (:func:`tcp_muscle.controllers.bound.tracking_bound`): the
  best RMSE any controller can reach when it learns of the load change as it happens, and
  when it is told in advance;
* ``do-mpc``: do-mpc 5 formulating the same problem: the same CasADi prediction (discrete
  model: the exact thermal step and the unrolled-Newton contraction), the same horizon length
  (uniform grid at the sample time, do-mpc's only grid), the same tracking weight per second,
  move penalty per move and L1-softened temperature limit, IPOPT as do-mpc sets it up.

Targets: MPC RMSE <= 0.5 x PID RMSE; median solve <= 2 ms, p95 <= 10 ms; >= 5x faster median
solve than do-mpc at equal or better RMSE; zero temperature-limit violations; with the natural
heat loss, median solve <= 1.5 ms (beside the linear one of the same run).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import platform
import time
import warnings

import numpy as np


class DoMPCController:
    """do-mpc's MPC with the project's EKF, as a loop controller (same interface as
    :class:`tcp_muscle.controllers.mpc.MPCController`)."""

    name = "do-mpc"

    def __init__(self, params, dt, T_max, P_max, T_amb, F0, horizon, settings, ekf):
        import casadi as ca

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc

        from tcp_muscle.controllers.prediction import prediction

        pr = prediction(params)
        s = settings
        self.N = int(round(horizon / dt))
        model = do_mpc.model.Model("discrete", "SX")
        T = model.set_variable("_x", "T")
        P = model.set_variable("_u", "P")
        model.set_variable("_tvp", "r")
        F = model.set_variable("_tvp", "F")
        model.set_rhs("T", pr.step(T, P, T_amb, dt))
        y = pr.contraction(T, F)
        model.set_expression("y", y)
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = self.N
        mpc.settings.t_step = dt
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "print_time": False,
                                    "ipopt.sb": "yes"}
        # same weight per second of tracking error as the project's MPC (w_j = h_j N_u / H)
        n_u = settings.n_moves
        wk = dt * n_u / horizon
        e = (model.aux["y"] - model.tvp["r"]) / s.y_scale
        mpc.set_objective(lterm=wk * e**2, mterm=wk * e**2)
        mpc.set_rterm(P=s.w_du / P_max**2)
        mpc.bounds["lower", "_u", "P"] = 0.0
        mpc.bounds["upper", "_u", "P"] = P_max
        mpc.set_nl_cons("T_limit", model.x["T"], ub=T_max - s.T_margin, soft_constraint=True,
                        penalty_term_cons=s.rho)
        tvp = mpc.get_tvp_template()
        self._tvp = tvp
        self._ref = None
        self._t = 0.0
        self._F = F0

        def tvp_fun(t_now):
            ts = self._t + dt * np.arange(self.N + 1)
            rr = self._ref(ts) if self._ref is not None else np.zeros(len(ts))
            for k in range(self.N + 1):
                tvp["_tvp", k, "r"] = rr[k]
                tvp["_tvp", k, "F"] = self._F
            return tvp

        mpc.set_tvp_fun(tvp_fun)
        # do-mpc's setup calls np.any on a casadi value (casadi's FutureWarning, issue #2959)
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
            mpc.setup()
        mpc.x0 = np.array([[T_amb]])
        mpc.set_initial_guess()
        self.mpc = mpc
        self.ekf = ekf
        self.P_max = P_max
        self.solve_times: list[float] = []
        self.log: list[dict] = []
        self.P_prev = 0.0
        del ca

    def control(self, t, meas, reference, T_amb=None):
        est = self.ekf.update(meas)
        self._ref, self._t, self._F = reference, t, max(est["F"], 0.0)
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            u = self.mpc.make_step(np.array([[est["T"]]]))
        self.solve_times.append(time.perf_counter() - t0)
        P = float(np.clip(float(np.asarray(u).ravel()[0]), 0.0, self.P_max))
        self.ekf.predict(P, T_amb)
        self.P_prev = P
        self.log.append({"T_est": est["T"], "F_est": est["F"], "status": "ok"})
        return P


class ShadowSolves:
    """A loop controller that also times a second MPC on the same samples: after each of the
    controller's solves, ``shadow`` solves the problem of that sample (the controller's
    estimate, reference, previous power, heat-flow estimate and first temperature limit).
    The two solve times then come from one run, interleaved sample by sample, so the machine's
    load weighs on both alike."""

    def __init__(self, ctrl, shadow):
        self.ctrl, self.shadow = ctrl, shadow
        self.name, self.solve_times, self.log = ctrl.name, ctrl.solve_times, ctrl.log
        self.shadow_times: list[float] = []

    def control(self, t, meas, reference, T_amb=None):
        P_prev = self.ctrl.P_prev
        u = self.ctrl.control(t, meas, reference, T_amb)
        lg = self.ctrl.log[-1]
        res = self.shadow.solve(lg["T_est"], max(lg["F_est"], 0.0),
                                reference(t + self.shadow.out_times), P_prev, T_amb,
                                d=lg["d_est"], T_limit=lg["T_limit"])
        self.shadow_times.append(res.solve_time)
        return u


def _run_one(name, params, sc, fmu, dt=0.2, T_max=393.15, shadow=None):
    from tcp_muscle.controllers.estimator import EKF
    from tcp_muscle.controllers.mpc import MPCSettings, default_grid
    from tcp_muscle.controllers.prediction import prediction
    from tcp_muscle.controllers.settings import default_power_limit
    from tcp_muscle.experiments.loop import make_controller, make_plant, run_loop, summarize

    pr = prediction(params)
    T_amb = sc.T_amb
    P_max = default_power_limit(params, T_max, T_amb)
    if name == "pid":
        ctrl = make_controller("pid", params, dt, T_max, P_max, T_amb, sc.load)
    elif name == "mpc-gn-natural":
        ctrl = make_controller("mpc", params, dt, T_max, P_max, T_amb, sc.load, solver="gn")
    elif name.startswith("mpc-"):
        ctrl = make_controller("mpc", params, dt, T_max, P_max, T_amb, sc.load,
                               solver=name[4:])
    elif name == "do-mpc":
        s = MPCSettings()
        grid = default_grid(dt, tau=pr.tau)
        s.n_moves = len(grid)
        ekf = EKF(params, T0=T_amb, F0=sc.load, dt=dt, T_amb=T_amb)
        ctrl = DoMPCController(params, dt, T_max, P_max, T_amb, sc.load, float(grid.sum()), s,
                               ekf)
    else:
        raise ValueError(name)
    if shadow is not None:
        ctrl = ShadowSolves(ctrl, shadow)
    plant = make_plant("fmu", params, T_amb, T_amb, sc.load, 1e-5, 0, fmu)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tr = run_loop(plant, ctrl, sc.reference, sc.duration, dt, sc.load, sc.load_steps,
                          T_amb, L0=pr.L0)
    finally:
        plant.close()
    wall = time.perf_counter() - t0
    s = summarize(tr, T_max, P_max, dt, params, sc.load_steps, name)
    st = np.asarray(ctrl.solve_times[1:]) * 1e3        # the first call includes set-up
    extra = {}
    if shadow is not None:
        sh = np.asarray(ctrl.shadow_times[1:]) * 1e3
        extra = {"shadow_p50_ms": float(np.median(sh)), "shadow_p95_ms":
                 float(np.percentile(sh, 95))}
    return extra | {"name": name, "rmse": s["rmse"],
                    "max_abs_error_settled": s["max_abs_error_settled"],
            "max_temperature": s["max_temperature"], "limit_violations": s["limit_violations"],
            "energy_J": s["energy_J"], "solve_p50_ms": float(np.median(st)),
            "solve_p95_ms": float(np.percentile(st, 95)), "solve_max_ms": float(st.max()),
            "wall_s": wall}


def _bound_row(params, sc, mode: str) -> dict:
    from tcp_muscle.controllers.bound import tracking_bound

    t0 = time.perf_counter()
    b = tracking_bound(params, sc.reference, sc.duration, 0.2, sc.load, sc.load_steps,
                       mode=mode)
    nan = float("nan")
    return {"name": f"bound-{mode}", "rmse": b.rmse, "max_abs_error_settled": nan,
            "max_temperature": float(np.max(b.T)), "limit_violations": 0,
            "energy_J": float(np.sum(b.P) * 0.2), "solve_p50_ms": nan, "solve_p95_ms": nan,
            "solve_max_ms": nan, "wall_s": time.perf_counter() - t0,
            "scenario_s": sc.duration}


def run(quick: bool = False, dompc: bool = True, solvers: bool = True,
        progress=None) -> list[dict]:
    """Run the comparison; ``quick`` shortens the standard scenario to 100 s. ``progress``, if
    given, is called with the name of each run as it starts."""
    from tcp_muscle.experiments.loop import fmu_for
    from tcp_muscle.experiments.scenarios import scenario
    from tcp_muscle.model import presets

    p = presets.paper_3x3()
    p_natural = p.replace(heat_loss_model="natural")
    fmu = fmu_for(p)
    names = ["pid", "mpc-gn", "mpc-gn-natural"]
    if solvers:
        names += ["mpc-sqpmethod", "mpc-ipopt"]
    if dompc:
        names.append("do-mpc")
    rows = []
    for mode in ("causal", "clairvoyant"):
        if progress:
            progress(f"bound-{mode}")
        sc = scenario("standard", 100.0 if quick else None)
        rows.append(_bound_row(p, sc, mode))
    for n in names:
        if progress:
            progress(n)
        # the sqpmethod / IPOPT variants (the solver choice) always run the first 100 s: they
        # reach the same optimum and are 100-200x slower per solve
        short = quick or n in ("mpc-sqpmethod", "mpc-ipopt")
        sc = scenario("standard", 100.0 if short else None)
        if n == "mpc-gn-natural":
            # the linear MPC solves the same samples in the same run (interleaved)
            from tcp_muscle.controllers.mpc import MPC

            linear = MPC(p, T_max=393.15, T_amb=sc.T_amb)
            row = _run_one(n, p_natural, sc, fmu_for(p_natural), shadow=linear)
        else:
            row = _run_one(n, p, sc, fmu)
        row["scenario_s"] = sc.duration
        rows.append(row)
    by = {r["name"]: r for r in rows}
    gn = by["mpc-gn"]
    for r in rows:
        r["rmse_vs_pid"] = r["rmse"] / by["pid"]["rmse"] if r["scenario_s"] == \
            by["pid"]["scenario_s"] else float("nan")
        r["speedup_vs_this"] = r["solve_p50_ms"] / gn["solve_p50_ms"] if r["name"] != "pid" \
            and not r["name"].startswith("bound") else float("nan")
    return rows


def _table(rows):
    cols = ["name", "scenario_s", "rmse", "rmse_vs_pid", "max_abs_error_settled", "max_temperature",
            "limit_violations", "energy_J", "solve_p50_ms", "solve_p95_ms", "solve_max_ms",
            "speedup_vs_this", "wall_s"]
    head = " | ".join(cols)
    lines = [head, "-" * len(head)]
    for r in rows:
        cells = []
        for c in cols:
            v = r[c]
            cells.append(v if isinstance(v, str) else f"{v:.6g}" if c in ("rmse", "energy_J")
                         else f"{v:.4g}")
        lines.append(" | ".join(cells))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="100 s of the standard scenario")
    ap.add_argument("--no-dompc", action="store_true", help="skip the do-mpc comparison")
    ap.add_argument("--no-solvers", action="store_true",
                    help="skip the sqpmethod / IPOPT variants")
    a = ap.parse_args(argv)
    rows = run(a.quick, not a.no_dompc, not a.no_solvers)
    print(f"# bench_mpc on {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}")
    print(_table(rows))
    by = {r["name"]: r for r in rows}
    gn = by["mpc-gn"]
    print(f"\ntargets: rmse_vs_pid {gn['rmse_vs_pid']:.3f} (<= 0.5); p50 {gn['solve_p50_ms']:.3g}"
          f" ms (<= 2); p95 {gn['solve_p95_ms']:.3g} ms (<= 10); violations "
          f"{gn['limit_violations']} (0)")
    if "mpc-gn-natural" in by:
        nat = by["mpc-gn-natural"]
        print(f"natural heat loss: p50 {nat['solve_p50_ms']:.3g} ms (<= 1.5) = "
              f"{nat['solve_p50_ms'] / nat['shadow_p50_ms']:.2f} x the linear MPC's "
              f"{nat['shadow_p50_ms']:.3g} ms on the same samples; RMSE "
              f"{nat['rmse']:.4g}; violations {nat['limit_violations']} (0)")
    if "bound-causal" in by:
        b = by["bound-causal"]
        print(f"best any controller can reach (load learnt when it changes): RMSE "
              f"{b['rmse']:.5g} = {b['rmse_vs_pid']:.3f} x PID; MPC / bound "
              f"{gn['rmse'] / b['rmse']:.4f}; told of the load in advance: "
              f"{by['bound-clairvoyant']['rmse_vs_pid']:.3f} x PID")
    if "do-mpc" in by:
        d = by["do-mpc"]
        print(f"do-mpc: {d['solve_p50_ms'] / gn['solve_p50_ms']:.1f}x slower median "
              f"(>= 5); RMSE {gn['rmse']:.4g} vs do-mpc {d['rmse']:.4g} (<=)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

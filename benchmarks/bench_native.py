"""Benchmark of the native FMU backend, every ratio measured in one run.

* FMU cycle (fmi3SetTime + fmi3SetContinuousStates with a new T, the derivative, all outputs)
  of the native FMU against a trivial one-state C FMU written for the benchmark (the same FMI
  layer, build and compiler flags, variables and linear thermal ODE, constant outputs:
  ``native_trivial_model.c``), measured by a C driver (``native_cycle.c``: no interpreter in
  between; the FMUs in alternating rounds a few milliseconds apart: a ratio is the median
  over the rounds of the ratio within a round, so that the machine's speed, which changes
  from second to second on a shared host, cancels; the row gives the ratios' interquartile
  range (``ratio_range``), and the values are the median rounds) and through fmpy's
  low-level API; the Python-backed FMU's cycle by the same C driver. With valgrind on the
  PATH also the instructions per cycle (callgrind, repeatable on a busy machine: the
  difference of two run lengths, so start-up cancels).
* the same cycle with the natural-convection heat loss (``heat_loss_model="natural"`` with its
  defaults: the blended convection of the coil, radiation with the helix's self view factor)
  against the linear one (time and instructions), and with the natural heat loss and two
  thermal nodes (``thermal_nodes="two"``: both states set, both derivatives) against the
  one-node linear one, and of the native isometric FMU (length_set held, the force solved
  for) against the isotonic one (C driver and callgrind instructions);
* fmpy Model Exchange (CVode) 1000 s, output every 0.1 s, heating input: the native and the
  Python-backed FMU against the trivial C FMU (``bench_fmu.py``);
* the thermal right-hand side alone (``gen_rhs`` of the FMU's generated C, compiled as its
  binary is, by ``native_rhs_latency.c``), natural heat loss against linear: its latency
  (dependent calls) and throughput (independent calls). The FMU cycle pays about the
  throughput difference (the heat-loss chain overlaps little with the coil equilibrium), so
  this row says how much of the natural cycle's extra time is the heat-loss chain itself.
  The latency row depends on the history of the process (the same function measured 42 or
  59 ns after different predecessors in one process: the store-to-load dependency through
  the arguments), so it is measured in a process of its own.

``python -m tcp_muscle.benchmarks.bench_native`` prints the table; ``tcp-muscle bench`` includes it.
"""

from __future__ import annotations

import re
import shutil
import statistics
import subprocess
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _driver(td: Path) -> Path:
    from tcp_muscle.fmu_build.core_build import fmi_headers

    exe = td / "native_cycle"
    subprocess.run(["cc", "-O2", f"-I{fmi_headers()}", str(HERE / "native_cycle.c"), "-o",
                    str(exe), "-ldl"], check=True)
    return exe


def _driver_args(fmu: Path) -> tuple[list[str], list[str]]:
    """The driver's arguments before N and after it (output references) for the ME binary."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    d = fmu.with_suffix("")
    if not d.exists():
        with zipfile.ZipFile(fmu) as z:
            z.extractall(d)
    so = d / "binaries" / "x86_64-linux" / f"{md.modelExchange.modelIdentifier}.so"
    outs = [str(v.valueReference) for v in md.modelVariables if v.causality == "output"]
    return [str(so), md.guid, (d / "resources").as_uri()], outs


def _cycle_c(exe: Path, fmu: Path, n: int) -> float:
    """Median ns per cycle of the FMU's ME binary, in C."""
    head, outs = _driver_args(fmu)
    r = subprocess.run([str(exe), *head, str(n), *outs], capture_output=True, text=True,
                       timeout=600)
    line = next((x for x in r.stdout.splitlines() if x.startswith("CYCLE_NS")), None)
    if r.returncode != 0 or line is None:
        raise RuntimeError(f"cycle driver failed on {fmu.name}: {r.stdout} {r.stderr}")
    return float(line.split()[1])


def _rhs_times(fmu: Path, p, td: Path) -> dict[str, float]:
    """``{"latency", "throughput"}`` [ns] of the FMU's ``gen_rhs`` (``native_rhs_latency.c``
    linked with the FMU's ``sources/tcpm_gen.c``, compiled as the FMU's binary is: ``zig cc``
    for the host's platform, -O2 -fno-math-errno; the host's cc without zig)."""
    from tcp_muscle.fmu_build.platforms import PLATFORMS, host_platform, zig_cc

    _driver_args(fmu)   # extracts the FMU
    src = fmu.with_suffix("") / "sources"
    exe = td / f"rhs_{fmu.parent.name}"
    flags = ["-O2", "-fno-math-errno", f"-I{src}", str(HERE / "native_rhs_latency.c"),
             str(src / "tcpm_gen.c"), "-o", str(exe), "-lm"]
    try:
        cmd = [*zig_cc(), "-target", PLATFORMS[host_platform() or "x86_64-linux"].zig_target,
               *flags]
    except RuntimeError:
        cmd = ["cc", *flags]
    subprocess.run(cmd, check=True, capture_output=True)
    r = subprocess.run([str(exe), *(repr(float(getattr(p, k))) for k in
                                    ("density", "specific_heat", "h_conv", "surface_factor"))],
                       capture_output=True, text=True, timeout=600, check=True)
    got = dict(line.split()[:2] for line in r.stdout.splitlines())
    return {"latency": float(got["RHS_LATENCY_NS"]),
            "throughput": float(got["RHS_THROUGHPUT_NS"])}


def paired_ratio(values: Sequence[float], baselines: Sequence[float]
                 ) -> tuple[float, float, float]:
    """(median, first quartile, third quartile) [1] of the ratios values[i] / baselines[i] of
    measurements taken in the same round (module docstring)."""
    if len(values) != len(baselines) or not values:
        raise ValueError(f"paired_ratio needs equally many values and baselines, >= 1; got "
                         f"{len(values)} and {len(baselines)}")
    r = sorted(v / b for v, b in zip(values, baselines, strict=True))
    if len(r) == 1:
        return r[0], r[0], r[0]
    q1, _, q3 = statistics.quantiles(r, n=4, method="inclusive")
    return statistics.median(r), q1, q3


def _instructions(exe: Path, fmu: Path, td: Path) -> float | None:
    """Instructions per cycle under callgrind: (I(1200) - I(200)) / (5 x 1000), or None."""
    if not shutil.which("valgrind"):
        return None
    head, outs = _driver_args(fmu)
    total = []
    for n in (200, 1200):
        out = td / f"callgrind.{fmu.parent.name}.{n}"
        r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                            str(exe), *head, str(n), *outs], capture_output=True, text=True,
                           timeout=600)
        m = re.search(r"Collected\s*:\s*(\d+)", r.stderr)
        if r.returncode != 0 or not m:
            return None
        total.append(int(m.group(1)))
    return (total[1] - total[0]) / (5 * 1000)   # the driver runs 5 repeats of N cycles


def run(quick: bool = False) -> list[dict]:
    """Build the FMUs, time them; rows in the format of ``tcp-muscle bench``."""
    from tcp_muscle.benchmarks import bench_fmu as bf
    from tcp_muscle.fmu_build.build import build_fmu
    from tcp_muscle.fmu_build.core_build import build_native_fmu
    from tcp_muscle.model import presets

    repeats = 1 if quick else 3
    n_c = 2000 if quick else 20000
    with tempfile.TemporaryDirectory(prefix="tcpm_bench_native_") as tmp:
        td = Path(tmp)
        native = build_native_fmu(td / "native" / "TCPMuscle.fmu")
        natural = build_native_fmu(td / "natural" / "TCPMuscle.fmu",
                                   params=presets.paper_3x3(heat_loss_model="natural"))
        natural_two = build_native_fmu(td / "natural_two" / "TCPMuscle.fmu",
                                       params=presets.paper_3x3(heat_loss_model="natural",
                                                                thermal_nodes="two"))
        isometric = build_native_fmu(td / "isometric" / "TCPMuscleIsometric.fmu",
                                     causality="isometric")
        trivial = bf.build_trivial(td)
        python = build_fmu(td / "python" / "TCPMuscle.fmu")
        exe = _driver(td)
        rounds: dict[str, list[float]] = {"trivial": [], "native": [], "natural": [],
                                          "natural_two": [], "isometric": []}
        for _ in range(5 if quick else 31):   # short alternating rounds (module docstring)
            for k, fmu_k in (("trivial", trivial), ("native", native), ("natural", natural),
                             ("natural_two", natural_two), ("isometric", isometric)):
                rounds[k].append(_cycle_c(exe, fmu_k, n_c // 4))
        c = {k: statistics.median(v) for k, v in rounds.items()}
        paired = {(a, b): paired_ratio(rounds[a], rounds[b])
                  for a, b in (("native", "trivial"), ("natural", "native"),
                               ("natural_two", "native"), ("isometric", "native"))}
        c["python"] = statistics.median(_cycle_c(exe, python, max(n_c // 50, 100))
                          for _ in range(3 if quick else 7))
        ir = {k: _instructions(exe, fmu_k, td)
              for k, fmu_k in (("trivial", trivial), ("native", native),
                               ("isometric", isometric), ("natural", natural),
                               ("natural_two", natural_two))}
        rhs = {k: _rhs_times(fmu_k, p_k, td) for k, fmu_k, p_k in
               (("native", native, presets.paper_3x3()),
                ("natural", natural, presets.paper_3x3(heat_loss_model="natural")))}
        f = {k: bf.per_call(fmu, 1000 if quick else 3000)["cycle_outputs_us"]
             for k, fmu in (("trivial", trivial), ("native", native))}
        sim = {}
        for k, fmu in (("trivial", trivial), ("native", native), ("python", python)):
            bf.simulate(fmu, 1)                       # warm-up
            sim[k] = min(bf.simulate(fmu, repeats))
    rows = [
        dict(name="native FMU cycle, C driver",
             value=c["native"], unit="ns", target="<= 3x",
             baseline="trivial 1-state C FMU, same layer", baseline_value=c["trivial"],
             ratio=paired["native", "trivial"][0],
             ratio_range=paired["native", "trivial"][1:]),
        dict(name="native FMU cycle, C driver: natural heat loss", value=c["natural"],
             unit="ns", target="<= 1.2x", baseline="native FMU, linear heat loss",
             baseline_value=c["native"], ratio=paired["natural", "native"][0],
             ratio_range=paired["natural", "native"][1:]),
        dict(name="native FMU cycle, C driver: natural heat loss, two nodes",
             value=c["natural_two"], unit="ns", target="<= 1.2x",
             baseline="native FMU, linear heat loss, one node", baseline_value=c["native"],
             ratio=paired["natural_two", "native"][0],
             ratio_range=paired["natural_two", "native"][1:]),
        dict(name="native FMU cycle, C driver: isometric",
             value=c["isometric"], unit="ns", target="", baseline="native FMU, isotonic",
             baseline_value=c["native"], ratio=paired["isometric", "native"][0],
             ratio_range=paired["isometric", "native"][1:]),
        dict(name="native thermal RHS latency: natural heat loss", value=rhs["natural"]["latency"],
             unit="ns", target="", baseline="linear heat loss",
             baseline_value=rhs["native"]["latency"],
             ratio=rhs["natural"]["latency"] / rhs["native"]["latency"]),
        dict(name="native thermal RHS throughput: natural heat loss",
             value=rhs["natural"]["throughput"], unit="ns", target="",
             baseline="linear heat loss", baseline_value=rhs["native"]["throughput"],
             ratio=rhs["natural"]["throughput"] / rhs["native"]["throughput"]),
        dict(name="native FMU cycle, fmpy low-level API", value=f["native"], unit="us",
             target="<= 3x", baseline="trivial 1-state C FMU, same layer",
             baseline_value=f["trivial"], ratio=f["native"] / f["trivial"]),
        dict(name="Python-backed FMU cycle, C driver", value=c["python"] / 1000.0, unit="us",
             target=">= 5x", baseline="native FMU", baseline_value=c["native"] / 1000.0,
             ratio=c["python"] / c["native"]),
        dict(name="fmpy ME 1000 s, 0.1 s: native FMU", value=sim["native"], unit="s",
             target="", baseline="trivial 1-state C FMU, same layer",
             baseline_value=sim["trivial"], ratio=sim["native"] / sim["trivial"]),
        dict(name="fmpy ME 1000 s, 0.1 s: Python-backed FMU", value=sim["python"], unit="s",
             target="", baseline="trivial 1-state C FMU, same layer",
             baseline_value=sim["trivial"], ratio=sim["python"] / sim["trivial"]),
        dict(name="fmpy ME 1000 s: Python-backed / native", value=sim["python"], unit="s",
             target="", baseline="native FMU", baseline_value=sim["native"],
             ratio=sim["python"] / sim["native"]),
    ]
    if ir["native"] is not None and ir["trivial"] is not None:
        rows.insert(1, dict(name="native FMU cycle, instructions (callgrind)", value=ir["native"],
                            unit="instr", target="", baseline="trivial 1-state C FMU, same layer",
                            baseline_value=ir["trivial"], ratio=ir["native"] / ir["trivial"]))
    if ir["native"] is not None and ir["isometric"] is not None:
        rows.insert(4, dict(name="native FMU cycle, instructions: isometric",
                            value=ir["isometric"], unit="instr", target="",
                            baseline="native FMU, isotonic", baseline_value=ir["native"],
                            ratio=ir["isometric"] / ir["native"]))
    if ir["native"] is not None and ir["natural"] is not None:
        rows.append(dict(name="native FMU cycle, instructions: natural heat loss",
                         value=ir["natural"], unit="instr", target="<= 1.2x",
                         baseline="native FMU, linear heat loss, one node",
                         baseline_value=ir["native"], ratio=ir["natural"] / ir["native"]))
    if ir["native"] is not None and ir["natural_two"] is not None:
        rows.append(dict(name="native FMU cycle, instructions: natural heat loss, two nodes",
                         value=ir["natural_two"], unit="instr", target="",
                         baseline="native FMU, linear heat loss, one node",
                         baseline_value=ir["native"], ratio=ir["natural_two"] / ir["native"]))
    return rows


def main() -> int:
    from tcp_muscle.benchmarks.suite import format_table

    print(format_table(run()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


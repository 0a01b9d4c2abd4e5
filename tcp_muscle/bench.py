"""``tcp-muscle bench``: every performance figure of the project in one table.

Each benchmark module in ``benchmarks/`` exposes ``run(quick: bool = False) -> list[dict]``
with rows ``name, value, unit, target, baseline, baseline_value, ratio`` measured in one run.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import platform
from pathlib import Path

BENCHMARKS = ("bench_model", "bench_fmu", "bench_mpc")


def _bench_dir() -> Path:
    here = Path(__file__).resolve().parents[1] / "benchmarks"
    if not here.is_dir():
        raise FileNotFoundError(f"benchmarks folder not found at {here}: run from a source "
                                "checkout (pip install -e .)")
    return here


def _load(name: str):
    path = _bench_dir() / f"{name}.py"
    if not path.exists():
        return None
    spec = importlib.util.spec_from_file_location(f"tcp_muscle_benchmarks.{name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def machine() -> dict:
    import os

    import numpy as np

    return dict(processor=platform.processor() or platform.machine(), cores=os.cpu_count(),
                python=platform.python_version(), numpy=np.__version__,
                system=f"{platform.system()} {platform.release()}")


def run_all(quick: bool = False) -> list[dict]:
    rows = []
    for name in BENCHMARKS:
        mod = _load(name)
        if mod is None:
            continue
        try:
            out = mod.run(quick=quick)
        except TypeError:
            out = mod.run()
        for r in out:
            rows.append(dict(benchmark=name, **r))
    return rows


def format_table(rows: list[dict]) -> str:
    m = machine()
    lines = [f"machine: {m['processor']}, {m['cores']} cores, {m['system']}, Python "
             f"{m['python']}, NumPy {m['numpy']}"]
    head = (f"{'figure':46s} {'value':>11s} {'unit':9s} {'target':9s} {'in-run baseline':38s} "
            f"{'baseline':>11s} {'ratio':>7s}")
    lines += [head, "-" * len(head)]
    for r in rows:
        bv = r.get("baseline_value")
        ratio = r.get("ratio")
        lines.append(f"{str(r['name'])[:46]:46s} {r['value']:11.4g} {r['unit']:9s} "
                     f"{str(r.get('target', '')):9s} {str(r.get('baseline', ''))[:38]:38s} "
                     f"{(f'{bv:11.4g}' if bv is not None else ''):>11s} "
                     f"{(f'{ratio:7.3g}' if ratio is not None else ''):>7s}")
    return "\n".join(lines)


def _cmd(args: argparse.Namespace) -> int:
    rows = run_all(quick=args.quick)
    if args.json:
        print(json.dumps(dict(machine=machine(), rows=rows), indent=2, default=float))
    else:
        print(format_table(rows))
    return 0


def register(sub, common) -> None:
    sp = sub.add_parser("bench", help="print every performance figure with its in-run baseline")
    sp.add_argument("--json", action="store_true", help="machine-readable output")
    sp.add_argument("--quick", action="store_true", help="fewer repetitions")
    sp.set_defaults(func=_cmd)

"""The headline figures of the README and docs/controllers.md, computed by a run: the MPC and
the tuned PID on the standard scenario against the FMU (``tcp-muscle track --bound``, seed 0)
and the tracking bound. The documents hold them between ``<!-- headline:NAME -->`` markers,
written by this module, so they cannot drift from what the code computes; tables and lines
that are not one paragraph (the results tables of docs/controllers.md) sit between
``<!-- headline-table:NAME -->`` markers, written verbatim:

    python -m tcp_muscle.experiments.headline            # print the figures and the texts
    python -m tcp_muscle.experiments.headline --write    # rewrite the marked texts
    python -m tcp_muscle.experiments.headline --check    # exit 1 if a document differs

``tests/test_headline.py`` runs the same check (a long test: ``pytest -m long``).
"""

from __future__ import annotations

import argparse
import re
import sys
import textwrap
from pathlib import Path

#: the documents holding marked figures, relative to the repository's root
DOCUMENTS = ("README.md", "docs/controllers.md")


def runs() -> dict[str, dict]:
    """The summaries (:func:`.loop.run_tracking`) of the MPC (``"mpc"``, with the bounds) and
    of the PID (``"pid"``) on the standard scenario against the FMU, as
    ``tcp-muscle track --bound`` runs them."""
    from .loop import run_tracking

    mpc = run_tracking("mpc", "standard", png=False, bound=True)
    pid = run_tracking("pid", "standard", png=False)
    for s in (mpc, pid):
        if s["status"] != "ok":
            raise RuntimeError(f"the {s['controller']} run stopped: {s['error']}")
    return {"mpc": mpc, "pid": pid}


def figures(summaries: dict[str, dict] | None = None) -> dict[str, float]:
    """RMSE [1] of the MPC, of the PID, of re-planning at the load change (``replanning``) and
    the clairvoyant tracking bound (``bound``) of :func:`runs` (run here when not given)."""
    s = runs() if summaries is None else summaries
    mpc, pid = s["mpc"], s["pid"]
    return {"mpc": float(mpc["rmse"]), "pid": float(pid["rmse"]),
            "replanning": float(mpc["rmse_replanning"]), "bound": float(mpc["rmse_bound"])}


def tables(summaries: dict[str, dict]) -> dict[str, str]:
    """The marked tables and lines (name -> markdown) of docs/controllers.md from the
    summaries of :func:`runs`: ``results`` (RMSE, largest settled error, hottest temperature,
    limit violations and heating energy of each controller, the RMSE of re-planning and of the
    bound), ``settling`` (settling time of each event, MPC / PID) and ``bound`` (the RMSEs
    against the PID's)."""
    mpc, pid = summaries["mpc"], summaries["pid"]
    f = figures(summaries)

    def row(name: str, s: dict) -> str:
        return (f"| {name} | {s['rmse']:.6f} | {s['max_abs_error_settled']:.4f} | "
                f"{s['max_temperature']:.1f} | {s['limit_violations']:d} | "
                f"{s['energy_J']:.1f} |")

    results = "\n".join([
        "| controller | RMSE | max err settled | max T [K] | violations | energy [J] |",
        "|---|---|---|---|---|---|",
        row("PID (SIMC)", pid), row("MPC (gn)", mpc),
        f"| re-planning, load learnt as it changes | {f['replanning']:.6f} | - | - | - | - |",
        f"| bound, load told in advance | {f['bound']:.6f} | - | - | - | - |"])
    events = []
    for a, b in zip(mpc["settling_times"], pid["settling_times"], strict=True):
        what = "load step at" if a["kind"] == "load" else "step at"
        ta, tb = (f"{x['settling_time']:.1f}" if x["settling_time"] is not None else "none"
                  for x in (a, b))
        events.append(f"{what} {a['time']:g} s {ta} / {tb}")
    settling = textwrap.fill("Settling times (+-0.005) MPC / PID [s]: " + ", ".join(events)
                             + ".", 96, break_on_hyphens=False)
    bound = "\n".join([
        "| | RMSE | / PID |", "|---|---|---|", f"| PID (SIMC) | {f['pid']:.6f} | 1 |",
        f"| MPC (gn), FMU plant | {f['mpc']:.6f} | {f['mpc'] / f['pid']:.3f} |",
        f"| re-planning, load learnt as it changes | {f['replanning']:.6f} | "
        f"{f['replanning'] / f['pid']:.3f} |",
        f"| bound, load told in advance | {f['bound']:.6f} | {f['bound'] / f['pid']:.3f} |"])
    return {"results": results, "settling": settling, "bound": bound}


def texts(f: dict[str, float]) -> dict[str, str]:
    """The marked texts (name -> text) of the figures ``f``."""
    above = 100.0 * (f["mpc"] / f["replanning"] - 1.0)
    return {
        "readme": (f"On the standard scenario the MPC is {above:.1f} % above the re-planning "
                   f"figure, at RMSE {f['mpc']:.4f} against {f['pid']:.4f} for the tuned PID "
                   f"({f['mpc'] / f['pid']:.2f}x). The re-planning figure is "
                   f"{f['replanning'] / f['pid']:.2f}x the PID's and the bound "
                   f"{f['bound'] / f['pid']:.2f}x,"),
        "controllers": (f"MPC / PID RMSE = {f['mpc'] / f['pid']:.2f} (MPC {f['mpc']:.6f}, PID "
                        f"{f['pid']:.6f}, re-planning {f['replanning']:.6f}, bound "
                        f"{f['bound']:.6f}; `tcp-muscle track --bound`, seed 0). The MPC is "
                        f"{above:.1f} % above the re-planning strategy and "
                        f"{100.0 * (f['mpc'] / f['bound'] - 1.0):.1f} % above the clairvoyant "
                        "bound"),
    }


_MARK = re.compile(r"<!-- headline:(\w+) -->(.*?)<!-- /headline -->", re.S)
_TABLE = re.compile(r"<!-- headline-table:(\w+) -->\n(.*?)\n<!-- /headline-table -->", re.S)


def marked(text: str, tables: bool = False) -> dict[str, str]:
    """The marked texts (``tables``: the marked tables) of a document (name -> text,
    whitespace collapsed)."""
    return {m.group(1): " ".join(m.group(2).split())
            for m in (_TABLE if tables else _MARK).finditer(text)}


def rewrite_tables(text: str, new: dict[str, str]) -> str:
    """``text`` with every marked table replaced by ``new``'s (verbatim, a blank line on each
    side, so the markdown table stands apart from the markers)."""
    def sub(m: re.Match) -> str:
        body = new.get(m.group(1), m.group(2).strip())
        return f"<!-- headline-table:{m.group(1)} -->\n\n{body.strip()}\n\n<!-- /headline-table -->"

    return _TABLE.sub(sub, text)


def rewrite(text: str, new: dict[str, str]) -> str:
    """``text`` with every marked text replaced by ``new``'s (wrapped at 96 columns)."""
    def sub(m: re.Match) -> str:   # inline markers: the paragraph stays one paragraph
        name = m.group(1)
        body = (textwrap.fill(new[name], 96, break_on_hyphens=False) if name in new
                else m.group(2))
        return f"<!-- headline:{m.group(1)} -->{body.strip()}<!-- /headline -->"

    return _MARK.sub(sub, text)


_NUMBER = re.compile(r"\d+(?:\.\d+)?")


def agree(have: str, want: str) -> bool:
    """True when ``have`` is ``want`` with each number within one unit of its last printed
    digit (a figure rounded the other way by a last-bit difference of a run still agrees)."""
    a, b = " ".join(have.split()), " ".join(want.split())
    if _NUMBER.sub("#", a) != _NUMBER.sub("#", b):
        return False
    for x, y in zip(_NUMBER.findall(a), _NUMBER.findall(b), strict=True):
        unit = 10.0 ** -len(y.partition(".")[2])
        if abs(float(x) - float(y)) > unit * (1 + 1e-9):
            return False
    return True


def differences(root: Path, new: dict[str, str], tables: bool = False) -> list[str]:
    """The marked texts (``tables``: tables) of :data:`DOCUMENTS` under ``root`` that do not
    :func:`agree` with ``new`` (and every name of ``new`` that no document marks)."""
    out, seen = [], set()
    kind = "headline-table" if tables else "headline"
    for doc in DOCUMENTS:
        for name, have in marked((root / doc).read_text(encoding="utf-8"), tables).items():
            seen.add(name)
            if name in new and not agree(have, new[name]):
                out.append(f"{doc} {kind}:{name}: has {have!r}, a run gives {new[name]!r}")
    out += [f"no document marks {kind}:{name}" for name in new if name not in seen]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tcp_muscle.experiments.headline",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", default=".", help="the repository's root [.]")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--write", action="store_true", help="rewrite the marked texts")
    g.add_argument("--check", action="store_true", help="exit 1 if a marked text differs")
    args = ap.parse_args(argv)
    root = Path(args.root)
    s = runs()
    f = figures(s)
    new, new_tables = texts(f), tables(s)
    print(" ".join(f"{k} {v:.6f}" for k, v in f.items()), file=sys.stderr)
    if args.write:
        for doc in DOCUMENTS:
            path = root / doc
            text = rewrite_tables(rewrite(path.read_text(encoding="utf-8"), new), new_tables)
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path}", file=sys.stderr)
        return 0
    diff = differences(root, new) + differences(root, new_tables, tables=True)
    for d in diff:
        print(d)
    if not args.check:
        for name, text in {**new, **new_tables}.items():
            print(f"{name}: {text}")
    return 1 if args.check and diff else 0


if __name__ == "__main__":
    sys.exit(main())

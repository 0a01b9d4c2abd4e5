"""The headline figures of the README and docs/controllers.md, computed by a run: the MPC and
the tuned PID on the standard scenario against the FMU (``tcp-muscle track --bound``, seed 0)
and the tracking bound. The documents hold them between ``<!-- headline:NAME -->`` markers,
written by this module, so they cannot drift from what the code computes:

    python -m tcp_muscle.experiments.headline            # print the figures and the texts
    python -m tcp_muscle.experiments.headline --write    # rewrite the marked texts
    python -m tcp_muscle.experiments.headline --check    # exit 1 if a document differs

``tests/test_headline.py`` runs the same check (a long test: ``pytest -m long``).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

#: the documents holding marked figures, relative to the repository's root
DOCUMENTS = ("README.md", "docs/controllers.md")


def figures() -> dict[str, float]:
    """RMSE [1] of the MPC, of the PID, of re-planning at the load change (``replanning``) and
    the clairvoyant tracking bound (``bound``) on the standard scenario against the FMU, as
    ``tcp-muscle track --bound`` runs them."""
    from .loop import run_tracking

    mpc = run_tracking("mpc", "standard", png=False, bound=True)
    pid = run_tracking("pid", "standard", png=False)
    for s in (mpc, pid):
        if s["status"] != "ok":
            raise RuntimeError(f"the {s['controller']} run stopped: {s['error']}")
    return {"mpc": float(mpc["rmse"]), "pid": float(pid["rmse"]),
            "replanning": float(mpc["rmse_replanning"]), "bound": float(mpc["rmse_bound"])}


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


def marked(text: str) -> dict[str, str]:
    """The marked texts of a document (name -> text, whitespace collapsed)."""
    return {m.group(1): " ".join(m.group(2).split()) for m in _MARK.finditer(text)}


def rewrite(text: str, new: dict[str, str]) -> str:
    """``text`` with every marked text replaced by ``new``'s (wrapped at 96 columns)."""
    import textwrap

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


def differences(root: Path, new: dict[str, str]) -> list[str]:
    """The marked texts of :data:`DOCUMENTS` under ``root`` that do not :func:`agree` with
    ``new`` (and every name of ``new`` that no document marks)."""
    out, seen = [], set()
    for doc in DOCUMENTS:
        for name, have in marked((root / doc).read_text(encoding="utf-8")).items():
            seen.add(name)
            if name in new and not agree(have, new[name]):
                out.append(f"{doc} headline:{name}: has {have!r}, a run gives {new[name]!r}")
    out += [f"no document marks headline:{name}" for name in new if name not in seen]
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
    f = figures()
    new = texts(f)
    print(" ".join(f"{k} {v:.6f}" for k, v in f.items()), file=sys.stderr)
    if args.write:
        for doc in DOCUMENTS:
            path = root / doc
            path.write_text(rewrite(path.read_text(encoding="utf-8"), new), encoding="utf-8")
            print(f"wrote {path}", file=sys.stderr)
        return 0
    diff = differences(root, new)
    for d in diff:
        print(d)
    if not args.check:
        for name, text in new.items():
            print(f"{name}: {text}")
    return 1 if args.check and diff else 0


if __name__ == "__main__":
    sys.exit(main())

"""``tcp-muscle params``: a preset's parameters as JSON (edit, then pass with ``--params``), or
with ``--table`` as a table of values, units, allowed ranges and meanings."""

from __future__ import annotations

import argparse

from .common import output_file, params_from


def parameter_rows(p) -> list[tuple[str, str, str, str, str]]:
    """(name, value, unit, allowed range, description) of every parameter of ``p``."""
    from tcp_muscle.model import parameter_table
    from tcp_muscle.model.parameters import range_text

    rows = []
    for r in parameter_table():
        v = getattr(p, r["name"])
        if r.get("choices"):
            allowed = " | ".join(str(c) for c in r["choices"])
        elif r["lo"] is None and r["hi"] is None:
            allowed = "true | false" if isinstance(v, bool) else "-"
        else:
            allowed = range_text(r["lo"], r["hi"], r["lo_open"], r["hi_open"])
        rows.append((r["name"], f"{v:g}" if isinstance(v, float) else str(v),
                     r["unit"] or "-", allowed, r["description"]))
    return rows


def _cmd_params(args: argparse.Namespace) -> int:
    p = params_from(args)
    if args.out:
        output_file("--out", args.out)
    if args.table:
        rows = [("name", "value", "unit", "allowed", "meaning"), *parameter_rows(p)]
        w = [max(len(r[i]) for r in rows) for i in range(4)]
        for r in rows:
            print("  ".join(c.ljust(w[i]) for i, c in enumerate(r[:4])) + "  " + r[4])
        if not args.out:
            return 0
    text = p.to_json(args.out)
    if not args.out:
        print(text)
    return 0


def register(sub, common) -> None:
    """Add the ``params`` subcommand to the ``tcp-muscle`` parser."""
    sp = sub.add_parser("params", help="print or write a preset's parameters as JSON (--table: "
                        "with units and allowed ranges)")
    common(sp)
    sp.add_argument("--out", help="output JSON file")
    sp.add_argument("--table", action="store_true",
                    help="print a table of every parameter: value, unit [SI], allowed range "
                    "and meaning")
    sp.set_defaults(func=_cmd_params)

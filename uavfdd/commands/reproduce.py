"""``uavfdd reproduce [--out DIR]``: the paper's Section IV study with fixed seeds."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="reproduce the paper's Table I study (cases 1-4 x faults x methods)",
                       description=__doc__)
    p.add_argument("--out", default="reproduce", help="output folder for results.json and figures (default ./reproduce)")
    p.add_argument("--cases", type=int, nargs="+", default=[1, 2, 3, 4], choices=[1, 2, 3, 4])
    p.add_argument("--methods", nargs="+", default=["dmae", "dmae-ca"], choices=["dmae", "dmae-ca"])
    p.add_argument("--faults", nargs="+", default=["consecutive", "simultaneous"],
                   choices=["consecutive", "simultaneous"])
    p.add_argument("--seed", type=int, default=2021)
    p.add_argument("--no-figures", action="store_true")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..reproduce import ReproduceSettings, format_table, reproduce

    s = ReproduceSettings(out=args.out, cases=tuple(args.cases), scenarios=tuple(args.faults),
                          methods=tuple(args.methods), seed=args.seed, figures=not args.no_figures)
    doc = reproduce(s)
    print(format_table(doc["runs"]))
    print(f"\nwrote {s.out}/results.json" + ("" if args.no_figures else " and figures"))
    return 0

"""``delta report``: run the thesis scenarios and write docs/thesis_reproduction.md with plots."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "run the thesis scenarios and write the reproduction report (markdown + figures)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("docs/thesis_reproduction.md"),
                        help="markdown file to write (default docs/thesis_reproduction.md)")
    parser.add_argument("--figures", type=Path, default=None,
                        help="figure directory (default: figures/thesis_reproduction next to --out)")
    parser.add_argument("--short", action="store_true", help="shortened runs (quick check, not the record)")
    parser.add_argument("--section", choices=("all", "tuning", "fastest"), default="all",
                        help="tuning: regenerate only section 7 (thesis PID gains vs tuned) in the existing --out; "
                             "fastest: only the fastest pick-and-place part of section 5")
    parser.add_argument("--budget", type=int, default=45, metavar="N",
                        help="closed-loop runs per tuned row of section 7 (default 45)")
    from delta_bringup_scripts.commands.sweep import add_cluster_arguments

    add_cluster_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from delta_bringup_scripts.commands.sweep import cluster_from_args
    from delta_control.report import generate
    from delta_description.errors import ParameterError

    out = args.out.resolve()
    if args.budget < 1:
        raise ParameterError(f"--budget must be >= 1, got {args.budget}")
    cluster = cluster_from_args(args)
    cluster.check()
    if args.section == "tuning":
        from delta_control.sweep.tuning_report import replace_section, run_tuning, section

        if not out.exists():
            raise ParameterError(f"--section tuning updates an existing report; {out} does not exist")
        print(f"tuning the thesis PID gains ({args.budget} runs per row, 6 rows) ...", flush=True)
        text = section(run_tuning(args.short, args.budget, cluster, out.parent / "tuned_gains"))
        out.write_text(replace_section(out.read_text(encoding="utf-8"), text), encoding="utf-8")
        print(f"wrote section 7 of {out}")
        return 0
    if args.section == "fastest":
        from delta_control.cycle_report import replace_section as replace_fastest
        from delta_control.cycle_report import run_fastest
        from delta_control.cycle_report import section as fastest_section

        if not out.exists():
            raise ParameterError(f"--section fastest updates an existing report; {out} does not exist")
        text = fastest_section(run_fastest(args.short))
        out.write_text(replace_fastest(out.read_text(encoding="utf-8"), text), encoding="utf-8")
        print(f"wrote the fastest pick-and-place part of section 5 of {out}")
        return 0
    figures = (args.figures or out.parent / "figures" / "thesis_reproduction").resolve()
    print("running scenarios (this takes a few minutes) ...")
    path = generate(out, figures, short=args.short, tuning_budget=args.budget, cluster=cluster)
    print(f"wrote {path}")
    return 0

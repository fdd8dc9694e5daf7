"""Worked example 1: reproduce the paper's incubator study and read its tables.

    python examples/reproduce_paper.py [--runs N] [--out DIR]

Runs ``twinbench reproduce paper`` (PT, UAPT, UADT, MDTS and the Kalman filter; the paper uses 100
runs), reads the folder's summary.json — mean |switch error| with its 95 % bootstrap CI per
approach, the twin's σ after 2500 s — and prints the paired comparison as LaTeX
(``twinbench compare --format latex``) from a ``twinbench run`` of the same approaches.
"""

from __future__ import annotations

import json

import example_tools

from twinbench import cli

EXPERIMENT = """\
name = "paper-and-kf"
runs = {runs}
seed = 0
approaches = ["PT", "UAPT", "UADT", "MDTS", "KF"]
"""


def main() -> None:
    args, parent = example_tools.arguments(__doc__, runs=100)
    paper = parent / "paper"
    assert cli.main(["reproduce", "paper", "--runs", str(args.runs), "--out", str(paper), "--quiet"]) == 0

    summary = json.loads((paper / "summary.json").read_text(encoding="utf-8"))
    print("\nmean |switch error| per approach (°C), 95 % bootstrap CI over runs:")
    for name, s in summary["approaches"].items():
        m = s["mean_abs_switch_error_c"]
        sigma = s.get("final_twin_sigma_t_c")
        extra = "" if sigma is None else f"   twin σ_T at the end {sigma:.3f} °C (paper: 2.52)"
        print(f"  {name:<5} {m['value']:.4f} [{m['ci95'][0]:.4f}, {m['ci95'][1]:.4f}]{extra}")

    heading = "\nthe same approaches plus the KF, paired on common seeds against MDTS, as LaTeX:"
    text = EXPERIMENT.format(runs=args.runs)
    example_tools.run_and_compare(text, parent / "paper_and_kf.toml", parent / "nominal", heading, "latex")
    assert cli.main(["report", str(paper)]) == 0


if __name__ == "__main__":
    main()

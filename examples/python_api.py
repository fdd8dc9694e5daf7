"""Worked example 4: the Python API — run an experiment, read its table, compare, plot.

    python examples/python_api.py [--runs N] [--out DIR]

``twinbench.api`` does from Python (or a notebook) what ``twinbench run``, ``compare`` and
``report`` do on the command line, through the same functions: the paper's nominal study plus the
Kalman filter, given as a dict, its summary table as plain values, the paired comparison against
MDTS of two labels as a booktabs LaTeX table, and the report's figures.
"""

from __future__ import annotations

import example_tools

from twinbench import api


def main() -> None:
    args, parent = example_tools.arguments(__doc__, runs=100, prefix="twinbench-api-")

    experiment = {  # the keys of an experiment file (twinbench.experiments.spec), checked the same way
        "name": "paper-and-kf",
        "seed": 0,
        "approaches": ["PT", "UAPT", "UADT", "MDTS", "KF"],
        "plant": {"preset": "paper"},
    }
    res = api.run(experiment, runs=args.runs, out=parent / "nominal")
    table = res.table()
    print(table)
    kf, mdts = table.row("KF"), table.row("MDTS")
    print(
        f"\nKF {kf['mean_abs_switch_error_c']:.4f} [{kf['ci95_lo']:.4f}, {kf['ci95_hi']:.4f}] °C against "
        f"MDTS {mdts['mean_abs_switch_error_c']:.4f} [{mdts['ci95_lo']:.4f}, {mdts['ci95_hi']:.4f}] °C"
    )

    cmp = api.compare(
        res, reference="MDTS", labels=["MDTS", "UAPT", "KF"], metrics=["mean_abs_switch_error_c", "rmse_c"]
    )
    diff = cmp.table().row("KF")
    print(f"paired KF − MDTS: {diff['diff']:+.4f} [{diff['diff_ci95_lo']:+.4f}, {diff['diff_ci95_hi']:+.4f}] °C\n")
    print(cmp.render("latex"))

    figures = api.plot(res)
    print(f"\n{len(figures)} figure files in {figures[0].parent}")


if __name__ == "__main__":
    main()

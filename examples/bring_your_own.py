"""Worked example 2: bring your own estimator and compare it with MDTS and the Kalman filter.

    python examples/bring_your_own.py [--runs N] [--out DIR]

The estimator is ``examples/custom_estimator/custom_estimator/ewma.py`` (exponential smoothing of
the reading, with its steady-state σ). Installed as a package (``pip install
./examples/custom_estimator``) it is the name ``EWMA``; here it is used without installing, as
``"custom_estimator.ewma:make_ewma"`` (any ``package.module:factory`` string works wherever an
approach name does). The experiment is the paper's failure (box broken at 600 s), with the
built-in NIS detector; ``compare`` then pairs every label with MDTS on common seeds.
"""

from __future__ import annotations

import sys
from pathlib import Path

import example_tools

HERE = Path(__file__).resolve().parent
EXPERIMENT = """\
name = "byo-estimator"
runs = {runs}
seed = 0
duration_s = 1200.0
approaches = ["MDTS", "KF", "custom_estimator.ewma:make_ewma"]
detectors = ["nis"]

[[faults]]
kind = "insulation_loss"
start_s = 600.0
g_box_factor = 8.108108108108109     # 6 / 0.74: the paper's reference fault (README "Faults and detectors")
c_heater_factor = 0.6303294175634601 # 153.46 / 243.46
"""


def main() -> None:
    args, parent = example_tools.arguments(__doc__, runs=20)
    sys.path.insert(0, str(HERE / "custom_estimator"))  # the plug-in package, uninstalled
    text = EXPERIMENT.format(runs=args.runs)
    heading = "\npaired against MDTS (Markdown):"
    example_tools.run_and_compare(text, parent / "byo.toml", parent / "byo", heading, "markdown")
    print("\nRead the alarm_time_s table: an EWMA alarm at ~15 s is a false alarm (the fault is at 600 s):")
    print("the smoother has no model of the heater and lags the warm-up by far more than its σ.")


if __name__ == "__main__":
    main()

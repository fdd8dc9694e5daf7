"""Experiment files' ``[ensemble]``: the EnKF's members and the PF's particles, checked and swept."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.baselines.ensemble import make_enkf_n
from twinbench.baselines.particle import make_pf_n
from twinbench.engines import harness
from twinbench.experiments import backends, spec

HEAD = 'name = "sampling"\nruns = 2\nseed = 4\nduration_s = 30.0\napproaches = ["EnKF", "PF"]\n'


def _load(tmp_path: Path, text: str) -> list[spec.Experiment]:
    path = tmp_path / "e.toml"
    path.write_text(text, encoding="utf-8")
    return spec.load(path)


def test_counts_of_the_file_are_the_ones_that_run(tmp_path: Path) -> None:
    (e,) = _load(tmp_path, HEAD + "[ensemble]\nmembers = 7\nparticles = 9\n")
    assert e.ensemble is not None and (e.ensemble.members, e.ensemble.particles) == (7, 9)
    enkf, pf = backends.compute(backends.tasks_of([e], None)[0])
    runs = np.arange(2)
    want_enkf = harness.run_tick(e.scenario, make_enkf_n(e.scenario, 7), runs, 4)
    want_pf = harness.run_tick(e.scenario, make_pf_n(e.scenario, 9), runs, 4)
    assert (enkf.perceived_t == want_enkf.perceived_t).all() and (pf.perceived_t == want_pf.perceived_t).all()
    default_pf = harness.run_tick(e.scenario, make_pf_n(e.scenario, 100), runs, 4)
    assert not (pf.perceived_t == default_pf.perceived_t).all()  # the count really changed something


def test_sweep_over_the_particle_count(tmp_path: Path) -> None:
    exps = _load(tmp_path, HEAD + '[ensemble]\nparticles = 10\n[sweep]\n"ensemble.particles" = [5, 20]\n')
    assert [e.ensemble.particles for e in exps if e.ensemble is not None] == [5, 20]
    assert [e.point for e in exps] == [(("ensemble.particles", 5.0),), (("ensemble.particles", 20.0),)]


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ("[ensemble]\nmembers = 1\n", "members"),
        ("[ensemble]\nparticles = 2.5\n", "particles"),
        ("[ensemble]\nchains = 3\n", "chains"),
    ],
)
def test_bad_counts_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: str, needle: str) -> None:
    (tmp_path / "e.toml").write_text(HEAD + extra, encoding="utf-8")
    assert cli.main(["run", str(tmp_path / "e.toml"), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ensemble" in err[0] and needle in err[0]
    assert not (tmp_path / "out").exists()


def test_ensemble_without_a_sampling_filter_is_refused(tmp_path: Path) -> None:
    with pytest.raises(Exception, match="no listed approach is a sampling filter"):
        _load(tmp_path, HEAD.replace('["EnKF", "PF"]', '["KF"]') + "[ensemble]\nmembers = 10\n")

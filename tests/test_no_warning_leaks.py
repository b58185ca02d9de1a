"""No warning leaks: a successful run prints no numerical warning.

Found by running every command on the generated vehicles of :mod:`tests.vehicles` with warnings
shown: two sampled loops that are unstable in the z-domain (vehicles 24 and 33) made ``simulate``
and ``report`` overflow (the motion grew until it was infinite, then the fits and plots computed
with infinities). An unstable run now ends where its motion has grown 1e12-fold, and says so.
"""

from __future__ import annotations

import warnings

import pytest

import dualspin
from dualspin.config import design_from_dict
from dualspin.simulate import DIVERGED, SimOptions, simulate

from .vehicles import random_config

UNSTABLE_DIGITAL = [24, 33]


@pytest.mark.parametrize("index", UNSTABLE_DIGITAL)
@pytest.mark.parametrize("model", ["linear", "nonlinear"])
def test_unstable_run_ends_at_divergence_without_a_warning(index, model):
    d = design_from_dict(random_config(index))
    a = dualspin.analyze(d.vehicle, d.controller)
    assert a.sampled and not a.sampled["closed_loop_stable"]          # the case: an unstable digital loop
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = simulate(d, SimOptions(model=model, duration=2000.0), analysis=a)
    diverged = [w for w in r.warnings if w.startswith("the motion diverged")]
    assert len(diverged) == 1
    assert r.t[-1] < 2000.0 and all(abs(x) < 1e300 for x in r.omega[:, 0])


@pytest.mark.parametrize("index", UNSTABLE_DIGITAL)
def test_report_of_an_unstable_digital_loop_has_no_warning(index, tmp_path, capsys):
    from dualspin.cli import main
    from dualspin.config import to_toml
    f = tmp_path / "v.toml"
    f.write_text(to_toml(random_config(index)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(["report", str(f), "-o", str(tmp_path / "r.html")]) == 0
    err = capsys.readouterr().err
    assert "Warning" not in err, err


def test_divergence_threshold_is_far_beyond_the_linear_range():
    assert DIVERGED >= 1e9

"""Display units follow the input, and every name has one home (``dualspin.display``).

An SI configuration (with flexible modes, a passive dedamper and a digital loop) goes through
``analyze``, ``sweep``, ``montecarlo``, ``report`` and ``tune`` with no imperial unit in any output;
the paper's imperial examples come back with no SI-only unit where the input was imperial;
``--units`` switches both ways; ``tune``/``notch`` rewrite the input file in place of its values,
keeping its comments, order and units.
"""

from __future__ import annotations

import math
import re
import tomllib

import numpy as np
import pytest

from dualspin import load, load_example
from dualspin.config import design_from_dict, updated_toml
from dualspin.display import SYSTEMS, Display, entry, unit_as_written
from dualspin.params import design_parameters, parameter_kind
from dualspin import sweep as sw

from . import forkcli
from .vehicles import damper_config, random_config

SI_VEHICLE = """# an SI vehicle of our own
name = "SI vehicle"
[vehicle]
Ixx = "1400 kg*m**2"         # transverse
Iyy = "1350 kg*m**2"
Izz_payload = "150 kg*m**2"
Izz_rotor = "900 kg*m**2"
Ixz_payload = "40 kg*m**2"
spin_rate = "5.236 rad/s"
[controller]
gain = "17 N*m/rad"          # loop gain
sample_time = "0.05 s"
stages = [
  { type = "lead", tau = "4 s" },                           # lead
  { type = "integral", omega = "0.05 rad/s" },
  { type = "lowpass2", omega = "6 rad/s", zeta = 0.7 },
]
[passive]
time_constant = "-3000 s"
[[flex_modes]]
frequency = "1.2 Hz"
effective_inertia = "20 kg*m**2"
zeta = 0.005
"""
IMPERIAL = re.compile(r"slug|\bft\b|lbf|\blb\b")
SI_ONLY = re.compile(r"\bkg\b|N m|N\*m|N·m")


def _cli(*args):
    p = forkcli.run(args, timeout=300)
    assert p.returncode == 0, p.stderr
    return p.stdout + p.stderr


def _text_of_html(path) -> str:
    html = path.read_text()
    return re.sub(r"data:image/[a-z]+;base64,[A-Za-z0-9+/=]+", "", html)     # images are not text


@pytest.fixture(scope="module")
def si_file(tmp_path_factory):
    f = tmp_path_factory.mktemp("si") / "si.toml"
    f.write_text(SI_VEHICLE)
    return f


def test_si_configuration_round_trips_with_no_imperial_unit(si_file, tmp_path):
    outs = [_cli("analyze", str(si_file)),
            _cli("sweep", str(si_file), "--vary", "vehicle.spin_rate=3rad/s:8rad/s:7", "--exact"),
            _cli("sweep", str(si_file), "--vary", "vehicle.Ixz_payload=10kg*m**2:60kg*m**2:3",
                 "--vary", "flex_modes.0.frequency=1Hz:1.4Hz:2"),
            _cli("montecarlo", str(si_file), "--samples", "50", "--disperse", "vehicle.Ixz_payload=normal(40kg*m**2,4kg*m**2)"),
            _cli("tune", str(si_file), "--free", "controller.gain=5:40", "--maxiter", "4", "-o", str(tmp_path / "t.toml"))]
    _cli("report", str(si_file), "-o", str(tmp_path / "r.html"))
    outs.append(_text_of_html(tmp_path / "r.html"))
    outs.append((tmp_path / "t.toml").read_text())
    for text in outs:
        assert not IMPERIAL.search(text), IMPERIAL.search(text).group(0) + " in\n" + text[:2000]
    assert "40 kg m²" in outs[0] and "5.236 rad/s" in outs[0]
    assert "N*m/rad" in outs[-1]                           # the tuned gain in the file's own unit


def test_imperial_examples_come_back_imperial(tmp_path):
    outs = [_cli("analyze", "paper_despin"), _cli("analyze", "paper_pointing"),
            _cli("sweep", "paper_despin", "--vary", "vehicle.Ixz_payload=10slug*ft**2:40slug*ft**2:4")]
    _cli("report", "paper_despin", "-o", str(tmp_path / "r.html"))
    outs.append(_text_of_html(tmp_path / "r.html"))
    for text in outs:
        assert not SI_ONLY.search(text), SI_ONLY.search(text).group(0) + " in\n" + text[:2000]
    assert "30 slug ft²" in outs[0] and "70 rpm" in outs[0]
    assert "Ixz_payload = 10 slug ft²" in outs[2] or "slug ft²" in outs[2]


def test_units_option_switches_systems(si_file):
    imp = _cli("analyze", str(si_file), "--units", "imperial")
    assert "29.5 slug ft²" in imp and not SI_ONLY.search(imp.splitlines()[2])
    si = _cli("analyze", "paper_despin", "--units", "si")
    assert "40.67 kg m²" in si and "7.33 rad/s" in si


def test_command_line_units_win_for_swept_keys():
    out = _cli("sweep", "paper_despin", "--vary", "vehicle.spin_rate=2rad/s:12rad/s:11")
    assert "vehicle.spin_rate [rad/s]" in out and re.search(r"^\s+12\s", out, re.M)
    out = _cli("sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:120rpm:11")
    assert "vehicle.spin_rate [rpm]" in out and re.search(r"^\s+120\s", out, re.M)
    out = _cli("sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:200rpm:101",
               "--vary", "vehicle.Ixz_payload=10slug*ft**2:20slug*ft**2:2")
    assert re.search(r"at vehicle\.spin_rate = [\d.]+ rpm where vehicle\.Ixz_payload = 1\d slug ft²", out), out


def _designs():
    yield load_example("paper_despin")
    yield load_example("paper_pointing")
    for i in range(9):
        yield design_from_dict(random_config(i))
    yield design_from_dict(damper_config(0))


@pytest.mark.parametrize("system", SYSTEMS)
def test_every_key_and_column_has_a_name_and_a_unit_that_round_trips(system):
    from dualspin.units import Q_, parse_quantity

    for d in _designs():
        D = Display(d.raw, system)
        for key, si in design_parameters(d).items():
            e = entry(key)
            assert e.label and not e.result
            shown, unit = D.value(key, si), D.unit(key)
            kind = parameter_kind(d, key)
            back = parse_quantity(f"{shown!r} {unit}" if unit else shown, key, kind)
            assert back == pytest.approx(si, rel=1e-12, abs=1e-300), (key, shown, unit)
        for col in sw.evaluate(d, {}, True, n=1):
            e = entry(col)
            assert e.result and e.label and "." not in e.label.split(" ")[0]


def test_unit_as_written_keeps_the_users_spelling():
    assert unit_as_written("100 slug*ft**2") == "slug*ft**2"
    assert unit_as_written("50rpm") == "rpm"
    assert unit_as_written("0.6 ft*lbf/deg") == "ft*lbf/deg"
    assert unit_as_written(0.7) is None and unit_as_written("0.7") is None


def test_updated_toml_keeps_comments_order_and_untouched_values(si_file):
    text = si_file.read_text()
    old = tomllib.loads(text)
    new = tomllib.loads(text)
    new["controller"]["gain"] = "21.5 N*m/rad"
    new["controller"]["stages"][0]["tau"] = "3.25 s"
    new["controller"]["stages"].append({"type": "notch", "omega": "1.3 Hz", "zeta_num": 0.1, "zeta_den": 0.5})
    out = updated_toml(text, old, new)
    assert tomllib.loads(out) == new
    for comment in ("# an SI vehicle of our own", "# transverse", "# loop gain", "# lead"):
        assert comment in out
    keep = [ln for ln in text.splitlines() if "gain" not in ln and "tau" not in ln and ln.strip() != "]"]
    for ln in keep:
        assert ln in out
    order = [ln.split("=")[0].strip() for ln in out.splitlines() if "=" in ln and not ln.lstrip().startswith("{")]
    assert order == [ln.split("=")[0].strip() for ln in text.splitlines() if "=" in ln and not ln.lstrip().startswith("{")]

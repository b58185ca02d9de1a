"""`dualspin report`: a self-contained HTML page, checked in headless Chromium."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from dualspin import analyze, load_example

from . import forkcli
from .browser import chromium



# the report is the README's command's, one run for both (tests/test_readme.py, conftest.shared_cli)
pytestmark = pytest.mark.xdist_group("cli-shared")


@pytest.fixture(scope="module")
def report(shared_cli):
    p = shared_cli("report", "examples/paper_despin.toml", "-o", "{out}/out/report.html", timeout=300)
    out = p.out / "out" / "report.html"
    assert p.returncode == 0, p.stderr
    assert "report:" in p.stderr            # progress on stderr
    return out


def test_report_is_self_contained(report):
    text = report.read_text()
    assert text.startswith("<!DOCTYPE html>")
    # no network access needed: no external URLs in src/href
    assert not re.search(r"(src|href)=[\"']?(https?:|//)", text)
    imgs = re.findall(r"<img [^>]*src=\"data:image/png;base64,", text)
    assert len(imgs) >= 6
    n = analyze(*(lambda d: (d.vehicle, d.controller))(load_example("paper_despin"))).nutation.to_dict()
    assert f"{n['tau_exact_s']:.5g} s" in text and "STABLE" in text
    assert "Inputs as loaded" in text and "0.6 ft*lbf/deg" in text


@pytest.mark.parametrize("args", [["missing.toml"], ["paper_despin", "--locus", "vehicle.bogus"]])
def test_report_bad_input_is_one_line(tmp_path, args):
    args = [str(tmp_path / a) if a.endswith(".toml") else a for a in args]
    p = forkcli.run(["report", *args, "-o", str(tmp_path / "r.html")])
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not (tmp_path / "r.html").exists()


def test_report_renders_in_headless_chromium(report, tmp_path):
    driver = chromium(tmp_path)
    try:
        driver.get(report.as_uri())
        state = driver.execute_script(
            "return Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight]);")
        assert len(state) >= 6
        assert all(c and w > 100 and h > 100 for c, w, h in state), state
        errors = [e for e in driver.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
        assert not errors, errors
        body = driver.find_element("tag name", "body").text
        assert "131.02 s" in body and "220.4 deg" in body and "STABLE" in body
        width = driver.execute_script("return document.documentElement.scrollWidth;")
        assert width <= 1280                              # readable at 1280 px: no horizontal scrolling
        height = driver.execute_script("return document.documentElement.scrollHeight;")
        driver.set_window_size(1280, min(height, 16000))
        shot = tmp_path / "report.png"
        assert driver.save_screenshot(str(shot))
        assert shot.stat().st_size > 50_000
    finally:
        driver.quit()


def test_report_of_a_sampled_design_shows_the_z_domain_results(tmp_path):
    from dualspin.config import set_path, to_toml
    raw = set_path(load_example("paper_despin").raw, "controller.sample_time", "0.1 s")
    cfg = tmp_path / "s.toml"
    cfg.write_text(to_toml(raw))
    out = tmp_path / "s.html"
    p = forkcli.run(["report", str(cfg), "-o", str(out)], timeout=300)
    assert p.returncode == 0, p.stderr
    text = out.read_text()
    d = load_example("paper_despin")
    from dualspin import analyze as an
    from dualspin.config import design_from_dict
    ds = design_from_dict(raw)
    tau = an(ds.vehicle, ds.controller).to_dict()["sampled"]["modes"][0]["tau_exact_s"]
    assert "Sampled-data controller (T = 0.1 s)" in text and f"{tau:.5g} s" in text
    assert d.controller.sampling is None

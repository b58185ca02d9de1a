"""Dask: the same sweep and Monte Carlo on a LocalCluster with two workers give identical results."""

from __future__ import annotations

import numpy as np
import pytest

from dualspin import load_example
from dualspin import montecarlo as mc
from dualspin import sweep as sw
from dualspin.distributed import close, connect

from . import forkcli


@pytest.fixture(scope="module")
def client():
    c = connect("local")
    assert len(c.scheduler_info()["workers"]) == 2
    yield c
    close(c)


def test_sweep_on_dask_equals_local(client):
    d = load_example("paper_despin")
    axes = [sw.parse_vary(d, "vehicle.spin_rate=20rpm:120rpm:50"),
            sw.parse_vary(d, "vehicle.Ixz_payload=10slug*ft**2:40slug*ft**2:4")]
    local = sw.sweep(d, axes, exact=True, chunk=37)
    remote = sw.sweep(d, axes, exact=True, chunk=37, client=client)
    assert local.columns.keys() == remote.columns.keys()
    for k in local.columns:
        np.testing.assert_array_equal(local.columns[k], remote.columns[k], err_msg=k)
    assert local.boundaries == remote.boundaries


def test_montecarlo_on_dask_equals_local(client):
    d = load_example("paper_despin")
    disps = [mc.parse_disperse(d, "vehicle.Ixz_payload=normal(30 slug*ft**2, 5 slug*ft**2)"),
             mc.parse_disperse(d, "vehicle.spin_rate=uniform(60rpm, 80rpm)")]
    local = mc.run(d, disps, 20_000, seed=3, chunk=4096)
    remote = mc.run(d, disps, 20_000, seed=3, chunk=4096, client=client)
    assert local.to_dict() == remote.to_dict()


def test_unreachable_scheduler_is_a_one_line_error():
    from dualspin import DualSpinError
    with pytest.raises(DualSpinError) as e:
        connect("tcp://127.0.0.1:9", timeout=2)
    assert e.value.key == "--dask" and "\n" not in str(e.value)


def test_cli_dask_local_equals_the_local_run():
    import json
    base = ["montecarlo", "paper_despin", "--samples", "3000", "--chunk", "1000",
            "--disperse", "vehicle.spin_rate=uniform(60rpm,80rpm)", "--seed", "5", "--json"]
    local = forkcli.run(base, timeout=300)
    remote = forkcli.run(base + ["--dask", "local"], timeout=300)
    assert local.returncode == remote.returncode == 0, remote.stderr
    assert json.loads(local.stdout) == json.loads(remote.stdout)

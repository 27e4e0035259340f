"""vrdrive.sweep: sequential, and on a two-worker Dask LocalCluster, the same results in order."""

import pytest

import vrdrive
from conftest import without_seconds

BEST = "examples/configs/rs1410-best.ron"
SLIDING = "examples/configs/rs1410-sliding-mode.ron"
FLUX_MAP = "crates/vr-py/tests/data/srm-6-4-min-copper.ron"

CONFIGS = (
    [BEST, SLIDING, FLUX_MAP, BEST],
    [{"duration": 0.002}, {"duration": 0.002, "speed": 2.0}, {"duration": 0.002}, {"duration": 0.002, "torque": 80.0}],
)


def test_sequential_equals_single_runs():
    res = vrdrive.sweep(*CONFIGS)
    assert len(res) == 4
    for r, path, o in zip(res, *CONFIGS):
        assert without_seconds(r) == without_seconds(vrdrive.load_drive(path).simulate(trace=False, **o))
        assert r["inputs"]["drive"] == path


def test_dask_local_cluster_equals_sequential():
    distributed = pytest.importorskip("distributed")
    seq = vrdrive.sweep(*CONFIGS)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        with distributed.Client(c) as client:
            par = vrdrive.sweep(*CONFIGS, client=client)
            assert [without_seconds(r) for r in par] == [without_seconds(r) for r in seq]
            # A failing configuration is named, and nothing partial comes back.
            bad = [{"duration": 0.002}, {"torque": 5.0}]
            with pytest.raises(vrdrive.VrdError, match=r"configuration 1 \(.*rs1410-velocity-step.ron, torque=5.0\)"):
                vrdrive.sweep([BEST, "examples/configs/rs1410-velocity-step.ron"], bad, client=client)


def test_bad_sweeps_name_the_argument():
    with pytest.raises(TypeError, match="overrides"):
        vrdrive.sweep([BEST], [{"speed": "fast"}])
    with pytest.raises(TypeError, match="overrides"):
        vrdrive.sweep([BEST], [{"bus": 200.0}])
    with pytest.raises(ValueError, match="2 drive files and 3 overrides"):
        vrdrive.sweep([BEST, SLIDING], [{}, {}, {}])
    with pytest.raises(vrdrive.VrdError, match=r"configuration 0 \(no/such.ron\)"):
        vrdrive.sweep("no/such.ron")
    # One drive file and many overrides: that file with each.
    res = vrdrive.sweep(BEST, [{"duration": 0.001}, {"duration": 0.001, "torque": 100.0}])
    assert [r["inputs"]["torque_override"] for r in res] == [None, 100.0]

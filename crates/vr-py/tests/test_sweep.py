"""vrdrive.sweep: sequential, and on a two-worker Dask LocalCluster, the same results in order."""

import types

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


class _Future:
    def __init__(self, value=None, error=None):
        self.value, self.error = value, error

    def result(self):
        if self.error is not None:
            raise self.error
        return self.value


class _DyingClient:
    """A client whose third task's worker died (what distributed raises then: KilledWorker)."""

    def __init__(self):
        self.cancelled = None

    def map(self, fn, paths, overrides, key, pure):
        assert pure is False and len(set(key)) == len(key)
        from distributed.scheduler import KilledWorker

        return [_Future(error=KilledWorker(k, types.SimpleNamespace(address="tcp://127.0.0.1:1"), 3)) if i == 2 else _Future(value={"i": i})
                for i, k in enumerate(key)]

    def cancel(self, futures):
        self.cancelled = futures


def test_a_dead_worker_names_the_configuration_and_returns_nothing():
    pytest.importorskip("distributed")
    client = _DyingClient()
    with pytest.raises(vrdrive.VrdError, match=r"configuration 2 \(.*sliding-mode.ron, speed=2.0\): KilledWorker"):
        vrdrive.sweep([BEST, BEST, SLIDING, BEST], [{}, {}, {"speed": 2.0}, {}], client=client)
    assert client.cancelled is not None and len(client.cancelled) == 4

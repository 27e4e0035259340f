"""Speed-up of vrdrive.sweep on a two-worker Dask LocalCluster over the sequential sweep: 16
configurations of the RS-1410 best loop (torque x speed, 50 ms runs each). The cluster's start is
left out; the results are checked equal.

    python crates/vr-py/examples/bench_sweep.py [--workers 2] [--duration 0.05]
"""

import argparse
import time

from distributed import Client, LocalCluster

import vrdrive

BEST = "examples/configs/rs1410-best.ron"


def strip(r):
    return {k: v for k, v in r.items() if k != "seconds"}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=0.05)
    a = ap.parse_args()
    overrides = [{"torque": t, "speed": w, "duration": a.duration} for t in (50.0, 100.0, 140.0, 170.0)
                 for w in (1.0, 2.0, 3.0, 4.0)]
    t0 = time.perf_counter()
    seq = vrdrive.sweep(BEST, overrides)
    t_seq = time.perf_counter() - t0
    with LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        with Client(c) as client:
            vrdrive.sweep(BEST, overrides[:a.workers], client=client)  # workers warm: the module imported
            t0 = time.perf_counter()
            par = vrdrive.sweep(BEST, overrides, client=client)
            t_par = time.perf_counter() - t0
    assert [strip(r) for r in par] == [strip(r) for r in seq]
    print(f"16 configurations: sequential {t_seq:.2f} s, {a.workers} workers {t_par:.2f} s, "
          f"speed-up {t_seq / t_par:.2f}x (results equal)")


if __name__ == "__main__":
    main()

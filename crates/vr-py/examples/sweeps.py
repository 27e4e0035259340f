"""Two sweeps with vrdrive.sweep: a closed-loop operating map of the RS-1410 (torque x speed:
torque ripple and copper loss of the best loop), and a Monte-Carlo of the controller's
resistance and R_1 error (its model against the plant) with and without the adaptive drive.

    python crates/vr-py/examples/sweeps.py              (sequential)
    python crates/vr-py/examples/sweeps.py --dask 2     (on a LocalCluster of 2 worker processes)
    python crates/vr-py/examples/sweeps.py --scheduler tcp://host:8786   (any Dask cluster)
"""

import argparse
import os
import tempfile

import numpy as np

import vrdrive

ROOT = os.getcwd()
BEST = "examples/configs/rs1410-best.ron"
MISMATCH = "examples/configs/rs1410-best-mismatch.ron"


def operating_map(client):
    torques = [50.0, 100.0, 170.0]
    speeds = [1.0, 2.0, 3.14159, 5.0]
    overrides = [{"torque": t, "speed": w, "duration": 0.02} for t in torques for w in speeds]
    res = vrdrive.sweep(BEST, overrides, client=client)
    print("operating map of the best loop (RS-1410, 300 V): torque ripple % p-p / copper loss W")
    print("torque \\ speed " + "".join(f"{w:>16.2f}" for w in speeds))
    for i, t in enumerate(torques):
        cells = res[i * len(speeds):(i + 1) * len(speeds)]
        print(f"{t:14.0f} " + "".join(f"{c['torque_ripple_pp_percent']:8.2f} / {c['copper_loss_w']:5.0f}" for c in cells))


def monte_carlo(client, n=8, seed=1):
    rng = np.random.default_rng(seed)
    text = open(MISMATCH).read()
    motor = os.path.join(ROOT, "crates/vr-rs1410/rs1410.ron")
    text = text.replace('File("../../crates/vr-rs1410/rs1410.ron")', f"File({motor!r})".replace("'", '"'))
    # 140 N·m, designed and commanded: a controller whose R_1 is 10 % low cannot design 170 N·m within
    # its flux limit (its model says so, correctly for itself).
    text = text.replace("torque: 170.0,", "torque: 140.0,").replace("Constant(170.0)", "Constant(140.0)")
    tmp = tempfile.mkdtemp(prefix="vrdrive-mc-")
    files, factors = [], []
    for k in range(n):
        rf, r1f = rng.normal(1.0, 0.1, 2)
        factors.append((rf, r1f))
        for adaptive in (False, True):
            body = text.replace("resistance_factor: 1.1, r1_factor: 1.1", f"resistance_factor: {rf:.6f}, r1_factor: {r1f:.6f}")
            if not adaptive:
                body = body.replace("adaptation: Some(Adaptation(window_s: 0.01)),", "")
            path = os.path.join(tmp, f"mc-{k}-{'adaptive' if adaptive else 'fixed'}.ron")
            with open(path, "w") as f:
                f.write(body)
            files.append(path)
    res = vrdrive.sweep(files, client=client)
    print(f"Monte-Carlo at 140 N·m: controller resistance and R_1 each N(1, 0.1) times the plant's, {n} draws, 80 ms runs")
    print(f"{'r factor':>9} {'R_1 factor':>10} {'fixed ripple %':>15} {'adaptive ripple %':>18}")
    for k, (rf, r1f) in enumerate(factors):
        fixed, adaptive = res[2 * k], res[2 * k + 1]
        print(f"{rf:9.3f} {r1f:10.3f} {fixed['torque_ripple_pp_percent']:15.2f} {adaptive['torque_ripple_pp_percent']:18.2f}")
    f = [res[2 * k]["torque_ripple_pp_percent"] for k in range(n)]
    a = [res[2 * k + 1]["torque_ripple_pp_percent"] for k in range(n)]
    print(f"mean ripple: fixed {np.mean(f):.2f} %, adaptive {np.mean(a):.2f} %")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dask", type=int, default=0, help="run on a LocalCluster of this many worker processes")
    ap.add_argument("--scheduler", help="address of a running Dask scheduler")
    a = ap.parse_args()
    client = None
    if a.scheduler or a.dask:
        from distributed import Client, LocalCluster

        client = Client(a.scheduler) if a.scheduler else Client(
            LocalCluster(n_workers=a.dask, threads_per_worker=1, processes=True, dashboard_address=None))
    operating_map(client)
    monte_carlo(client)
    if client is not None:
        client.close()


if __name__ == "__main__":
    main()

"""Speed of vrdrive/SRM-v0: steps per second and simulated seconds per wall second, for the
voltage action on the RS-1410 (examples/configs/rs1410-best.ron: 25 kHz, the constant-speed fast
path), through gymnasium.make (its wrappers included), a zero and a random action.

    python crates/vr-py/examples/bench_env.py [--steps N]
"""

import argparse
import time

import gymnasium
import numpy as np

import vrdrive  # noqa: F401


def bench(drive, steps, **kw):
    env = gymnasium.make("vrdrive/SRM-v0", drive=drive, **kw)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(0.0, 0.5, (1000, env.action_space.shape[0])).astype(np.float32)
    env.step(actions[0])  # the first step passes the environment checker
    t0 = time.perf_counter()
    for k in range(steps):
        _, _, term, trunc, _ = env.step(actions[k % 1000])
        if term or trunc:
            env.reset()
    wall = time.perf_counter() - t0
    return steps / wall, steps * env.unwrapped.step_s / wall


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=200_000)
    a = ap.parse_args()
    for drive, kw in [("examples/configs/rs1410-best.ron", {}),
                      ("examples/configs/rs1410-best.ron", {"pwm": True}),
                      ("examples/configs/srm-8-6-deadbeat.ron", {})]:
        sps, sim = bench(drive, a.steps, **kw)
        print(f"{drive} {kw}: {sps:,.0f} steps/s, {sim:.2f} simulated s per wall s")


if __name__ == "__main__":
    main()

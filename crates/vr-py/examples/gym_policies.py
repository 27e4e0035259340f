"""A random policy and a PI flux policy on vrdrive/SRM-v0 (the voltage action), against the
shipped best loop (deadbeat flux control, examples/configs/rs1410-best.ron) on the same motor,
bus, load and command. Nothing is trained: this shows the environment's interface and what a
plain hand-written policy reaches.

    python crates/vr-py/examples/gym_policies.py       (from the repository root)
"""

import gymnasium
import numpy as np

import vrdrive

DRIVE = "examples/configs/rs1410-best.ron"
EPISODE_S = 0.02


def run_episode(env, policy, seed=0):
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += reward
        done = terminated or truncated
    return total, env.unwrapped.summary()


def main():
    names = ["flux", "current", "flux_ref"]
    env = gymnasium.make("vrdrive/SRM-v0", drive=DRIVE, episode_s=EPISODE_S, normalize=False, observation=names)
    u = env.unwrapped
    p, ts, bus, r = 3, u.step_s, 300.0, 1.5

    rng = np.random.default_rng(0)

    def random_policy(obs):
        return rng.uniform(-1.0, 1.0, p).astype(np.float32)

    # PI on each phase's flux (eq. 26's flux error): v = r i + kp (Phi* - Phi) / Ts + ki sum(Phi* - Phi),
    # the set point Phi* being the drive file's torque-sharing profile (observation "flux_ref").
    kp, ki = 0.6, 0.05 / ts
    integral = np.zeros(p)

    def pi_policy(obs):
        flux, current, flux_ref = obs[:p], obs[p:2 * p], obs[2 * p:]
        e = flux_ref - flux
        integral[:] += e
        v = r * current + kp * e / ts + ki * integral
        return np.clip(v / bus, -1.0, 1.0).astype(np.float32)

    rows = []
    for name, policy in [("random", random_policy), ("PI flux", pi_policy)]:
        integral[:] = 0.0
        ret, s = run_episode(env, policy)
        rows.append((name, ret, s))
    best = vrdrive.load_drive(DRIVE).simulate(duration=EPISODE_S, trace=False)
    print(f"{EPISODE_S * 1e3:.0f} ms of {DRIVE} at 170 N·m ({u.episode_steps} steps of {ts * 1e6:.0f} µs)")
    print(f"{'policy':22} {'return':>12} {'mean torque':>12} {'ripple % p-p':>13} {'copper W':>9}")
    for name, ret, s in rows:
        print(f"{name:22} {ret:12.4g} {s['torque_mean']:12.2f} {s['torque_ripple_pp_percent']:13.2f} "
              f"{s['copper_loss_w']:9.1f}")
    print(f"{'best loop (deadbeat)':22} {'':>12} {best['torque_mean']:12.2f} {best['torque_ripple_pp_percent']:13.2f} "
          f"{best['copper_loss_w']:9.1f}")


if __name__ == "__main__":
    main()

"""The Gymnasium environment vrdrive/SRM-v0: the checker, seeded reproducibility, the time limit,
the torque action, flux maps, and the physics of the voltage action against a plain integration."""

import pickle

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vrdrive  # noqa: F401  (registers vrdrive/SRM-v0)
from vrdrive.gym import SRMEnv

BEST = "examples/configs/rs1410-best.ron"
FLUX_MAP = "crates/vr-py/tests/data/srm-6-4-min-copper.ron"


@pytest.mark.parametrize("drive,kw", [(BEST, {}), (FLUX_MAP, {}), (BEST, {"action": "torque", "periods_per_step": 5}),
                                      (BEST, {"pwm": True, "observation": ["angle", "torque", "reference", "flux_ref"]})])
def test_check_env(drive, kw):
    env = gymnasium.make("vrdrive/SRM-v0", drive=drive, episode_s=0.002, **kw)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def episode(env, seed, steps=300):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        out.append(np.append(obs, r))
        if term or trunc:
            break
    return out, info


def test_seeded_episode_is_reproduced():
    kw = dict(drive=BEST, reference_range=(50.0, 170.0), speed_range=(1.0, 4.0))
    a, ia = episode(gymnasium.make("vrdrive/SRM-v0", **kw), seed=7)
    env = gymnasium.make("vrdrive/SRM-v0", **kw)
    b, ib = episode(env, seed=7)
    assert ia == ib
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    # The same environment after other episodes: a reset restores everything a run changed.
    episode(env, seed=3)
    c, ic = episode(env, seed=7)
    assert ic == ia and all(np.array_equal(x, y) for x, y in zip(a, c))
    d, idd = episode(env, seed=8)
    assert idd != ia


def test_episodes_are_time_limited():
    env = gymnasium.make("vrdrive/SRM-v0", drive=BEST, episode_s=0.001)
    env.reset(seed=0)
    u = env.unwrapped
    assert u.episode_steps == 25 and abs(u.step_s - 4e-5) < 1e-15
    for k in range(1, 26):
        _, _, term, trunc, _ = env.step(np.zeros(3, np.float32))
        assert not term
        assert trunc == (k == 25)


def test_voltage_action_obeys_faradays_law():
    """Each phase at a constant fraction of the bus: its flux changes by the integral of v - r i
    (the winding's voltage equation), summed here by the trapezoidal rule over the sampled
    currents. Checked in SI units (normalize=False)."""
    env = SRMEnv(BEST, normalize=False, random_start=False, observation=["flux", "current"], episode_s=0.01)
    obs, _ = env.reset(seed=0)
    bus, r, h = 300.0, 1.5, env.step_s
    a = np.array([0.2, 0.05, 0.1])
    flux0, i_prev = obs[:3].astype(float), obs[3:].astype(float)
    integral = np.zeros(3)
    for _ in range(50):
        obs, *_ = env.step(a.astype(np.float32))
        i = obs[3:].astype(float)
        integral += 0.5 * (i + i_prev) * h
        i_prev = i
    change = obs[:3] - flux0
    want = a * bus * 50 * h - r * integral
    np.testing.assert_allclose(change, want, rtol=2e-3)
    assert np.all(np.abs(r * integral) > 1e-3 * np.abs(want))  # the ohmic drop is part of it


def test_substeps_converge():
    """Four RK4 steps a period (the default) against forty: the same flux to 1e-6 relative."""
    runs = []
    for n in (4, 40):
        env = SRMEnv(BEST, normalize=False, random_start=False, substeps=n, observation=["flux"])
        env.reset(seed=0)
        rng = np.random.default_rng(1)
        for _ in range(200):
            obs, *_ = env.step(rng.uniform(-0.3, 1.0, 3).astype(np.float32))
        runs.append(obs)
    np.testing.assert_allclose(runs[0], runs[1], rtol=1e-6, atol=1e-9)


def test_energy_balance_of_an_episode():
    env = SRMEnv(BEST, episode_s=0.004)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(rng.uniform(0.0, 0.3, 3).astype(np.float32))
        done = term or trunc
    s = env.summary()
    assert abs(s["energy_residual_percent"]) < 1e-3, s["energy_residual_percent"]


def test_torque_action_follows_the_command():
    env = SRMEnv(BEST, action="torque", periods_per_step=25, normalize=False, torque_scale=200.0,
                 observation=["torque", "reference"])
    env.reset(seed=0)
    for _ in range(8):
        obs, reward, *_ = env.step(np.array([0.5], np.float32))
    assert abs(obs[0] - 100.0) < 5.0  # the file's loop delivers the commanded 100 N·m
    assert abs(reward - (-(obs[0] - 170.0) ** 2 - 0.1 * env.state()["current_a"].dot(
        env.state()["current_a"]) * 1.5)) < 1e-6 * abs(reward)


def test_bad_configuration_names_the_argument():
    with pytest.raises(ValueError, match="action"):
        SRMEnv(BEST, action="current")
    with pytest.raises(ValueError, match="observation"):
        SRMEnv(BEST, observation=["angle", "temperature"])
    with pytest.raises(ValueError, match="periods_per_step"):
        SRMEnv(BEST, periods_per_step=0)
    with pytest.raises(vrdrive.VrdError, match="no/such"):
        SRMEnv("no/such.ron")
    env = SRMEnv(BEST)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(2, np.float32))


def test_env_pickles():
    env = SRMEnv(FLUX_MAP, episode_s=0.001, reference_range=(1.0, 5.0))
    e2 = pickle.loads(pickle.dumps(env))
    a, _ = episode(env, seed=4, steps=20)
    b, _ = episode(e2, seed=4, steps=20)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_episode_ends_when_a_flux_leaves_the_limit():
    """The whole bus on every phase: the fluxes climb at most at the bus voltage until one passes
    1.5 times the flux limit (0.85 Wb), which ends the episode (terminated, not truncated)."""
    env = SRMEnv(BEST, normalize=False, observation=["flux"], random_start=False)
    env.reset(seed=0)
    for k in range(1000):
        obs, _, term, trunc, _ = env.step(np.ones(3, np.float32))
        if term:
            break
    assert term and not trunc
    assert np.max(np.abs(obs)) > 1.5 * 0.85
    # Flux grows at the bus voltage less the ohmic drop: no sooner than 0.42 Wb / 300 V.
    assert (k + 1) * env.step_s >= (1.5 * 0.85 - 0.85) / 300.0

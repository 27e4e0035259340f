"""The Gymnasium environment ``vrdrive/SRM-v0``: a switched-reluctance drive, one controller
period a step.

    import gymnasium, vrdrive
    env = gymnasium.make("vrdrive/SRM-v0", drive="examples/configs/rs1410-best.ron")
    obs, info = env.reset(seed=1)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Any drive file ``vrd simulate`` reads works (the RS-1410, the flux maps): the motor, bus, load,
feedforward and reference come from it. What follows is the default; every item is a keyword of
:class:`SRMEnv` (docs/python.md has the table).

* Action (``action="voltage"``): each phase's voltage as a fraction of the bus, in [-1, 1],
  applied over the period as its average (``pwm=True``: one centred PWM pulse, as an inverter
  does). ``action="torque"``: the torque command as a fraction of ``torque_scale`` in [-1, 1], on
  top of the drive file's own feedforward and inner loop (outer-loop learning).
* Observation (``observation=["angle", "speed", "flux", "current"]``): cos and sin of the
  electrical angle ``2 pi x / period``, the speed, each phase's flux and current; more names:
  ``voltage``, ``torque``, ``reference``, ``current_ref``, ``flux_ref``. With ``normalize=True``
  each is divided by its scale (flux limit, the largest current within it, the file's speed, the
  motor's ripple-free torque, the bus): ``env.unwrapped.scales()``.
* Reward: ``-((T - T*) / T_s)**2 - copper_weight * P_cu / P_s`` at the end of the step, T the
  motor's torque, T* the reference, ``P_cu = r sum i_j**2``, ``P_s = r I_s**2`` (all scales 1 with
  ``normalize=False``: N·m and W). ``reward_fn(env)`` replaces it.
* Episodes end (``truncated``) after ``episode_s`` (default: the file's ``duration_s``), and
  (``terminated``) when a flux leaves ``flux_stop`` times the flux limit or the run diverges.
* ``reset(seed=...)`` draws the rotor's start position over a tooth period (``random_start``), and
  the reference and speed from ``reference_range`` and ``speed_range`` when given, from the
  environment's own generator: the same seed gives the same episode, step for step.
"""

import os

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _vrdrive

ENV_ID = "vrdrive/SRM-v0"


def _register():
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="vrdrive.gym:SRMEnv")


def _make(kwargs):
    return SRMEnv(**kwargs)


class SRMEnv(gymnasium.Env):
    """A switched-reluctance drive as a Gymnasium environment (see the module's docstring).

    Keywords: ``drive`` (a drive file), ``action`` ("voltage" or "torque"), ``control_hz`` (the
    voltage action's rate; default the file's loop rate), ``substeps`` (RK4 steps a period;
    default 4 for the voltage action, the file's step for the torque action), ``pwm``,
    ``periods_per_step``, ``observation`` (a list of names), ``normalize``, ``copper_weight``,
    ``episode_s``, ``flux_stop``, ``torque_scale``, ``reference`` (N·m or N; default the file's
    constant command), ``reference_range`` and ``speed_range`` ((low, high), drawn at reset),
    ``random_start``, ``reward_fn`` (a function of the environment returning the reward).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        drive,
        action="voltage",
        control_hz=None,
        substeps=None,
        pwm=False,
        periods_per_step=1,
        observation=None,
        normalize=True,
        copper_weight=0.1,
        episode_s=None,
        flux_stop=1.5,
        torque_scale=None,
        reference=None,
        reference_range=None,
        speed_range=None,
        random_start=True,
        reward_fn=None,
        render_mode=None,
    ):
        self._kwargs = dict(
            drive=os.fspath(drive), action=action, control_hz=control_hz, substeps=substeps, pwm=pwm,
            periods_per_step=periods_per_step, observation=observation, normalize=normalize,
            copper_weight=copper_weight, episode_s=episode_s, flux_stop=flux_stop, torque_scale=torque_scale,
            reference=reference, reference_range=reference_range, speed_range=speed_range,
            random_start=random_start, reward_fn=reward_fn,
        )
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r}: this environment does not render")
        for name, r in (("reference_range", reference_range), ("speed_range", speed_range)):
            if r is not None and not (len(r) == 2 and float(r[0]) <= float(r[1])):
                raise ValueError(f"{name}={r!r}: expected (low, high) with low <= high")
        self._core = _vrdrive.EnvCore(
            os.fspath(drive), action=action, control_hz=control_hz, substeps=substeps, pwm=pwm,
            periods_per_step=periods_per_step, observation=None if observation is None else list(observation),
            normalize=normalize, copper_weight=copper_weight, episode_s=episode_s, flux_stop=flux_stop,
            torque_scale=torque_scale,
        )
        self._reference = reference
        self._reference_range = reference_range
        self._speed_range = speed_range
        self._random_start = random_start
        self._reward_fn = reward_fn
        self.action_space = spaces.Box(-1.0, 1.0, (self._core.action_size,), dtype=np.float32)
        lo, hi = self._core.obs_bounds()
        self.observation_space = spaces.Box(np.array(lo, np.float32), np.array(hi, np.float32), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        """Start an episode; ``options`` may set ``reference``, ``speed`` and ``start_position``."""
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        start = rng.uniform(0.0, self._core.motor_period) if self._random_start else 0.0
        reference = self._reference
        if self._reference_range is not None:
            reference = float(rng.uniform(*self._reference_range))
        speed = None
        if self._speed_range is not None:
            speed = float(rng.uniform(*self._speed_range))
        start = float(options.get("start_position", start))
        reference = options.get("reference", reference)
        speed = options.get("speed", speed)
        obs = self._core.reset(start, None if reference is None else float(reference),
                               None if speed is None else float(speed))
        return obs, {"start_position": start, "reference": self._core.reference, "speed": speed}

    def step(self, action):
        obs, reward, terminated, truncated = self._core.step(action)
        if self._reward_fn is not None:
            reward = float(self._reward_fn(self))
        if terminated and self._core.last_error is not None:
            return obs, reward, terminated, truncated, {"error": self._core.last_error}
        return obs, reward, terminated, truncated, {}

    def state(self):
        """The drive's state in SI units (``Run.state()``'s keys, ``flux_ref_wb``, ``reference``)."""
        return self._core.state()

    def summary(self):
        """The episode's figures so far: the keys of ``vrd simulate --json``."""
        return self._core.summary()

    def scales(self):
        """The scales of the observation and the reward."""
        return self._core.scales()

    @property
    def step_s(self):
        """One step's duration (s)."""
        return self._core.step_s

    @property
    def episode_steps(self):
        """Steps in an episode (the time limit)."""
        return self._core.episode_steps

    def __reduce__(self):
        return (_make, (self._kwargs,))

"""Type stubs of the compiled core of vrdrive (the package re-exports it)."""

from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike]
__version__: str

class VrdError(ValueError):
    """An error of vr-drive: the message `vrd` prints for the same input."""

class Motor:
    """A motor file as `vrd` loads it; pickles by its path."""
    @property
    def name(self) -> str: ...
    @property
    def path(self) -> str: ...
    @property
    def phases(self) -> int: ...
    @property
    def warnings(self) -> List[str]: ...
    def info(self) -> Dict[str, Any]:
        """The keys of `vrd info --json`."""
    def current(self, x: float, flux_wb: float) -> float:
        """Phase current i(x, Phi) (A) at phase-local position x (rad or m)."""
    def torque(self, x: float, flux_wb: float) -> float:
        """Phase torque T(x, Phi) (N·m or N)."""
    def phase_position(self, x: float, j: int) -> float:
        """Phase j's own position at motor position x."""

class Run:
    """A drive in the middle of a run (the stepping API); pickles by replaying its calls."""
    @property
    def period_s(self) -> float: ...
    @property
    def planned_periods(self) -> int: ...
    def step_period(self, n: int = 1) -> None: ...
    def advance(self, dt_s: float) -> int: ...
    def set_torque_command(self, torque: float) -> None: ...
    def set_speed(self, speed: float) -> None: ...
    def set_load(self, torque: float, extra_inertia: Optional[float] = None) -> None: ...
    def state(self) -> Dict[str, Any]: ...
    def summary(self) -> Dict[str, Any]: ...
    def trace(self) -> Optional[Dict[str, npt.NDArray[np.float64]]]: ...
    def _replay(self, ops: List[Tuple[str, float, Optional[float]]]) -> None: ...

class Drive:
    """A drive file as `vrd simulate` loads it; pickles by its path."""
    @property
    def path(self) -> str: ...
    def simulate(
        self,
        duration: Optional[float] = None,
        speed: Optional[float] = None,
        torque: Optional[float] = None,
        trace: bool = True,
        decimate: int = 1,
    ) -> Dict[str, Any]:
        """The keys of `vrd simulate --json`, and `trace`: the trace CSV's columns as arrays."""
    def start(
        self,
        duration: Optional[float] = None,
        speed: Optional[float] = None,
        torque: Optional[float] = None,
        decimate: Optional[int] = None,
    ) -> Run: ...
    def check(self) -> Dict[str, Any]:
        """The keys of `vrd check --json`."""

class EnvCore:
    """The compiled core of vrdrive.gym.SRMEnv (use that class)."""
    def __init__(
        self,
        drive: _Path,
        action: str = "voltage",
        control_hz: Optional[float] = None,
        substeps: Optional[int] = None,
        pwm: bool = False,
        periods_per_step: int = 1,
        observation: Optional[Sequence[str]] = None,
        normalize: bool = True,
        copper_weight: float = 0.1,
        episode_s: Optional[float] = None,
        flux_stop: float = 1.5,
        torque_scale: Optional[float] = None,
    ) -> None: ...
    def reset(
        self, start_position: float = 0.0, reference: Optional[float] = None, speed: Optional[float] = None
    ) -> npt.NDArray[np.float32]: ...
    def step(self, action: Any) -> Tuple[npt.NDArray[np.float32], float, bool, bool]: ...
    def obs_bounds(self) -> Tuple[List[float], List[float]]: ...
    def scales(self) -> Dict[str, Any]: ...
    def state(self) -> Optional[Dict[str, Any]]: ...
    def summary(self) -> Optional[Dict[str, Any]]: ...
    @property
    def obs_size(self) -> int: ...
    @property
    def action_size(self) -> int: ...
    @property
    def episode_steps(self) -> int: ...
    @property
    def steps(self) -> int: ...
    @property
    def phases(self) -> int: ...
    @property
    def motor_period(self) -> float: ...
    @property
    def step_s(self) -> float: ...
    @property
    def reference(self) -> float: ...
    @property
    def last_error(self) -> Optional[str]: ...

def load_motor(path: _Path) -> Motor: ...
def load_drive(path: _Path) -> Drive: ...
def profile(
    motor: Union[Motor, _Path],
    strategy: str = "min-voltage",
    torque: Optional[float] = None,
    speed: Optional[float] = None,
    samples: int = 360,
    bus_voltage: Optional[float] = None,
) -> Dict[str, Any]:
    """The keys of `vrd profile --json`, and `position`, `flux_wb`, `current_a` arrays."""
def simulate_file(
    path: _Path, speed: Optional[float] = None, torque: Optional[float] = None, duration: Optional[float] = None
) -> Dict[str, Any]: ...
def identify(
    flux: _Path,
    torque: Optional[_Path] = None,
    method: Optional[str] = None,
    teeth: Optional[int] = None,
    pitch: Optional[float] = None,
    phases: int = 3,
    resistance: Optional[float] = None,
    harmonics: Optional[int] = None,
    poly: Optional[int] = None,
    model: str = "separable",
    levels: int = 20,
    flux_limit: Optional[float] = None,
    strict: bool = False,
) -> Dict[str, Any]:
    """The keys of `vrd identify --json`."""

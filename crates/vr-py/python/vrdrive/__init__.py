"""vrdrive: switched-reluctance (variable-reluctance) motor drives from Python.

A thin layer over the Rust crate ``vr_drive`` (the ``vrd`` command line's library): files load as
``vrd`` loads them, figures come back as dicts with the keys of ``vrd ... --json``, arrays as numpy
arrays, and errors raise :class:`VrdError` (a ``ValueError``) with the message ``vrd`` prints.

>>> import vrdrive
>>> m = vrdrive.load_motor("examples/motors/srm-8-6.ron")          # doctest: +SKIP
>>> p = vrdrive.profile(m, strategy="min-copper", torque=9.0, speed=30.0)   # doctest: +SKIP
>>> d = vrdrive.load_drive("examples/configs/rs1410-best.ron")     # doctest: +SKIP
>>> r = d.simulate(duration=0.01)                                  # doctest: +SKIP
>>> r["torque_mean"], r["trace"]["flux_0"]                         # doctest: +SKIP

See docs/python.md for the whole API, the Gymnasium environment ``vrdrive/SRM-v0`` and
:func:`sweep` on a Dask cluster.
"""

from ._vrdrive import (
    Drive,
    Motor,
    Run,
    VrdError,
    __version__,
    identify,
    load_drive,
    load_motor,
    profile,
)
from .sweep import sweep

__all__ = [
    "Drive",
    "Motor",
    "Run",
    "VrdError",
    "__version__",
    "identify",
    "load_drive",
    "load_motor",
    "profile",
    "sweep",
]

try:  # Register vrdrive/SRM-v0 when Gymnasium is installed (vrdrive itself does not need it).
    import gymnasium as _gymnasium
except ImportError:  # pragma: no cover
    _gymnasium = None
if _gymnasium is not None:
    from .gym import _register

    _register()

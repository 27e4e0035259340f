"""``vrdrive.sweep``: many closed-loop runs, one after the other or on a Dask cluster."""

import os
from numbers import Real

from . import _vrdrive
from ._vrdrive import VrdError

_KEYS = ("speed", "torque", "duration")


def _simulate_one(path, override):
    """One ``vrd simulate PATH --json`` with ``override`` (a dict of speed/torque/duration)."""
    return _vrdrive.simulate_file(path, **override)


def _configs(drives, overrides):
    if isinstance(drives, (str, os.PathLike)):
        drives = [drives]
    try:
        drives = [os.fspath(d) for d in drives]
    except TypeError as e:
        raise TypeError(f"sweep(drives=...): expected a drive file's path or a list of them ({e})") from None
    if overrides is None:
        overrides = [{}] * len(drives)
    elif isinstance(overrides, dict):
        overrides = [overrides] * len(drives)
    else:
        overrides = list(overrides)
        if len(drives) == 1 and len(overrides) != 1:
            drives = drives * len(overrides)
    if len(drives) != len(overrides):
        raise ValueError(
            f"sweep: {len(drives)} drive files and {len(overrides)} overrides: give one override dict per drive "
            "file, or one drive file for all of them"
        )
    checked = []
    for i, o in enumerate(overrides):
        if not isinstance(o, dict):
            raise TypeError(f"sweep(overrides=...): item {i} is a {type(o).__name__}, expected a dict")
        for k, v in o.items():
            if k not in _KEYS:
                raise TypeError(f"sweep(overrides=...): item {i} has the key {k!r}; the keys are speed, torque, duration")
            if v is not None and (isinstance(v, bool) or not isinstance(v, Real)):
                raise TypeError(f"sweep(overrides=...): item {i}, {k!r} = {v!r} is not a number (SI units)")
        checked.append({k: (None if v is None else float(v)) for k, v in o.items()})
    return list(zip(drives, checked))


def _describe(e):
    try:
        text = str(e)
    except Exception:  # an exception whose message cannot be made still has a type
        text = repr(type(e))
    return f"{type(e).__name__}: {text}" if not isinstance(e, VrdError) else text


def _name(i, path, override):
    shown = ", ".join(f"{k}={v}" for k, v in override.items())
    return f"configuration {i} ({path}{', ' + shown if shown else ''})"


def sweep(drives, overrides=None, client=None):
    """One ``simulate`` per drive file and override dict, the results (the dicts of
    ``vrd simulate --json``) in the order given.

    ``drives``: a drive file's path or a list of them; ``overrides``: None, one dict for all, or one
    dict per drive file, with the keys ``speed`` (rad/s or m/s, the constant-speed load),
    ``torque`` (the constant torque command) and ``duration`` (s); with one drive file and many
    overrides, that file is run with each. ``client``: None to run here one after the other, or a
    ``dask.distributed.Client`` to run them on its cluster. Each run is deterministic, so the
    results are the same either way (``seconds``, the wall time of a run, aside).

    A run that fails raises :class:`VrdError` naming its configuration (on a cluster, also when
    its worker died); nothing partial is returned.
    """
    configs = _configs(drives, overrides)
    if client is None:
        out = []
        for i, (path, o) in enumerate(configs):
            try:
                out.append(_simulate_one(path, o))
            except VrdError as e:
                raise VrdError(f"sweep: {_name(i, path, o)}: {e}") from e
        return out
    import uuid

    tag = uuid.uuid4().hex[:8]
    futures = client.map(
        _simulate_one,
        [p for p, _ in configs],
        [o for _, o in configs],
        key=[f"vrdrive-sweep-{tag}-{i}" for i in range(len(configs))],
        pure=False,
    )
    out = []
    try:
        for i, (f, (path, o)) in enumerate(zip(futures, configs)):
            try:
                out.append(f.result())
            except Exception as e:  # a VrdError, or the cluster's (a worker that died: KilledWorker)
                raise VrdError(f"sweep: {_name(i, path, o)}: {_describe(e)}") from e
    finally:
        if len(out) < len(futures):
            client.cancel(futures)
    return out

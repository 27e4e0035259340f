"""How vrdrive's objects are rebuilt when unpickled (on a Dask worker, say): from their files."""

from . import _vrdrive


def _motor(path):
    return _vrdrive.load_motor(path)


def _drive(path):
    return _vrdrive.load_drive(path)


def _run(path, duration, speed, torque, decimate, ops):
    run = _vrdrive.load_drive(path).start(duration=duration, speed=speed, torque=torque, decimate=decimate)
    run._replay(ops)
    return run

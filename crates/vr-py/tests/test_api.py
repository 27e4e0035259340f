"""Every function of the package against `vrd`'s JSON (and CSV) of the same call, its errors
against `vrd`'s messages, pickling, and the interpreter released during long runs."""

import csv
import math
import pickle
import threading

import numpy as np
import pytest

import vrdrive
from conftest import vrd_message, without_seconds

MOTORS = [
    "crates/vr-rs1410/rs1410.ron",
    "examples/motors/srm-8-6.ron",
    "tests/data/quirks/srm-8-6-noisy-current.ron",
]


def read_csv_columns(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    return {h: np.array([float(r[c]) if r[c] != "" else math.nan for r in body]) for c, h in enumerate(header)}


@pytest.mark.parametrize("path", MOTORS)
def test_info_equals_vrd_info(path, vrd):
    code, want, err = vrd("info", path, "--json")
    assert code == 0, err
    assert vrdrive.load_motor(path).info() == want


@pytest.mark.parametrize(
    "path,strategy,torque,speed",
    [
        ("examples/motors/srm-8-6.ron", "min-copper", 9.0, 30.0),
        ("crates/vr-rs1410/rs1410.ron", "min-voltage", 170.0, 6.283185307179586),
        ("tests/data/quirks/srm-8-6-noisy-current.ron", "sinusoidal", 5.0, None),
        # A generating torque: the mirrored profile of its magnitude, as `vrd profile` makes it.
        ("crates/vr-rs1410/rs1410.ron", "min-copper", -100.0, None),
    ],
)
def test_profile_equals_vrd_profile(path, strategy, torque, speed, vrd, tmp_path):
    args = ["profile", path, "--strategy", strategy, "--torque", torque, "--samples", 120, "--json"]
    if speed is not None:
        args += ["--speed", repr(speed)]
    code, want, err = vrd(*args, "--csv", tmp_path / "p.csv")
    assert code == 0, err
    got = vrdrive.profile(vrdrive.load_motor(path), strategy=strategy, torque=torque, speed=speed, samples=120)
    arrays = {k: got.pop(k) for k in ("position", "flux_wb", "current_a")}
    assert without_seconds(got) == without_seconds(want)
    cols = read_csv_columns(tmp_path / "p.csv")
    for k, v in arrays.items():
        assert isinstance(v, np.ndarray) and v.dtype == np.float64
        np.testing.assert_array_equal(v, cols[k])
    # A path works as the motor too.
    assert without_seconds(vrdrive.profile(path, strategy=strategy, torque=torque, speed=speed, samples=120)).keys() >= {
        "torque_mean", "position"}


@pytest.mark.parametrize(
    "path,overrides",
    [
        ("examples/configs/rs1410-best.ron", {"duration": 0.004}),
        ("examples/configs/rs1410-sliding-mode.ron", {"duration": 0.003, "speed": 2.0, "torque": 120.0}),
        ("crates/vr-py/tests/data/srm-6-4-min-copper.ron", {"duration": 0.004, "torque": 2.0}),
    ],
)
def test_simulate_equals_vrd_simulate(path, overrides, vrd, tmp_path):
    args = ["simulate", path, "--json", "--csv", tmp_path / "t.csv"]
    for k, v in overrides.items():
        args += [f"--{k}", repr(v)]
    code, want, err = vrd(*args)
    assert code == 0, err
    got = vrdrive.load_drive(path).simulate(**overrides)
    trace = got.pop("trace")
    assert without_seconds(got) == without_seconds(want)
    cols = read_csv_columns(tmp_path / "t.csv")
    assert list(trace) == list(cols)
    for k in cols:
        np.testing.assert_array_equal(trace[k], cols[k], err_msg=k)
    # The module-level call (what a sweep sends to a worker) gives the same figures, and so does
    # the same drive object again (it keeps its built drive between calls).
    for o in (overrides, {"duration": 0.001}, overrides):  # the second and third from its per-process cache
        again = vrdrive._vrdrive.simulate_file(path, **o)
    assert without_seconds(again) == without_seconds(want)
    d = vrdrive.load_drive(path)
    first = d.simulate(**overrides, trace=False)
    other = dict(overrides, duration=0.001)
    d.simulate(**other, trace=False)
    assert without_seconds(d.simulate(**overrides, trace=False)) == without_seconds(first) == without_seconds(want)


def test_identify_equals_vrd_identify(vrd, tmp_path):
    code, _, err = vrd("campaign", "crates/vr-rs1410/rs1410.ron", "--out", tmp_path, "--positions", 12,
                       "--torque-positions", 24, "--json")
    assert code == 0, err
    flux, torque = tmp_path / "flux_experiment.csv", tmp_path / "torque_experiment.csv"
    code, want, err = vrd("identify", "--flux", flux, "--torque", torque, "--method", "b", "--teeth", 150,
                          "--phases", 3, "--resistance", 1.5, "--json")
    assert code == 0, err
    got = vrdrive.identify(flux=str(flux), torque=str(torque), method="b", teeth=150, phases=3, resistance=1.5)
    assert without_seconds(got) == without_seconds(want)
    # The paper's motor comes back: R_0 within a percent of the file's.
    assert got["torque_error_percent"] < 2.0


def test_stepping_api_is_the_run(root):
    """advance() over a whole run gives the figures of simulate() on the same file."""
    d = vrdrive.load_drive("examples/configs/rs1410-best.ron")
    whole = d.simulate(duration=0.004, trace=False)
    run = d.start(duration=0.004)
    n = run.advance(0.004)
    assert n == run.planned_periods == 100
    assert without_seconds(run.summary()) == without_seconds(whole)
    s = run.state()
    assert s["periods"] == 100 and abs(s["time_s"] - 0.004) < 1e-12
    assert s["flux_wb"].shape == (3,) and s["current_a"].shape == (3,)
    assert s["flux"] is s["flux_wb"] and s["current"] is s["current_a"]
    # The state's torque is the motor's torque at the state's fluxes (the model, called directly).
    m = vrdrive.load_motor("crates/vr-rs1410/rs1410.ron")
    t = sum(m.torque(m.phase_position(s["position"], j), f) for j, f in enumerate(s["flux_wb"]))
    assert abs(t - s["torque"]) <= 1e-9 * max(1.0, abs(t))


def test_run_commands_change_the_run():
    run = vrdrive.load_drive("examples/configs/rs1410-best.ron").start(duration=0.02)
    run.advance(0.004)
    run.set_torque_command(100.0)
    run.advance(0.004)
    assert abs(run.state()["torque"] - 100.0) < 10.0
    run.set_speed(3.0)
    run.step_period()
    assert run.state()["speed"] == 3.0
    run.set_load(5.0, extra_inertia=0.1)
    run.advance(0.002)
    assert run.state()["speed"] != 3.0  # free now: the 100 N·m accelerate it
    with pytest.raises(vrdrive.VrdError, match="speed"):
        run.set_speed(float("nan"))


def test_errors_carry_vrd_messages(vrd, tmp_path):
    bad = tmp_path / "bad.ron"
    bad.write_text('Drive(\n  motor: File("x.ron"),\n  load: Bogus,\n)\n')
    cases = [
        (["simulate", bad, "--json"], lambda: vrdrive.load_drive(str(bad))),
        (["simulate", "no/such.ron", "--json"], lambda: vrdrive.load_drive("no/such.ron")),
        (["simulate", "examples/configs/rs1410-velocity-step.ron", "--torque", "5"],
         lambda: vrdrive.load_drive("examples/configs/rs1410-velocity-step.ron").simulate(torque=5.0)),
        (["simulate", "examples/configs/rs1410-best.ron", "--duration=-1"],
         lambda: vrdrive.load_drive("examples/configs/rs1410-best.ron").simulate(duration=-1.0)),
        (["profile", "examples/motors/srm-8-6.ron", "--strategy", "min-copper", "--torque", "1e6"],
         lambda: vrdrive.profile("examples/motors/srm-8-6.ron", strategy="min-copper", torque=1e6)),
        (["profile", "examples/motors/srm-8-6.ron", "--strategy", "fastest", "--torque", "5"],
         lambda: vrdrive.profile("examples/motors/srm-8-6.ron", strategy="fastest", torque=5.0)),
        (["profile", "examples/motors/srm-8-6.ron", "--strategy", "speed-scheduled", "--torque", "5"],
         lambda: vrdrive.profile("examples/motors/srm-8-6.ron", strategy="speed-scheduled", torque=5.0)),
        (["info", "tests/data/quirks/srm-8-6-decreasing.ron"],
         lambda: vrdrive.load_motor("tests/data/quirks/srm-8-6-decreasing.ron")),
        (["info", "tests/data/quirks/README.md"], lambda: vrdrive.load_motor("tests/data/quirks/README.md")),
        (["identify", "--flux", "no.csv", "--teeth", "150", "--resistance", "1.5", "--method", "a"],
         lambda: vrdrive.identify(flux="no.csv", teeth=150, resistance=1.5, method="a")),
    ]
    for args, call in cases:
        code, _, err = vrd(*args)
        assert code != 0
        with pytest.raises(vrdrive.VrdError) as e:
            call()
        assert str(e.value) == vrd_message(err), args
        assert isinstance(e.value, ValueError)


def test_wrong_types_name_the_argument():
    with pytest.raises(TypeError, match="motor"):
        vrdrive.profile(3.0, torque=1.0)
    with pytest.raises(TypeError, match="torque"):
        vrdrive.profile("examples/motors/srm-8-6.ron", torque="nine")
    with pytest.raises(TypeError, match="path"):
        vrdrive.load_drive(None)
    with pytest.raises(TypeError, match="duration"):
        vrdrive.load_drive("examples/configs/rs1410-best.ron").simulate(duration="1 s")


def test_objects_pickle():
    m = vrdrive.load_motor("examples/motors/srm-8-6.ron")
    m2 = pickle.loads(pickle.dumps(m))
    assert m2.info() == m.info()
    d = vrdrive.load_drive("examples/configs/rs1410-best.ron")
    d2 = pickle.loads(pickle.dumps(d))
    assert without_seconds(d2.simulate(duration=0.002, trace=False)) == without_seconds(
        d.simulate(duration=0.002, trace=False))
    run = d.start(duration=0.01)
    run.advance(0.001)
    run.set_torque_command(120.0)
    run.step_period(7)
    r2 = pickle.loads(pickle.dumps(run))
    a, b = run.state(), r2.state()
    assert a["periods"] == b["periods"]
    np.testing.assert_array_equal(a["flux_wb"], b["flux_wb"])
    run.advance(0.001)
    r2.advance(0.001)
    np.testing.assert_array_equal(run.state()["current_a"], r2.state()["current_a"])


def test_long_runs_release_the_interpreter():
    d = vrdrive.load_drive("examples/configs/rs1410-best.ron")
    done = threading.Event()

    def work():
        d.simulate(duration=0.05, trace=False)
        done.set()

    t = threading.Thread(target=work)
    counted = 0
    t.start()
    while not done.is_set():
        counted += 1
    t.join()
    # With the interpreter held through the run this loop could not turn while it lasts (a few
    # tens of ms, at least a million turns of this loop when free).
    assert counted > 10_000, counted


def test_cached_build_follows_its_files(vrd, tmp_path):
    """simulate_file keeps built drives per process; a changed motor file is built anew."""
    import shutil

    shutil.copy("crates/vr-rs1410/rs1410.ron", tmp_path / "m.ron")
    text = open("examples/configs/rs1410-best.ron").read().replace('File("../../crates/vr-rs1410/rs1410.ron")',
                                                                    'File("m.ron")')
    (tmp_path / "d.ron").write_text(text)
    path = str(tmp_path / "d.ron")
    a = vrdrive._vrdrive.simulate_file(path, duration=0.002)
    motor = (tmp_path / "m.ron").read_text()
    (tmp_path / "m.ron").write_text(motor.replace("resistance_ohm: 1.5", "resistance_ohm: 2.5"))
    b = vrdrive._vrdrive.simulate_file(path, duration=0.002)
    code, want, err = vrd("simulate", path, "--duration", "0.002", "--json")
    assert code == 0, err
    assert without_seconds(b) == without_seconds(want)
    assert b["copper_loss_w"] > 1.5 * a["copper_loss_w"]


def test_a_panic_inside_rust_is_a_vrd_error():
    with pytest.raises(vrdrive.VrdError, match="internal error .*a deliberate panic"):
        vrdrive._vrdrive._panic_inside_rust()
    assert vrdrive.load_motor("crates/vr-rs1410/rs1410.ron").phases == 3  # and Python goes on


@pytest.mark.parametrize("path", ["examples/configs/rs1410-best.ron", "examples/configs/rs1410-best-mismatch.ron"])
def test_check_equals_vrd_check(path, vrd):
    code, want, err = vrd("check", path, "--json")
    assert code == 0, err
    assert vrdrive.load_drive(path).check() == want

"""The FMUs of `vrd fmu` in fmpy (issue 24; run by .ci/run, docs/fmu.md).

usage: python fmpy_check.py VRD LIB OUTDIR   (from the repository root)

- validate_fmu is clean for drive FMUs and motor FMUs, FMI 3.0 and FMI 2.0 (`vrd fmu --fmi-version 2`);
- the drive FMU, 3.0 and 2.0, equals `vrd simulate` at the communication points (whole controller
  periods) on the RS-1410 best drive and the 8/6 flux-map drive: flux_j and torque to 1e-6 of their
  largest magnitude; the 2.0 FMU equals the 3.0 FMU; fmpy.simulate_fmu runs both;
- before initialization the FMU answers the start values its model description declares; a fixed
  initial_position set in initialization mode starts the rotor there (x = x0 + w t on a held speed);
- a torque-command step between communication points reaches the drive at the next period;
- a tunable bus_voltage lowered between communication points (3.0 and 2.0) bounds the very next
  period's phase voltages, the saturated phases at exactly the new bus; until then the run is the
  unstepped one;
- the plant FMU under constant voltage on a locked rotor: d flux/dt = v - r i (integrated by the
  trapezoid rule over the outputs) and energy (the input energy minus copper loss equals the stored
  magnetic energy the model reports);
- bad input: a NaN input or tunable, a negative bus or inertia, a zero max_step, a fixed parameter
  changed after initialization make doStep fail (fmi3Error, fmi2Error) with a log message, the host
  goes on; a drive file with a velocity loop is refused naming torque_command.
"""
import csv
import json
import math
import os
import re
import resource
import subprocess
import sys
import time

from fmpy.validation import validate_fmu
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

VRD, LIB, OUT = sys.argv[1], sys.argv[2], sys.argv[3]
os.makedirs(OUT, exist_ok=True)
failures = []


def child_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        failures.append(what)


def make_fmu(src, name, *extra):
    out = os.path.join(OUT, name)
    subprocess.run([VRD, "fmu", src, "--out", out, "--lib", LIB, *extra], check=True)
    return out


class Unit:
    """An FMU in fmpy, FMI 3.0 or 2.0 by its model description."""

    def __init__(self, path, params=None):
        self.md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.dir = extract(path)
        self.v2 = self.md.fmiVersion == "2.0"
        cls = FMU2Slave if self.v2 else FMU3Slave
        self.s = cls(guid=self.md.guid, unzipDirectory=self.dir,
                     modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="check")
        self.s.instantiate()
        if self.v2:
            self.s.setupExperiment(startTime=0.0)
            self.s.enterInitializationMode()
        else:
            self.s.enterInitializationMode(startTime=0.0)
        # What the FMU answers before initialization: the declared start values.
        self.starts = {n: self.get(n)[0] for n in ("bus_voltage", "torque_command", "speed", "load_torque",
                                                   "extra_inertia", "initial_position") if n in self.vr}
        for k, v in (params or {}).items():
            self.set(k, v)
        self.s.exitInitializationMode()
        self.t = 0.0

    def set(self, name, value):
        if self.v2:
            self.s.setReal([self.vr[name]], [float(value)])
        else:
            self.s.setFloat64([self.vr[name]], [float(value)])

    def get(self, *names):
        vrs = [self.vr[n] for n in names]
        return list(self.s.getReal(vrs)) if self.v2 else list(self.s.getFloat64(vrs, len(names)))

    def step(self, h):
        self.s.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def close(self):
        self.s.terminate()
        self.s.freeInstance()


def n_phases(md):
    return sum(1 for v in md.modelVariables if v.name.startswith("flux_"))


def period_of(md):
    return float(md.defaultExperiment.stepSize)


# --- validation -----------------------------------------------------------------------------------
drives = {"rs1410": "examples/configs/rs1410-best.ron", "srm86": "examples/configs/srm-8-6-deadbeat.ron"}
# The best drive on a free load (speed an output, load_torque an input), the motor path made absolute.
free = open(drives["rs1410"]).read()
free = free.replace('File("../../crates/vr-rs1410/rs1410.ron")', 'File("%s")' % os.path.abspath("crates/vr-rs1410/rs1410.ron"))
free = free.replace("load: ConstantSpeed(speed: 3.141592653589793)", "load: Inertia(extra_inertia: 0.05, torque: Constant(100.0))")
assert "Inertia" in free
drives["rs1410free"] = os.path.join(OUT, "rs1410-free.ron")
with open(drives["rs1410free"], "w") as f:
    f.write(free)
fmus = {k: make_fmu(v, f"{k}-drive.fmu") for k, v in drives.items()}
fmus["motor86"] = make_fmu("examples/motors/srm-8-6.ron", "srm86-motor.fmu", "--speed-input")
fmus["motor64"] = make_fmu("examples/motors/srm-6-4.ron", "srm64-motor.fmu")
# FMI 2.0: the same library, another model description.
for k, v in drives.items():
    fmus[k + "-2"] = make_fmu(v, f"{k}-drive-fmi2.fmu", "--fmi-version", "2")
fmus["motor86-2"] = make_fmu("examples/motors/srm-8-6.ron", "srm86-motor-fmi2.fmu", "--speed-input", "--fmi-version", "2")
for k, f in fmus.items():
    problems = validate_fmu(f)
    version = read_model_description(f).fmiVersion
    check(problems == [], f"validate_fmu {k} (FMI {version}): {problems}")
for k in ("rs1410", "rs1410-2"):
    md = read_model_description(fmus[k])
    tun = sorted(v.name for v in md.modelVariables if v.causality == "parameter" and v.variability == "tunable")
    check(tun == ["bus_voltage"], f"{k}: tunable parameters {tun}")
    fixed = [v.name for v in md.modelVariables if v.causality == "parameter" and v.variability == "fixed"]
    check(fixed == ["initial_position"], f"{k}: fixed parameters {fixed}")
md = read_model_description(fmus["rs1410free"])
tun = sorted(v.name for v in md.modelVariables if v.causality == "parameter" and v.variability == "tunable")
check(tun == ["bus_voltage", "extra_inertia"], f"rs1410free: tunable parameters {tun}")
# Before initialization the FMU answers the start values its model description declares.
for k in ("rs1410", "rs1410-2", "rs1410free", "rs1410free-2", "motor86", "motor86-2"):
    u = Unit(fmus[k])
    declared = {v.name: float(v.start) for v in u.md.modelVariables if v.name in u.starts and v.start is not None}
    answered = {n: u.starts[n] for n in declared}
    check(answered == declared and len(declared) >= 2, f"{k}: start values before initialization {answered}")
    u.close()
# initial_position, a fixed parameter set in initialization mode, without rebuilding: on the held
# speed the rotor is at x0 + w t.
for k in ("rs1410", "rs1410-2"):
    u = Unit(fmus[k], {"initial_position": 0.1})
    per = period_of(u.md)
    w = u.get("speed")[0]
    for _ in range(10):
        u.step(per)
    x = u.get("position")[0]
    check(abs(x - (0.1 + w * 10 * per)) <= 1e-12, f"{k}: from initial_position 0.1 the rotor is at {x:.12f} = 0.1 + w t")
    u.close()
# fmpy's own driver runs the default experiment's step over a short stop time, both versions.
for k in ("srm86", "srm86-2"):
    per = float(read_model_description(fmus[k]).defaultExperiment.stepSize)
    res = simulate_fmu(fmus[k], stop_time=20 * per, output_interval=per, output=["torque", "flux_0"])
    check(len(res) >= 20 and all(math.isfinite(r["torque"]) for r in res) and max(abs(r["torque"]) for r in res) > 0,
          f"fmpy.simulate_fmu {k}: {len(res)} rows, torque {res[-1]['torque']:.4f}")

# --- the drive FMU equals `vrd simulate` ------------------------------------------------------------
fmu_values = {}
for k, src in list(drives.items()) + [(k + "-2", v) for k, v in drives.items()]:
    duration = 0.01
    trace = os.path.join(OUT, f"{k}-trace.csv")
    subprocess.run([VRD, "simulate", src, "--duration", str(duration), "--csv", trace], check=True,
                   stdout=subprocess.DEVNULL)
    with open(trace) as f:
        rows = list(csv.DictReader(f))
    # Times are CPU seconds (user and system), which a loaded machine disturbs less than wall time:
    # `vrd simulate`'s process against the FMU's instantiation and doStep calls in this process.
    c0 = child_cpu()
    sim_json = subprocess.run([VRD, "simulate", src, "--duration", str(duration), "--json"], check=True,
                              capture_output=True, text=True).stdout
    t_sim = child_cpu() - c0
    t_run = json.loads(sim_json)["seconds"]  # the run alone (wall), the design excluded
    t0 = time.process_time()
    u = Unit(fmus[k])  # loads the files and designs the profiles, as `vrd simulate` does
    t_init = time.process_time() - t0
    p, per = n_phases(u.md), period_of(u.md)
    every = 5  # communication step: 5 controller periods
    # The rows at whole controller periods (the trace has every integration step).
    by_time = {round(float(r["time_s"]) / per): r for r in rows
               if abs(float(r["time_s"]) / per - round(float(r["time_s"]) / per)) < 1e-6}
    names = [f"flux_{j}" for j in range(p)] + ["torque"]
    if k.startswith("rs1410free"):
        names.append("speed")
        check([v.causality for v in u.md.modelVariables if v.name == "speed"] == ["output"], "free load: speed is an output")
        check("load_torque" in u.vr, "free load: load_torque is an input")
    tcol = {"speed": "velocity"}
    worst = {n: 0.0 for n in names}
    scale = {n: max(abs(float(r[tcol.get(n, n)])) for r in rows) for n in names}
    steps = round(duration / per / every)
    t_steps = 0.0
    compared = 0
    fmu_values[k] = []
    for i in range(steps):
        t0 = time.process_time()
        u.step(every * per)
        t_steps += time.process_time() - t0
        k_period = (i + 1) * every
        fmu_values[k].append(u.get(*names))
        if k_period not in by_time:
            continue
        r = by_time[k_period]
        vals = u.get(*names)
        for n, v in zip(names, vals):
            worst[n] = max(worst[n], abs(v - float(r[tcol.get(n, n)])) / scale[n])
        compared += 1
    t_fmu = t_steps + t_init
    u.close()
    check(compared >= steps - 1, f"{k}: {compared} communication points found in the trace")
    for n in names:
        check(worst[n] <= 1e-6, f"{k}: {n} FMU vs vrd simulate, worst {worst[n]:.2e} of its largest magnitude")
    print(f"     {k}: {duration} s of drive, CPU: FMU {t_fmu:.3f} s (instantiation {t_init:.3f} s, {steps} doSteps "
          f"{t_steps:.3f} s), vrd simulate --json {t_sim:.3f} s (the process): ratio {t_fmu / t_sim:.2f}; "
          f"the doSteps against the run's own seconds {t_run:.3f} s: ratio {t_steps / max(t_run, 1e-9):.2f}")
for k in drives:
    if k + "-2" in fmu_values:
        check(fmu_values[k] == fmu_values[k + "-2"], f"{k}: the FMI 2.0 FMU gives the FMI 3.0 FMU's values to the last bit")

# --- a torque-command step reaches the drive at the next period ----------------------------------
u_a, u_b = Unit(fmus["rs1410"]), Unit(fmus["rs1410"])
per = period_of(u_a.md)
c0 = u_a.get("torque")  # nothing yet; the command from the file:
c_file = [v for v in u_a.md.modelVariables if v.name == "torque_command"][0].start
c1 = 0.5 * float(c_file)
for u in (u_a, u_b):
    u.step(200 * per)
u_b.set("torque_command", c1)
same_now = u_a.get("torque", "flux_0") == u_b.get("torque", "flux_0")
for u in (u_a, u_b):
    u.step(per)
diff_next = abs(u_a.get("flux_0")[0] - u_b.get("flux_0")[0]) + abs(u_a.get("flux_1")[0] - u_b.get("flux_1")[0])
tq = []
for i in range(200):
    u_b.step(per)
    tq.append(u_b.get("torque")[0])
check(same_now, "torque step: the two runs agree up to the communication point of the step")
check(diff_next > 0.0, f"torque step: the flux differs one period later ({diff_next:.3e} Wb)")
mean_after = sum(tq[100:]) / len(tq[100:])
check(abs(mean_after - c1) < 0.05 * abs(float(c_file)), f"torque step: torque settles at the new command {c1} ({mean_after:.3f})")
u_b.set("torque_command", float("nan"))
try:
    u_b.step(per)
    check(False, "a NaN torque_command is refused")
except Exception as e:  # fmpy raises on fmi3Error
    check("Error" in type(e).__name__ or "rror" in str(e), f"a NaN torque_command is refused: {e}")
u_a.close()

# --- a tunable bus voltage lowered between communication points: the next period ------------------
for k in ("rs1410", "rs1410-2"):
    u_a, u_b = Unit(fmus[k]), Unit(fmus[k])
    per = period_of(u_a.md)
    p = n_phases(u_a.md)
    volts = [f"voltage_{j}" for j in range(p)]
    vmax = 0.0
    for i in range(200):
        for u in (u_a, u_b):
            u.step(per)
        vmax = max(vmax, max(abs(v) for v in u_a.get(*volts)))
    same = u_a.get("torque", "flux_0", *volts) == u_b.get("torque", "flux_0", *volts)
    low = 0.25 * vmax
    u_b.set("bus_voltage", low)
    for u in (u_a, u_b):
        u.step(per)
    va, vb = u_a.get(*volts), u_b.get(*volts)
    check(same and max(abs(v) for v in va) > 1.01 * low,
          f"{k} bus step: equal runs until the step; unstepped, the next period applies {max(map(abs, va)):.3f} V > {low:.3f} V")
    check(max(abs(v) for v in vb) <= low * (1 + 1e-12) and any(abs(abs(v) - low) <= 1e-9 * low for v in vb),
          f"{k} bus step: the next period applies at most the new bus {low:.3f} V, a saturated phase exactly it: {vb}")
    check(u_b.get("bus_voltage")[0] == low, f"{k} bus step: bus_voltage reads back")
    for what, name, value in [("a NaN bus_voltage", "bus_voltage", float("nan")),
                              ("a negative bus_voltage", "bus_voltage", -5.0),
                              ("a changed fixed initial_position", "initial_position", 0.1)]:
        u = Unit(fmus[k])
        u.step(per)
        try:
            u.set(name, value)
            u.step(per)
            check(False, f"{k}: {what} in a step is refused")
        except Exception as e:  # fmpy raises on fmi3Error / fmi2Error
            check(True, f"{k}: {what} in a step is refused: {e}")
        u.close()
    u_a.close()
    u_b.close()
for k in ("rs1410free",):
    u = Unit(fmus[k])
    u.step(period_of(u.md))
    u.set("extra_inertia", 0.1)
    u.step(period_of(u.md))
    try:
        u.set("extra_inertia", -1.0)
        u.step(period_of(u.md))
        check(False, f"{k}: a negative extra_inertia is refused")
    except Exception as e:
        check(True, f"{k}: a negative extra_inertia is refused: {e}")
u = Unit(fmus["motor64"])
u.step(1e-5)
u.set("max_step", 0.0)
try:
    u.step(1e-5)
    check(False, "a zero max_step is refused")
except Exception as e:
    check(True, f"a zero max_step is refused: {e}")

# --- the plant on a locked rotor --------------------------------------------------------------------
text = open("examples/motors/srm-8-6.ron").read()
r_ohm = float(re.search(r"resistance_ohm:\s*([0-9.eE+-]+)", text).group(1))
for kind in ("motor86", "motor86-2"):
    u = Unit(fmus[kind], {"initial_position": 0.2})
    p = n_phases(u.md)
    u.set("speed", 0.0)
    v0 = 5.0
    u.set("voltage_0", v0)
    h, n = 1e-5, 2000
    names = [f"flux_{j}" for j in range(p)] + [f"current_{j}" for j in range(p)] + ["magnetic_energy", "position"]
    hist = [u.get(*names)]
    for _ in range(n):
        u.step(h)
        hist.append(u.get(*names))
    flux0 = [x[0] for x in hist]
    cur0 = [x[p] for x in hist]
    w = [x[2 * p] for x in hist]
    trap = sum(0.5 * h * ((v0 - r_ohm * cur0[i]) + (v0 - r_ohm * cur0[i + 1])) for i in range(n))
    check(abs((flux0[-1] - flux0[0]) - trap) <= 1e-4 * abs(flux0[-1]),
          f"{kind} locked rotor: flux {flux0[-1]:.6f} Wb vs the integral of v - r i {trap:.6f} Wb")
    e_in = sum(0.5 * h * ((v0 - r_ohm * cur0[i]) * cur0[i] + (v0 - r_ohm * cur0[i + 1]) * cur0[i + 1]) for i in range(n))
    check(abs(e_in - (w[-1] - w[0])) <= 1e-3 * abs(w[-1]),
          f"{kind} locked rotor: energy in minus copper loss {e_in:.6f} J vs stored magnetic energy {w[-1] - w[0]:.6f} J")
    others = max(abs(x[j]) for x in hist for j in range(1, p))
    check(others == 0.0, f"{kind} locked rotor: the other phases stay at zero flux ({others})")
    check(all(x[-1] == 0.2 for x in hist), f"{kind} locked rotor: the position stays at initial_position")
    check(all(b > a for a, b in zip(cur0, cur0[1:])) and cur0[-1] < v0 / r_ohm,
          f"{kind} locked rotor: the current rises toward v/r ({cur0[-1]:.3f} A, v/r = {v0 / r_ohm} A)")
    u.close()

# --- out-of-range and non-finite inputs: fmi3Error, the host goes on ------------------------------
for what, kind, params in [("a negative bus_voltage", "rs1410", {"bus_voltage": -1.0}),
                           ("a NaN initial_position", "motor86", {"initial_position": float("nan")}),
                           ("FMI 2.0: a negative bus_voltage", "rs1410-2", {"bus_voltage": -1.0}),
                           ("FMI 2.0: a NaN initial_position", "motor86-2", {"initial_position": float("nan")})]:
    try:
        Unit(fmus[kind], params)
        check(False, f"{what} is refused at the end of initialization")
    except Exception as e:
        check(True, f"{what} is refused at the end of initialization: {e}")
u = Unit(fmus["motor64"])
u.set("voltage_1", float("inf"))
try:
    u.step(1e-5)
    check(False, "an infinite voltage_1 is refused")
except Exception as e:
    check(True, f"an infinite voltage_1 is refused: {e}")

# --- a file that cannot become an FMU --------------------------------------------------------------
bad = subprocess.run([VRD, "fmu", "examples/configs/rs1410-velocity-step.ron", "--out", os.path.join(OUT, "bad.fmu"),
                      "--lib", LIB], capture_output=True, text=True)
check(bad.returncode != 0 and "torque_command" in bad.stderr and not os.path.exists(os.path.join(OUT, "bad.fmu")),
      f"a velocity-loop drive is refused naming torque_command: {bad.stderr.strip()}")

if failures:
    print(f"{len(failures)} failed")
    sys.exit(1)
print("fmu: all checks passed")

"""The FMU's speed against `vrd simulate` (issue 24's closing figure; not run by CI).

usage: python fmu_speed.py VRD DRIVE.ron DURATION_S FMU...   (FMUs of DRIVE.ron, FMI 3.0 or 2.0)

CPU seconds of the FMU's doStep calls (5 controller periods each) over DURATION_S of drive, against
the CPU seconds of `vrd simulate`'s run alone: its process at DURATION_S less its process at one
period (the loading and the profile design are the same in both). CPU time, not wall time: the
machine may be loaded.
"""
import resource, subprocess, sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
VRD, src, dur, fmus = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4:]
def child_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN); return r.ru_utime + r.ru_stime
def sim_cpu(d):
    c0 = child_cpu(); subprocess.run([VRD, "simulate", src, "--duration", str(d), "--json"], check=True, capture_output=True); return child_cpu() - c0
md = read_model_description(fmus[0]); per = float(md.defaultExperiment.stepSize)
run = sim_cpu(dur) - sim_cpu(per)
for fmu in fmus:
    md = read_model_description(fmu)
    cls = FMU2Slave if md.fmiVersion == "2.0" else FMU3Slave
    s = cls(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier="vr_fmu", instanceName="r")
    s.instantiate()
    if md.fmiVersion == "2.0": s.setupExperiment(startTime=0.0)
    s.enterInitializationMode(); s.exitInitializationMode()
    n = round(dur / per / 5)
    c0 = time.process_time()
    for k in range(n):
        s.doStep(currentCommunicationPoint=k * 5 * per, communicationStepSize=5 * per)
    steps = time.process_time() - c0
    print(f"{src} FMI {md.fmiVersion}: {dur} s of drive in {n} doSteps: {steps:.3f} s CPU; vrd simulate's run {run:.3f} s CPU; ratio {steps / run:.2f}")

#!/usr/bin/env python3
"""Issue 19's table: per motor, torque fraction and speed, each strategy's back-EMF peak, bus peak,
loss and time (vrd profile --compare --json, and --strategy min-bus-voltage), 360 samples, 298 V bus.
Usage: python3 benches/issue19_table.py [VRD [MOTOR.ron ...]] (defaults: ./target/release/vrd, the
shipped 8/6 and its noisy-current table); prints a Markdown table. Times are the designs' own `seconds` as vrd reports them."""
import json, subprocess, sys, time, re
vrd = sys.argv[1] if len(sys.argv) > 1 else "./target/release/vrd"
motors = sys.argv[2:] or ["examples/motors/srm-8-6.ron", "tests/data/quirks/srm-8-6-noisy-current.ron"]
def run(args):
    t = time.time()
    p = subprocess.run([vrd] + args, capture_output=True, text=True)
    cpu = None
    return p, time.time() - t
def top(m):
    out = subprocess.run([vrd, "info", m], capture_output=True, text=True).stdout
    return float(re.search(r"max ripple-free torque\s+([0-9.]+)", out).group(1))
def fig(p):
    if p is None: return "-"
    v = p.get("peak_voltage_v"); b = p.get("peak_bus_voltage_v")
    f = lambda x: "unbounded" if x is None else f"{x:.1f}"
    return f"{f(v)} / {f(b)} V, {p['mean_copper_loss_w']:.1f} W, {p.get('seconds', float('nan')):.2f} s" + (f" ({len(p.get('warnings') or p.get('notes'))} note)" if (p.get('warnings') or p.get('notes')) else "")
print("| motor, T, w (rad/s) | min-voltage | min-bus-voltage | speed-scheduled (298 V) | best classic |")
print("|---|---|---|---|---|")
for m in motors:
    T = top(m)
    for frac in (0.5, 0.9):
        t = round(frac * T, 3)
        for w in (7.854, 78.54, 157.08):
            p, _ = run(["profile", m, "--torque", str(t), "--speed", str(w), "--bus-voltage", "298", "--samples", "360", "--compare", "--json"])
            d = json.loads(p.stdout) if p.returncode == 0 else {"profiles": [], "refused": [{"error": p.stderr.strip()}]}
            by = {q["strategy"]: q for q in d["profiles"]}
            q, _ = run(["profile", m, "--strategy", "min-bus-voltage", "--torque", str(t), "--speed", str(w), "--samples", "360", "--json"])
            mb = json.loads(q.stdout) if q.returncode == 0 else None
            if isinstance(mb, dict) and "profiles" in mb: mb = mb["profiles"][0]
            bc = next((v for k, v in by.items() if k.startswith("best fitting")), None)
            if bc is None:
                lb = next((v for k, v in by.items() if k.startswith("best back-EMF")), None)
                bc_s = "none fits" + (f"; least back-EMF {lb['strategy'][14:]} {fig(lb)}" if lb else "")
            else:
                bc_s = f"{bc['strategy'][13:]}: {fig(bc)}"
            ss = by.get("speed-scheduled")
            ss_s = fig(ss) if ss else "refused: " + "; ".join(r.get("error", "")[:80] for r in d.get("refused", []) if r.get("strategy") == "speed-scheduled")
            print(f"| {m.rsplit('/',1)[-1][:-4]}, {t} ({int(frac*100)} %), {w} | {fig(by.get('min-voltage'))} | {fig(mb) if mb else 'failed'} | {ss_s} | {bc_s} |", flush=True)

#!/usr/bin/env python3
"""Minimum peak voltage, eqs. (29)-(36), by sequential LP with SciPy/HiGHS: the baseline of
`cargo bench --bench versus_scipy`.

    min E  s.t.  2 |Phi(n+1) - Phi(n)| <= E        (periodic, n = 0..N-1)
                 0 <= Phi(n) <= Phi_max
                 sum_j h(x_{g + j N/P}) Phi_{g + j N/P}^2 = T   for every group g = 0..N/P-1

The same sequential LP as the Rust coarsest grid (crates/vr-control/src/design/voltage.rs), written
the way a SciPy user would: the torque linearized about the iterate, one `linprog(method="highs")`
per step on sparse matrices inside a box trust region, the LP's point projected back onto the exact
torque (each group's fluxes scaled), accepted if the true peak falls; the region doubles after a good
step, shrinks after a bad one; stop when the LP predicts < 1e-6 relative descent or the region is
below 1e-7 of the flux limit. Same smooth feasible start as the Rust side.

Usage: min_voltage_slp.py PROBLEM.json [--repeat K]
PROBLEM.json (written by the bench): {"h": [N values], "flux_limit_wb", "torque", "samples",
"phases", "period", "speed"}. Prints one JSON object: E (the optimal bound, flux units), the peak
voltage at the speed (central difference, as the Rust profile reports it), seconds (solve only,
after imports and data load: the fastest of K runs), lps (LP count), converged.
"""

import json
import sys
import time

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

INITIAL_TRUST = 0.1  # first trust-region half-width, fraction of the flux limit
MIN_TRUST = 1e-7  # stop below this fraction of the flux limit
TOLERANCE = 1e-6  # stop when the LP predicts less relative descent
MAX_ITERATIONS = 200


def peak_difference(phi):
    """max over n of |Phi(n+1) - Phi(n-1)| and 2 |Phi(n+1) - Phi(n)| (periodic): what the LP bounds."""
    nxt = np.roll(phi, -1)
    prv = np.roll(phi, 1)
    return max(np.max(np.abs(nxt - prv)), np.max(2.0 * np.abs(nxt - phi)))


def central_difference(phi):
    """max over n of |Phi(n+1) - Phi(n-1)| (periodic): the contract's peak-voltage figure."""
    return np.max(np.abs(np.roll(phi, -1) - np.roll(phi, 1)))


def project(phi, h, groups, torque, lim):
    """Scale each group's fluxes to deliver exactly `torque`, holding phases at the flux limit that
    give positive torque. Returns (phi, ok)."""
    phi = phi.copy()
    p = groups.shape[1]
    ok = True
    for idx in groups:
        f = phi[idx]
        hh = h[idx]
        for _ in range(p + 1):
            t = f * f * hh
            held_mask = (f >= lim) & (hh > 0.0)
            held = t[held_mask].sum()
            free = t[~held_mask].sum()
            with np.errstate(divide="ignore", invalid="ignore"):
                s2 = (torque - held) / free
            if not (np.isfinite(s2) and s2 > 0.0):
                break
            f = np.where(held_mask, f, f * np.sqrt(s2))
            clamped = f > lim
            f = np.minimum(f, lim)
            if not clamped.any():
                break
        phi[idx] = f
        if not abs(np.dot(f * f, hh) - torque) <= 1e-9 * abs(torque):
            ok = False
    return phi, ok


def next_trust(trust, ratio, lim):
    if ratio > 0.75:
        return min(2.0 * trust, lim)
    if ratio > 0.25:
        return trust
    return 0.25 * trust


def feasible_start(h, groups, torque, lim):
    """Phi^2 proportional to h - h_min + 5 % of the range, scaled to the torque in every group."""
    hmin, hmax = h.min(), h.max()
    phi = np.sqrt(h - hmin + 0.05 * (hmax - hmin))
    phi, ok = project(phi, h, groups, torque, lim)
    if not ok or np.any(phi > lim):
        # The Rust side falls back to the minimum-copper profile here; not needed for the bench's
        # problem (RS-1410 at 170 N·m), so refuse rather than guess.
        raise SystemExit("the smooth start is not feasible for this problem")
    return phi


def solve(h, torque, lim, p):
    n = h.size
    k = n // p
    groups = np.array([[g + j * k for j in range(p)] for g in range(k)])
    # The slope rows do not depend on the iterate: +-2 (Phi(n+1) - Phi(n)) - E <= 0, built once.
    rows = np.repeat(np.arange(2 * n), 3)
    cols = np.empty(6 * n, dtype=np.int64)
    vals = np.empty(6 * n)
    ks = np.arange(n)
    nxt = (ks + 1) % n
    for sign, off in ((1.0, 0), (-1.0, 3 * n)):
        cols[off : off + 3 * n : 3] = nxt
        cols[off + 1 : off + 3 * n : 3] = ks
        cols[off + 2 : off + 3 * n : 3] = n
        vals[off : off + 3 * n : 3] = 2.0 * sign
        vals[off + 1 : off + 3 * n : 3] = -2.0 * sign
        vals[off + 2 : off + 3 * n : 3] = -1.0
    a_ub = sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, n + 1))
    b_ub = np.zeros(2 * n)
    eq_rows = np.repeat(np.arange(k), p)
    eq_cols = groups.ravel()
    c = np.zeros(n + 1)
    c[n] = 1.0

    phi = feasible_start(h, groups, torque, lim)
    best = peak_difference(phi)
    trust = INITIAL_TRUST * lim
    lps = 0
    converged = False
    for _ in range(MAX_ITERATIONS):
        if trust < MIN_TRUST * lim:
            converged = True
            break
        # Torque (34b) linearized about phi: sum_j 2 h Phi_k Phi = T + sum_j h Phi_k^2.
        a_eq = sp.csr_matrix((2.0 * h[eq_cols] * phi[eq_cols], (eq_rows, eq_cols)), shape=(k, n + 1))
        b_eq = torque + (h * phi * phi)[groups].sum(axis=1)
        bounds = np.empty((n + 1, 2))
        bounds[:n, 0] = np.maximum(phi - trust, 0.0)
        bounds[:n, 1] = np.minimum(phi + trust, lim)
        bounds[n] = (0.0, np.inf)
        res = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
        lps += 1
        if res.status != 0:
            raise SystemExit(f"HiGHS: {res.message}")
        x = res.x
        predicted = best - x[n]
        if predicted <= TOLERANCE * best:
            converged = True
            break
        cand, ok = project(np.clip(x[:n], 0.0, lim), h, groups, torque, lim)
        if not ok:
            trust *= 0.25
            continue
        e = peak_difference(cand)
        ratio = (best - e) / predicted
        if ratio > 0.0:
            phi, best = cand, e
        trust = next_trust(trust, ratio, lim)
    return phi, best, lps, converged


def main():
    args = sys.argv[1:]
    if not args:
        raise SystemExit(__doc__)
    repeat = 1
    if "--repeat" in args:
        i = args.index("--repeat")
        repeat = int(args[i + 1])
        del args[i : i + 2]
    with open(args[0]) as f:
        d = json.load(f)
    h = np.asarray(d["h"], dtype=float)
    n, p = int(d["samples"]), int(d["phases"])
    assert h.size == n and n % p == 0
    lim, torque, period, speed = float(d["flux_limit_wb"]), float(d["torque"]), float(d["period"]), float(d["speed"])

    times = []
    for _ in range(max(repeat, 1)):
        t0 = time.perf_counter()
        phi, best, lps, converged = solve(h, torque, lim, p)
        times.append(time.perf_counter() - t0)
    spacing = period / n
    print(
        json.dumps(
            {
                "e": best,
                "peak_voltage_v": speed * central_difference(phi) / (2.0 * spacing),
                "seconds": min(times),
                "seconds_all": times,
                "lps": lps,
                "converged": converged,
                "min_flux_wb": float(phi.min()),
                "max_flux_wb": float(phi.max()),
            }
        )
    )


if __name__ == "__main__":
    main()

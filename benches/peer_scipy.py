#!/usr/bin/env python3
"""SciPy peer of dogsync's numerical engagement model (thesis eq 30-45, sigmoid sgn (58)).

The same equations as src/physics/reference.rs (the thesis formulation): state
[w1, w2, theta1-theta2 (after t1), x = s - s1, s', p]; free fly until t1 (dog at constant v1, no
contact), then the contact spring-damper F_f = max(0, k x + d x') while x > 0, face friction
T_f = mu r F_f / sin(alpha), brake c_csb max(p - p_amb, 0), loss a + b i_ma |w1|, isothermal chamber
with orifice flows. Integrated with scipy.integrate.solve_ivp(method="LSODA").

Reads {"params": {...}, "cases": [...], "repeat": N, "rtol": r, "atol": a} as JSON on stdin (all
derived constants come from dogsync, so both sides use identical numbers) and prints
{"results": [{"P": ..., "median_s": ..., "nfev": ...}, ...]} on stdout.
"""
import json
import math
import statistics
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp


def make_rhs(pp, c, contact):
    sig = pp["sigma"]
    kf, df, m2, fact = pp["k_f"], pp["d_f"], pp["m2"], pp["f_act"]
    arm = pp["arm"]
    j1, j2, i_ma = c["j1"], c["j2"], c["i_ma"]
    a, b, cb = c["a"], c["b"], c["cb"]
    pamb, psup = pp["p_amb"], pp["p_sup"]
    kap, rg, tsup, vcsb = pp["kappa"], pp["r_gas"], pp["t_sup"], pp["v_csb"]
    aload, aexh = pp["a_load"], pp["a_exh"]
    u = c["u"]
    picrit = (2.0 / (kap + 1.0)) ** (kap / (kap - 1.0))
    cpsi = 2.0 * kap / ((kap - 1.0) * rg * tsup)

    def psi(pi):
        pi = min(max(pi, picrit), 1.0)
        v = pi ** (2.0 / kap) - pi ** ((kap + 1.0) / kap)
        return math.sqrt(cpsi * max(v, 0.0))

    def sgn(x):
        z = -sig * x
        if z > 700.0:
            return -1.0
        return 2.0 / (1.0 + math.exp(z)) - 1.0

    def rhs(t, y):
        w1, w2, th, x, v, p = y
        ff = max(0.0, kf * x + df * v) if (contact and x > 0.0) else 0.0
        dw = w1 - w2
        tf = arm * ff
        tcsb = cb * max(p - pamb, 0.0)
        tloss = a + b * i_ma * abs(w1)
        sd = sgn(dw)
        s1 = sgn(w1)
        mload = aload * psup * psi(p / psup)
        mexh = -aexh * p * psi(pamb / p) if p > 0.0 else 0.0
        md = u * mload + (1.0 - u) * mexh
        return [
            (-sd * tf - s1 * i_ma * (tcsb + tloss)) / j1,
            sd * tf / j2,
            dw if contact else 0.0,
            v,
            (fact - ff) / m2 if contact else 0.0,
            rg * tsup / vcsb * md,
        ]

    return rhs


def engage(pp, c, rtol, atol):
    t1, t_end = c["t1"], c["t_end"]
    v1 = pp["v1"]
    y0 = [c["w2"] + c["dw0"], c["w2"], 0.0, -v1 * t1, v1, c["p0"]]
    nfev = 0
    scale = np.array([1.0, 1.0, 1e-3, 1e-5, 1e-1, 1e8])
    at = atol * scale
    if t1 > 0.0:
        s = solve_ivp(make_rhs(pp, c, False), (0.0, t1), y0, method="LSODA", rtol=rtol, atol=at)
        nfev += s.nfev
        y0 = list(s.y[:, -1])
        y0[3] = 0.0
    s = solve_ivp(make_rhs(pp, c, True), (max(t1, 0.0), t_end), y0, method="LSODA",
                  rtol=rtol, atol=at, first_step=1e-8)
    nfev += s.nfev
    th = s.y[2]
    dphi = float(th.max() - min(th.min(), 0.0)) if th.size else 0.0
    p = min(1.0, pp["p_min"] + pp["z"] * dphi / (2.0 * math.pi))
    return p, nfev


def main():
    req = json.load(sys.stdin)
    pp = req["params"]
    rtol, atol = req.get("rtol", 1e-6), req.get("atol", 1e-9)
    repeat = req.get("repeat", 5)
    out = []
    for c in req["cases"]:
        times = []
        p = nfev = None
        for _ in range(repeat):
            t0 = time.perf_counter()
            p, nfev = engage(pp, c, rtol, atol)
            times.append(time.perf_counter() - t0)
        out.append({"P": p, "median_s": statistics.median(times), "min_s": min(times), "nfev": nfev})
    json.dump({"results": out, "rtol": rtol, "atol": atol}, sys.stdout)
    print()


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Independent re-computation of `dogsync stats` (Tables 9-11 against eq 24 and eq 30-45) under the
readings of the thesis' method listed in docs/physics-validation.md (class mean, quadrature, clip,
confidence level, where the loss torque acts).

Written separately from the Rust code: closed-form analytical P; the numerical model as an explicit
time-stepping of the face-friction slip phase after the impact (impulse m2 v1 through the face friction
arm, then constant face friction, loss torque i_ma (a + b i_ma w1) on the gear wheel), which is all that
matters at w2 = 0 with no brake. Its default row agrees with `dogsync stats` to 4 decimals per class.
Run: python3 tests/stats_hypotheses.py  (numpy only; about a minute)."""
import math
import os
import numpy as np

mu, rf, alpha, F, Phi, m2, v1, z = 0.1, 0.0473, 0.9599, 2200.0, 0.04014, 5.0, 0.1, 31
Jcl, Jcs, Jis, J2B = 0.1, 0.1936, 0.0182, 0.4
ISP = 0.95
IMA = {1: 2.842, 3: 1.7144, 5: 1.0526}
A_NM, B_NMS = 5.4668, 0.0835
ARM = mu * rf / math.sin(alpha)
PMIN = z * Phi / 2 / math.pi


def j1(g):
    return (Jcl + Jis) * (ISP * IMA[g]) ** 2 + Jcs * IMA[g] ** 2


def kf(g, j2=J2B):
    return ARM * (j1(g) + j2) / (j1(g) * j2)


def p_ana(g, dw, j2=J2B):
    k = kf(g, j2)
    d2 = np.maximum(0, np.abs(dw) - k * m2 * v1)
    return np.minimum(1, PMIN + z * d2 ** 2 / (2 * k * F) / (2 * math.pi))


def p_num(g, dw, j2=J2B, loss_on="J1", scale=1.0, a=A_NM, b=B_NMS, ima_pow=1, dt=2e-5):
    dw = np.atleast_1d(np.asarray(dw, float))
    jw, im = j1(g), IMA[g]
    k = kf(g, j2)
    alive = np.abs(dw) - k * m2 * v1 > 0
    imp = ARM * m2 * v1  # impulse of face friction during the (over-damped) impact
    w1 = np.where(alive, dw - imp / jw, 0.0)
    w2 = np.where(alive, imp / j2, 0.0)
    th = np.zeros_like(dw)
    jl = jw if loss_on == "J1" else jw + j2
    tf = ARM * F
    for _ in range(int(0.4 / dt)):
        alive &= (w1 - w2) > 0
        if not alive.any():
            break
        tl = scale * im ** ima_pow * (a + b * im * np.maximum(w1, 0)) * (w1 > 0)
        w1n = w1 - dt * (tf / jw + tl / jl)
        w2n = w2 + dt * tf / j2
        th = np.where(alive, th + dt * 0.5 * ((w1 - w2) + (w1n - w2n)).clip(0), th)
        w1 = np.where(alive, w1n, w1)
        w2 = np.where(alive, w2n, w2)
    return np.minimum(1, PMIN + z * th / (2 * math.pi))


def p_num_t0(g, dw, **kw):
    """Class variable read as the mismatch at t0 (dog starts): 0.1 s free fly with the loss first."""
    w = np.atleast_1d(np.asarray(dw, float)).copy()
    im = IMA[g]
    for _ in range(1000):
        w = np.maximum(0, w - 1e-4 * im * (A_NM + B_NMS * im * w) / j1(g))
    return p_num(g, w, **kw)


HERE = os.path.dirname(os.path.abspath(__file__))
CLASSES = []
for line in open(os.path.join(HERE, "..", "data", "engagement_statistics.csv")):
    if line[0].isdigit():
        f = line.strip().split(",")
        CLASSES.append((int(f[0]), float(f[1]), float(f[2]), int(f[3]), int(f[4])))


def loglik(p, n, k, clip):
    e = 0.5 / n if clip == "half" else clip
    p = min(max(p, e), 1 - e)
    return (k * math.log(p) if k else 0.0) + ((n - k) * math.log(1 - p) if n - k else 0.0)


def xs_of(lo, hi, mean):
    kind, n = mean
    if kind == "uniform":  # midpoint rule
        return lo + (np.arange(n) + 0.5) * (hi - lo) / n
    if kind == "midpoint":
        return np.array([0.5 * (lo + hi)])
    if kind == "linspace":  # n points including both class limits
        return np.linspace(lo, hi, n)
    if kind == "grid":  # the thesis' map grid 0:0.03:12, points in [lo, hi)
        gr = np.arange(0, 401) * 0.03
        sel = gr[(gr >= lo) & (gr < hi)]
        return sel if len(sel) else np.array([0.5 * (lo + hi)])
    raise ValueError(kind)


def run(label, fa=p_ana, fn=p_num, mean=("uniform", 200), delta=0.9, clip="half"):
    out_a, out_n, gains = 0, 0, {1: 0.0, 3: 0.0, 5: 0.0}
    for g, lo, hi, n, k in CLASSES:
        xs = xs_of(lo, hi, mean)
        pa, pn = float(np.mean(fa(g, xs))), float(np.mean(fn(g, xs)))
        f, e = k / n, 1 / math.sqrt(4 * n * (1 - delta))
        out_a += abs(pa - f) > e
        out_n += abs(pn - f) > e
        gains[g] += loglik(pn, n, k, clip) - loglik(pa, n, k, clip)
    gs = [gains[g] for g in (1, 3, 5)]
    print(f"| {label} | {out_a} | {out_n} | {gs[0]:.1f} / {gs[1]:.1f} / {gs[2]:.1f} | {sum(gs):.1f} |")


def nk(**kw):
    return lambda g, x: p_num(g, x, **kw)


if __name__ == "__main__":
    print("| reading | analytical outside | numerical outside | gain gear 1 / 3 / 5 | total |")
    print("|---|---|---|---|---|")
    run("default: uniform mean (200-point midpoint rule), δ = 0.9, clip [1/2N, 1−1/2N], loss on J1, t1")
    run("loss torque decelerates J1+J2 (not eq 30)", fn=nk(loss_on="J12"))
    run("P at the class midpoint", mean=("midpoint", 1))
    run("uniform mean, 5-point midpoint rule", mean=("uniform", 5))
    run("thesis map grid 0:0.03:12 rad/s, points in [lo, hi)", mean=("grid", 0))
    run("thesis map grid, loss on J1+J2", fn=nk(loss_on="J12"), mean=("grid", 0))
    for n in (3, 5, 8, 9, 21):
        run(f"{n} points including both class limits", mean=("linspace", n))
    run("5 points incl. limits, loss on J1+J2", fn=nk(loss_on="J12"), mean=("linspace", 5))
    for c in (1e-3, 1e-4, 1e-6, 1e-9):
        run(f"clip [ε, 1−ε], ε = {c:g}", clip=c)
    run("clip ε = 1e-4, loss on J1+J2", fn=nk(loss_on="J12"), clip=1e-4)
    run("δ = 0.95 (Table 6 says 0.9)", delta=0.95)
    run("loss not reduced by i_ma (T_loss on the wheel)", fn=nk(ima_pow=0))
    run("loss reduced by i_ma² (as inertia)", fn=nk(ima_pow=2))
    run("b per rpm instead of per rad/s", fn=nk(b=B_NMS * 30 / math.pi))
    run("constant loss only (b = 0)", fn=nk(b=0.0))
    for s in (0.8, 0.9):
        run(f"loss torque scaled by {s}", fn=nk(scale=s))
    run("class = mismatch at t0 (dog start), 0.1 s fly with loss", fn=p_num_t0)
    run("vehicle J2 = 8.68 kg m² in both models", fa=lambda g, x: p_ana(g, x, 8.68), fn=nk(j2=8.68))

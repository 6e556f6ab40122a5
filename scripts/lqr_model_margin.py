#!/usr/bin/env python3
"""Which levels of the RealAIGym model category the LQR alone can stabilise.

The robustness protocol's model category (docs/realaigym.md) changes one simulator parameter at
a time while the controller keeps the nominal model. This script linearises the DFKI acrobot or
pendubot (design C.1, model 1.0) about the upright for every level of the category's grids of
m1r1, I1, m2r2, m2, I2, b1 and b2, closes the loop with the nominal LQR gain K, and reports which
levels are linearly stable (every eigenvalue of A - B K in the open left half-plane). A level
that is unstable here fails whatever swing-up brings the robot up; a stable one may still fail
in the swing-up or at the hand-over. Ir, cf1 and cf2 (motor inertia, Coulomb friction) have no
linear counterpart and are left out.

It also sweeps diagonal Q = diag(q1, q2, v1, v2) and R, to show how far another LQR design
moves the count.

Usage: python3 scripts/lqr_model_margin.py [acrobot|pendubot] [R]   (needs numpy and scipy)
"""
import itertools
import sys

import numpy as np
import scipy.linalg as sl

# DFKI design C.1, model 1.0 (SYSTEMS.md §3): masses, first link length, centres of mass,
# inertias about the centre of mass; gravity.
M1, M2 = 0.5234602302310271, 0.6255677234174437
L1 = 0.2
R1, R2 = 0.2, 0.25569305436052964
IC1, IC2 = 0.010948790382272026, 0.009970894693799519
G = 9.81
# The category's parameters: DFKI's inertias are about the joint.
NOMINAL = {"m1r1": M1 * R1, "I1": IC1 + M1 * R1**2, "m2r2": M2 * R2, "m2": M2,
           "I2": IC2 + M2 * R2**2, "b1": 0.0, "b2": 0.0}
RELATIVE = ["m1r1", "I1", "m2r2", "m2", "I2"]
ABSOLUTE = ["b1", "b2"]


def linearise(actuated, **change):
    """A, B of the upright (q1 = pi, q2 = 0) with one parameter changed.

    m2r2 changes r2 with m2 fixed; m2 changes m2 with r2 and I2 fixed (the protocol's rules)."""
    p = dict(NOMINAL, **change)
    r2 = p["m2r2"] / M2 if "m2r2" in change else R2
    m2 = p["m2"]
    m2r2 = m2 * r2
    c2 = p["I2"] + m2 * L1 * r2
    mass = np.array([[p["I1"] + p["I2"] + m2 * L1**2 + 2 * m2 * L1 * r2, c2], [c2, p["I2"]]])
    # Hessian of the potential at the upright (negative: the upright is unstable).
    a = p["m1r1"] * G + m2 * G * L1 + m2r2 * G
    c = m2r2 * G
    hess = -np.array([[a, c], [c, c]])
    inv = np.linalg.inv(mass)
    A = np.zeros((4, 4))
    A[:2, 2:] = np.eye(2)
    A[2:, :2] = -inv @ hess
    A[2:, 2:] = -inv @ np.diag([p["b1"], p["b2"]])
    B = np.zeros((4, 1))
    B[2:, 0] = inv @ (np.array([0.0, 1.0]) if actuated == 2 else np.array([1.0, 0.0]))
    return A, B


def lqr(A, B, Q, r):
    P = sl.solve_continuous_are(A, B, Q, np.array([[r]]))
    return B.T @ P / r


def grid(name):
    if name in RELATIVE:
        return NOMINAL[name] * np.linspace(0.75, 1.25, 21)
    return np.linspace(-0.1, 0.1, 21)


def stable_levels(K, actuated):
    """{parameter: string of 21 marks, X stable, . unstable} and the number of stable levels."""
    rows, count = {}, 0
    for name in RELATIVE + ABSOLUTE:
        marks = ""
        for v in grid(name):
            A, B = linearise(actuated, **{name: v})
            ok = np.linalg.eigvals(A - B @ K).real.max() < 0
            count += ok
            marks += "X" if ok else "."
        rows[name] = marks
    return rows, count


def main():
    system = sys.argv[1] if len(sys.argv) > 1 else "acrobot"
    if system not in ("acrobot", "pendubot"):
        sys.exit(f"system {system!r}: expected acrobot or pendubot")
    r = float(sys.argv[2]) if len(sys.argv) > 2 else 10.0
    actuated = 2 if system == "acrobot" else 1
    A, B = linearise(actuated)
    K = lqr(A, B, np.diag([10.0, 10.0, 1.0, 1.0]), r)
    rows, count = stable_levels(K, actuated)
    total = 21 * len(rows)
    print(f"# {system}: nominal LQR (Q = diag(10, 10, 1, 1), R = {r:g}), K = {np.round(K[0], 4).tolist()}")
    print(f"linearly stable levels: {count} of {total} (X stable, . unstable; grids low to high)")
    for name, marks in rows.items():
        print(f"  {name:5s} {marks}  {marks.count('X')}/21")
    best = []
    for q in itertools.product([0.1, 1, 10, 100, 1000], [0.1, 1, 10, 100, 1000],
                               [0.01, 0.1, 1, 10], [0.01, 0.1, 1, 10]):
        for rr in (1.0, 10.0):
            best.append((stable_levels(lqr(A, B, np.diag(q), rr), actuated)[1], q, rr))
    best.sort(key=lambda t: -t[0])
    n, q, rr = best[0]
    print(f"best diagonal Q over {len(best)} designs: {n} of {total} (Q = diag{q}, R = {rr:g})")


if __name__ == "__main__":
    main()

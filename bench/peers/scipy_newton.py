#!/usr/bin/python3
"""A numpy/scipy Newton of lagrain's exact model: an independent peer for `lagrain work-precision`.

Reads a lagrain run folder's model/ (grains, pairs, constraints, loads; docs/guide.md "The run folder"), and
solves r_f = dE/du_f - lambda f_f = 0 at each lambda of a list by full Newton from the previous state,
every linear solve with SuperLU (scipy.sparse.linalg.splu). The pair law is docs/model.md's, vectorised over
pairs: stretch dl, bend db, slide dg with cos/sin beta from the addition formulas, l0 the reference gap,
E = (a dl^2 + b db^2 + c dg^2) / 2, its exact gradient and Hessian (no finite differences).

NO CONTACT: grains no pair joins pass through each other. Use it only on scenes where lagrain reports
no active contact (path.csv's `contacts` column 0 on every row) and no failure.

Writes OUT/path.csv (lambda,energy,reaction,iterations,residual) and OUT/states/step-NNNNN.csv
(grain,x,y,rotation, 17 significant digits; step 0 the reference) and prints its wall time.
Usage: scipy_newton.py RUN_DIR --out OUT (--lambdas 0.5,1 | --step S --end L) [--tolerance 1e-10]
       scipy_newton.py RUN_DIR --check-derivatives   (exact derivatives against central differences)
"""
import argparse
import os
import sys
import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

COMPONENT = {"x": 0, "y": 1, "rotation": 2}


def read_csv(path, ncols):
    rows = [line.strip().split(",") for line in open(path) if line.strip()][1:]
    return [r[:ncols] for r in rows]


class Model:
    def __init__(self, run_dir):
        m = os.path.join(run_dir, "model")
        g = np.array(read_csv(os.path.join(m, "grains.csv"), 4), dtype=float).reshape(-1, 4)
        self.n = len(g)
        self.X, self.Y, self.r = g[:, 1], g[:, 2], g[:, 3]
        p = read_csv(os.path.join(m, "pairs.csv"), 6)
        self.i = np.array([int(r[1]) for r in p], dtype=np.int64)
        self.j = np.array([int(r[2]) for r in p], dtype=np.int64)
        self.a, self.b, self.c = (np.array([float(r[k]) for r in p]) for k in (3, 4, 5))
        dX, dY = self.X[self.j] - self.X[self.i], self.Y[self.j] - self.Y[self.i]
        L0 = np.hypot(dX, dY)
        self.e0 = np.stack([dX / L0, dY / L0], axis=1)             # reference unit vector
        self.w = np.stack([self.e0[:, 1], -self.e0[:, 0]], axis=1)  # S = w . d / L = sin(alpha0 - alpha_bar)
        self.l0 = L0 - self.r[self.i] - self.r[self.j]
        N = 3 * self.n
        self.ubar = np.zeros(N)
        prescribed = np.zeros(N, dtype=bool)
        for grain, comp, value in read_csv(os.path.join(m, "constraints.csv"), 3):
            d = 3 * int(grain) + COMPONENT[comp]
            prescribed[d], self.ubar[d] = True, float(value)
        self.f = np.zeros(N)
        for grain, comp, value in read_csv(os.path.join(m, "loads.csv"), 3):
            self.f[3 * int(grain) + COMPONENT[comp]] = float(value)
        self.pres = np.flatnonzero(prescribed)
        self.free = np.flatnonzero(~prescribed)
        # The convergence test's floor, as lagrain's model: a pair force of a strain of r/1000 on every
        # free component (docs/model.md "Convergence").
        rm = self.r.mean()
        kmax = max(self.a.max(initial=0), self.c.max(initial=0), (self.b / rm**2).max(initial=0))
        self.force_scale = 1e-3 * (kmax if kmax > 0 else 1.0) * rm * np.sqrt(max(len(self.free), 1))
        # Unknowns of each pair, in the order (x_i, y_i, a_i, x_j, y_j, a_j).
        self.dofs = np.stack([3 * self.i, 3 * self.i + 1, 3 * self.i + 2, 3 * self.j, 3 * self.j + 1, 3 * self.j + 2], 1)
        self.rows = np.repeat(self.dofs, 6, axis=1).ravel()
        self.cols = np.tile(self.dofs, (1, 6)).ravel()
        # q = (dx, dy, a_i, a_j) = T u_pair
        self.T = np.array([[-1, 0, 0, 1, 0, 0], [0, -1, 0, 0, 1, 0], [0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 0, 1]], float)

    def evaluate(self, u, want_hessian):
        """Energy, gradient dE/du (3n) and, when asked, the sparse Hessian (CSC) at displacements u."""
        x, y, al = self.X + u[0::3], self.Y + u[1::3], u[2::3]
        i, j, ri, rj = self.i, self.j, self.r[self.i][:, None], self.r[self.j][:, None]
        d = np.stack([x[j] - x[i], y[j] - y[i]], axis=1)
        L = np.hypot(d[:, 0], d[:, 1])[:, None]
        ci, si, cj, sj = np.cos(al[i])[:, None], np.sin(al[i])[:, None], np.cos(al[j])[:, None], np.sin(al[j])[:, None]
        # cos beta_k = p_k . d / L, sin beta_k = q_k . d / L (addition formulas, no atan2)
        pi_, qi = ci * self.e0 - si * self.w, si * self.e0 + ci * self.w
        pj, qj = cj * self.e0 - sj * self.w, sj * self.e0 + cj * self.w
        dot = lambda A, B: np.sum(A * B, axis=1, keepdims=True)
        cbi, sbi, cbj, sbj = dot(pi_, d) / L, dot(qi, d) / L, dot(pj, d) / L, dot(qj, d) / L
        P, Q = ri * pi_ + rj * pj, ri * qi + rj * qj
        dl = L - ri * cbi - rj * cbj - self.l0[:, None]
        dg = ri * sbi + rj * sbj
        db = (al[j] - al[i])[:, None]
        a, b, c = self.a[:, None], self.b[:, None], self.c[:, None]
        energy = 0.5 * float(np.sum(a * dl**2 + b * db**2 + c * dg**2))

        def grad_f(V):  # gradient in d of V . d / L
            return V / L - dot(V, d) * d / L**3

        e = d / L
        m = len(L)
        Gl = np.zeros((m, 4)); Gg = np.zeros((m, 4)); Gb = np.zeros((m, 4))
        Gl[:, :2] = e - grad_f(P)
        Gl[:, 2:3], Gl[:, 3:4] = ri * sbi, rj * sbj
        Gg[:, :2] = grad_f(Q)
        Gg[:, 2:3], Gg[:, 3:4] = ri * cbi, rj * cbj
        Gb[:, 2], Gb[:, 3] = -1.0, 1.0
        g4 = a * dl * Gl + b * db * Gb + c * dg * Gg
        g6 = g4 @ self.T
        grad = np.zeros(3 * self.n)
        np.add.at(grad, self.dofs.ravel(), g6.ravel())
        if not want_hessian:
            return energy, grad, None
        I2 = np.eye(2)[None]
        dd = d[:, :, None] * d[:, None, :]
        L3, L5 = (L**3)[:, :, None], (L**5)[:, :, None]

        def hess_f(V):  # Hessian in d of V . d / L
            Vd = dot(V, d)[:, :, None]
            return -(V[:, :, None] * d[:, None, :] + d[:, :, None] * V[:, None, :]) / L3 - Vd * I2 / L3 + 3 * Vd * dd / L5

        Hl = np.zeros((m, 4, 4)); Hg = np.zeros((m, 4, 4))
        Hl[:, :2, :2] = I2 / L[:, :, None] - dd / L3 - hess_f(P)
        mi, mj = ri * grad_f(qi), rj * grad_f(qj)  # d/dd of r_k sin beta_k
        Hl[:, :2, 2], Hl[:, :2, 3] = mi, mj
        Hl[:, 2, :2], Hl[:, 3, :2] = mi, mj
        Hl[:, 2, 2], Hl[:, 3, 3] = (ri * cbi)[:, 0], (rj * cbj)[:, 0]
        Hg[:, :2, :2] = hess_f(Q)
        ni, nj = ri * grad_f(pi_), rj * grad_f(pj)  # d/dd of r_k cos beta_k
        Hg[:, :2, 2], Hg[:, :2, 3] = ni, nj
        Hg[:, 2, :2], Hg[:, 3, :2] = ni, nj
        Hg[:, 2, 2], Hg[:, 3, 3] = -(ri * sbi)[:, 0], -(rj * sbj)[:, 0]
        outer = lambda G: G[:, :, None] * G[:, None, :]
        a3, b3, c3 = a[:, :, None], b[:, :, None], c[:, :, None]
        H4 = a3 * (outer(Gl) + dl[:, :, None] * Hl) + b3 * outer(Gb) + c3 * (outer(Gg) + dg[:, :, None] * Hg)
        H6 = np.einsum("ai,mab,bj->mij", self.T, H4, self.T)
        N = 3 * self.n
        H = sp.coo_matrix((H6.ravel(), (self.rows, self.cols)), shape=(N, N)).tocsc()
        return energy, grad, H

    def measures(self, u, lam, grad):
        """Residual r_f, reactions s_p, R = s . ubar and the relative residual (docs/model.md's test)."""
        r_f = grad[self.free] - lam * self.f[self.free]
        s = grad[self.pres]
        ref = max(np.linalg.norm(s), abs(lam) * np.linalg.norm(self.f), self.force_scale)
        return r_f, float(s @ self.ubar[self.pres]), float(np.linalg.norm(r_f) / ref)


def newton(model, u, lam, tolerance, max_iterations):
    """Full Newton at lambda from u (prescribed components set here); returns u, iterations, residual, R."""
    u = u.copy()
    u[model.pres] = lam * model.ubar[model.pres]
    free = model.free
    for it in range(max_iterations + 1):
        want = True
        energy, grad, H = model.evaluate(u, want)
        r_f, R, rel = model.measures(u, lam, grad)
        if rel <= tolerance:
            return u, it, rel, R, energy
        if it == max_iterations or not np.isfinite(rel):
            break
        K = H[free][:, free].tocsc()
        u[free] -= splu(K).solve(r_f)
    raise RuntimeError(f"no convergence at lambda = {lam:g}: relative residual {rel:.3g} after {max_iterations} iterations")


def check_derivatives(model, seed=1, h=1e-6):
    """Largest relative difference of the gradient and of the Hessian from central differences of the
    energy and of the gradient, at a random state of displacements ~0.1 and rotations ~0.3."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1, 1, 3 * model.n) * np.tile([0.1, 0.1, 0.3], model.n)
    _, grad, H = model.evaluate(u, True)
    H = H.toarray()
    fd_g, fd_H = np.zeros_like(grad), np.zeros_like(H)
    for k in range(len(u)):
        e = np.zeros_like(u)
        e[k] = h
        (ep, gp, _), (em, gm, _) = model.evaluate(u + e, False), model.evaluate(u - e, False)
        fd_g[k], fd_H[:, k] = (ep - em) / (2 * h), (gp - gm) / (2 * h)
    return (np.abs(fd_g - grad).max() / np.abs(grad).max(), np.abs(fd_H - H).max() / np.abs(H).max(),
            np.abs(H - H.T).max() / np.abs(H).max())


def write_state(path, model, u):
    x, y, al = model.X + u[0::3], model.Y + u[1::3], u[2::3]
    lines = ["grain,x,y,rotation"] + [f"{k},{x[k]:.17g},{y[k]:.17g},{al[k]:.17g}" for k in range(model.n)]
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("--out")
    ap.add_argument("--check-derivatives", action="store_true",
                    help="print the gradient's and Hessian's relative difference from central differences and exit")
    ap.add_argument("--lambdas", help="comma-separated lambdas, in order")
    ap.add_argument("--step", type=float)
    ap.add_argument("--end", type=float)
    ap.add_argument("--tolerance", type=float, default=1e-10)
    ap.add_argument("--max-iterations", type=int, default=50)
    ap.add_argument("--no-states", action="store_true", help="write only the last state")
    args = ap.parse_args()
    if args.check_derivatives:
        g, h, asym = check_derivatives(Model(args.run_dir))
        print(f"gradient {g:.3g} hessian {h:.3g} asymmetry {asym:.3g}")
        return 0 if max(g, h) < 1e-6 else 1
    try:
        if not args.out:
            raise ValueError("--out is required")
        if args.lambdas:
            lambdas = [float(v) for v in args.lambdas.split(",")]
        elif args.step and args.end:
            k = int(np.ceil(abs(args.end) / args.step - 1e-9))
            lambdas = [np.sign(args.end) * min(args.step * (q + 1), abs(args.end)) for q in range(k)]
        else:
            raise ValueError("give --lambdas or both --step and --end")
        if not 0 < args.tolerance < 1:
            raise ValueError(f"--tolerance {args.tolerance:g} is not in (0, 1)")
        t0 = time.perf_counter()
        model = Model(args.run_dir)
    except (OSError, ValueError, IndexError, KeyError) as e:
        print(f"scipy_newton: {e}", file=sys.stderr)
        return 2
    os.makedirs(os.path.join(args.out, "states"), exist_ok=True)
    u = np.zeros(3 * model.n)
    energy, grad, _ = model.evaluate(u, False)
    _, R, rel = model.measures(u, 0.0, grad)
    rows = [f"0,{energy:.17g},{R:.17g},0,{rel:.17g}"]
    states = [(0, u.copy())]
    status = 0
    for step, lam in enumerate(lambdas, 1):
        try:
            u, its, rel, R, energy = newton(model, u, lam, args.tolerance, args.max_iterations)
        except RuntimeError as e:
            print(f"scipy_newton: {e}", file=sys.stderr)
            status = 1
            break
        rows.append(f"{lam:.17g},{energy:.17g},{R:.17g},{its},{rel:.17g}")
        states.append((step, u.copy()))
    seconds = time.perf_counter() - t0
    with open(os.path.join(args.out, "path.csv"), "w") as fh:
        fh.write("lambda,energy,reaction,iterations,residual\n" + "\n".join(rows) + "\n")
    for step, us in states[-1:] if args.no_states else states:
        write_state(os.path.join(args.out, "states", f"step-{step:05d}.csv"), model, us)
    print(f"scipy_newton: {model.n} grains, {len(model.free)} free unknowns, {len(states) - 1} states, "
          f"solve {seconds:.3f} s (model read included, output excluded)")
    return status


if __name__ == "__main__":
    sys.exit(main())

"""An independent plain-numpy implementation of the actuator equations, for scipy's solve_ivp.

This is the one deliberate second copy of the physics: written separately from
``pam_casadi`` (it reads only the JSON parameter dictionary, never the CasADi model), so
that agreement between the two is evidence that both implement the paper's equations. It is
the baseline of ``benchmarks/bench_simulation.py`` and a cross-check in the tests.
"""
import math

import numpy as np
from scipy.integrate import solve_ivp


class ReferenceModel:
    """The actuator of the paper, eqs. (1)-(14), from a parameter JSON dictionary."""

    def __init__(self, pj, laminar_ratio=0.999):
        self.l0 = pj["l0_m"]
        self.k0 = pj["k0"]
        self.dk0 = pj.get("k0_offset", 0.0)
        self.J = pj["J_kgm2"]
        self.r = pj["r_m"]
        self.R = pj["R_m2s"]
        self.C = pj["C_m3_per_s_pa"]
        self.b = pj["b_critical"]
        self.KS = pj["K_S_N"]
        self.T0, self.T1 = pj["T0_K"], pj["T1_K"]
        self.pa = pj["p_atm_kpa"] * 1e3
        self.ps = self.pa + pj["p_supply_kpa"] * 1e3
        self.n = pj["polytropic_n"]
        self.vd = pj.get("dead_volume_m3", 0.0)
        self.tl = pj.get("load_torque_nm", 0.0)
        self.vol = list(pj["volume_poly_m3"])
        co = pj["force_poly"]["coefficients"]
        self.terms = [(int(name[1]), int(name[2]), float(a)) for name, a in co.items()]
        self.fmin, self.fmax = pj["force_limits_n"]
        self.s0 = pj.get("force_scale", 1.0)
        self.s1 = pj.get("force_scale_per_mpa", 0.0)
        self.rl = laminar_ratio

    # ISO 6358 flow function with the quadratic end region near ratio 1
    def phi(self, ratio):
        b = self.b
        if ratio <= b:
            return 1.0
        if ratio <= self.rl:
            x = (ratio - b) / (1.0 - b)
            return math.sqrt(max(0.0, 1.0 - x * x))
        xl = (self.rl - b) / (1.0 - b)
        phil = math.sqrt(1.0 - xl * xl)
        slope = xl / ((1.0 - b) * phil)
        sl = 1.0 - self.rl
        B = (slope * sl - phil) / sl ** 2
        A = (2.0 * phil - slope * sl) / sl
        s = 1.0 - ratio
        return A * s + B * s * s

    def q(self, p_from, p_to):
        """Normal volume flow from p_from to p_to, m3/s (negative if reversed)."""
        hi, lo = max(p_from, p_to), min(p_from, p_to)
        val = self.C * hi * math.sqrt(self.T0 / self.T1) * self.phi(lo / hi)
        return val if p_from >= p_to else -val

    def static_force(self, k, p_abs, k_ref):
        pk = (p_abs - self.pa) / 1000.0
        f = sum(a * k ** i * pk ** j for i, j, a in self.terms)
        f = min(max(f, self.fmin), self.fmax)
        return (self.s0 + self.s1 * pk / 1000.0) * f + self.KS * (k_ref - k)

    def V(self, k):
        a, b, c, d = self.vol
        return a * k ** 3 + b * k ** 2 + c * k + d + self.vd

    def dV(self, k):
        a, b, c, _ = self.vol
        return 3 * a * k ** 2 + 2 * b * k + c

    def rhs(self, t, x, u):
        th, om, p1, p2 = x
        k1 = self.k0 - self.r * th / self.l0
        k2 = self.k0 + self.dk0 + self.r * th / self.l0
        kd1, kd2 = -self.r * om / self.l0, self.r * om / self.l0
        f1 = self.static_force(k1, p1, self.k0) - self.R * p1 * kd1
        f2 = self.static_force(k2, p2, self.k0 + self.dk0) - self.R * p2 * kd2
        dom = ((f2 - f1) * self.r - self.tl) / self.J
        out = [om, dom]
        for p, k, kd, code in ((p1, k1, kd1, u[0]), (p2, k2, kd2, u[1])):
            qin = 0.0
            if code == 1:
                qin = self.q(self.ps, p)
            elif code == -1:
                qin = -self.q(p, self.pa)
            out.append(self.n * (self.pa * qin - p * self.dV(k) * kd) / self.V(k))
        return out

    def simulate(self, segments, x0, t_eval, method="LSODA", rtol=1e-9, atol=1e-6):
        """Integrate piecewise-constant valve segments [(t_a, t_b, (v1, v2)), ...].

        One ``solve_ivp`` call per segment, asked for the samples inside it and for the
        segment's end (the next segment's start), as a competent user would write it.

        Returns the states at ``t_eval`` (4 x len(t_eval)).
        """
        x = np.asarray(x0, float)
        out = np.full((4, len(t_eval)), np.nan)
        t_eval = np.asarray(t_eval)
        for a, b, u in segments:
            sel = (t_eval >= a) & (t_eval <= b)
            times = np.unique(np.r_[t_eval[sel], b])
            sol = solve_ivp(self.rhs, (a, b), x, method=method, rtol=rtol, atol=atol,
                            t_eval=times, args=(u,))
            if not sol.success:
                raise RuntimeError(sol.message)
            if sel.any():
                out[:, sel] = sol.y[:, np.searchsorted(times, t_eval[sel])]
            x = sol.y[:, -1]
        return out

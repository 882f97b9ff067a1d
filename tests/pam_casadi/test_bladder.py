"""Passive elasticity: the bladder's own stiffness (:func:`pam_casadi.muscle.bladder_force`).

Checked against the braid's geometry and the strain energy computed here: the hoop stretch
from an inextensible thread, the force as the energy's derivative by finite differences,
and the equilibrium it must leave alone (both muscles at the same contraction).
"""
import casadi as ca
import numpy as np
import pytest

from pam_casadi import default_parameters
from pam_casadi.actuator import build_model
from pam_casadi.effects import EFFECTS
from pam_casadi.muscle import bladder_energy, bladder_force, spring_force
from pam_casadi.params import symbols

PA = 101325.0


def _force_function():
    p, prm = symbols()
    k = ca.SX.sym("k")
    return ca.Function("fb", [k, p], [bladder_force(k, prm)])


FB = _force_function()


@pytest.fixture(scope="module")
def stiff():
    return default_parameters().replace(bladder_stiffness_n=25.0)


def test_hoop_stretch_is_the_braids(stiff):
    """An inextensible thread of length b wound at a0: L = b cos a, D = b sin a / (n pi), so
    lt = D / D0 = sin a / sin a0 with cos a = (1 - k) cos a0. The energy written with that
    geometry (neo-Hookean, incompressible) equals the model's."""
    a0 = stiff["braid_alpha0_rad"]
    for k in np.linspace(-0.05, 0.3, 15):
        alpha = np.arccos((1 - k) * np.cos(a0))
        lz, lt = 1 - k, np.sin(alpha) / np.sin(a0)
        lr = 1 / (lz * lt)
        w = 0.5 * (lz ** 2 + lt ** 2 + lr ** 2 - 3)
        assert bladder_energy(k, a0) == pytest.approx(w, rel=1e-12, abs=1e-15)


def test_force_is_minus_the_energys_derivative(stiff):
    """``F_b = -E dW/dk``: the closed form against central differences of the energy."""
    a0, e, h = stiff["braid_alpha0_rad"], stiff["bladder_stiffness_n"], 1e-6
    pv = stiff.vector()
    for k in np.linspace(-0.06, 0.3, 19):
        fd = -e * (bladder_energy(k + h, a0) - bladder_energy(k - h, a0)) / (2 * h)
        assert float(FB(k, pv)) == pytest.approx(fd, rel=1e-6, abs=1e-6)


def test_relaxed_at_rest_length_pulls_when_stretched_pushes_when_contracted(stiff):
    pv = stiff.vector()
    assert float(FB(0.0, pv)) == pytest.approx(0.0, abs=1e-12)
    assert bladder_energy(0.0, stiff["braid_alpha0_rad"]) == pytest.approx(0.0, abs=1e-15)
    assert all(float(FB(k, pv)) > 0 for k in (-0.04, -0.02, -0.005))
    assert all(float(FB(k, pv)) < 0 for k in (0.005, 0.05, 0.2))
    # it changes fastest at small contraction: 60 % of its 0-25 % change in the first 5 %
    f = [float(FB(k, pv)) for k in (0.0, 0.05, 0.25)]
    assert (f[1] - f[0]) / (f[2] - f[0]) > 0.6
    # its energy is stored, never released below the rest state: W >= 0 everywhere
    ks = np.linspace(-0.08, 0.35, 200)
    assert np.all(bladder_energy(ks, stiff["braid_alpha0_rad"]) >= 0)


def test_independent_of_pressure_and_zero_by_default(stiff):
    p, prm = symbols()
    k, pa = ca.SX.sym("k"), ca.SX.sym("p")
    fs = ca.Function("fs", [k, pa, p], [spring_force(k, pa, prm, prm["k0"])])
    nominal = default_parameters()
    assert nominal["bladder_stiffness_n"] == 0.0
    for kk in (0.02, 0.1, 0.18):
        diffs = [float(fs(kk, PA + g * 1e3, stiff.vector()) - fs(kk, PA + g * 1e3,
                                                                 nominal.vector()))
                 for g in (50.0, 300.0, 550.0)]
        assert np.ptp(diffs) < 1e-9
        assert diffs[0] == pytest.approx(float(FB(kk, stiff.vector())), rel=1e-12)


def test_symmetric_arm_feels_no_torque_but_a_deflected_one_does(stiff):
    """Both muscles at k0 (theta = 0, no mounting asymmetry): equal bladder forces, no
    torque. Deflected: the bladder of the more contracted muscle pushes harder (dW/dk
    rises with k), a restoring torque on top of the nominal one."""
    nominal = default_parameters()
    m = build_model()
    p = PA + 3e5

    def torque(prm, theta):
        return float(m.static_torque(theta, p, p, prm.vector()))

    assert torque(stiff, 0.0) == pytest.approx(torque(nominal, 0.0), abs=1e-9)
    for theta in (-0.3, 0.3):
        extra = torque(stiff, theta) - torque(nominal, theta)
        assert extra * theta < 0  # restoring


def test_effect_sets_the_stiffness():
    eff = EFFECTS["passive_elasticity"]
    assert eff.changes([20.0]) == {"bladder_stiffness_n": 20.0}

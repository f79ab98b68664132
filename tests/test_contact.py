"""Hertz line contact (seed Eqs. 2-4) against hand-computed values and properties."""

import math

import numpy as np
import pytest

from components.contact import HertzLineContact, effective_modulus
from components.params import DEFAULT_PARAMS

E_STAR, L, R = 1.0e7, 0.025, 0.075


@pytest.fixture
def law():
    return HertzLineContact(E_STAR, L, R)


def hand_deflection(F):
    # Eq. (3) written out independently of the implementation.
    return F / (math.pi * E_STAR * L) * (1 + math.log(math.pi * E_STAR * L**3 / (F * R)))


def test_effective_modulus():
    assert effective_modulus(7.6e6, 0.49) == pytest.approx(7.6e6 / (1 - 0.49**2))
    with pytest.raises(ValueError, match="nu"):
        effective_modulus(1e6, 1.2)


@pytest.mark.parametrize("F", [5.0, 40.0, 54.0, 300.0])
def test_deflection_and_secant_against_hand_values(law, F):
    delta = hand_deflection(F)
    assert law.deflection(F) == pytest.approx(delta, rel=1e-13)
    assert law.secant_stiffness(F) == pytest.approx(F / delta, rel=1e-13)


def test_preload_stiffness_in_paper_range():
    p = DEFAULT_PARAMS
    law = HertzLineContact.from_material(p.E_r, p.nu_r, p.l_g, p.R_g)
    k = float(law.secant_stiffness(p.F_pre))
    # The paper reports k_c between 1.277e5 and 1.404e5 N/m.
    assert 1.277e5 <= k <= 1.404e5


def test_tangent_is_derivative(law):
    F = np.array([20.0, 40.0, 80.0])
    h = 1e-4
    dd = (law.deflection(F + h) - law.deflection(F - h)) / (2 * h)
    np.testing.assert_allclose(law.tangent_stiffness(F), 1 / dd, rtol=1e-7)


def test_inverse_roundtrip(law):
    F = np.geomspace(1e-3, 0.5 * law.force_limit, 200)
    np.testing.assert_allclose(law.force_from_deflection(law.deflection(F)), F, rtol=1e-10)


def test_stiffness_grows_with_load(law):
    k = law.secant_stiffness(np.linspace(10, 100, 10))
    assert np.all(np.diff(k) > 0)


def test_loss_of_contact(law):
    with pytest.raises(ValueError, match="loss of contact"):
        law.secant_stiffness(0.0)
    with pytest.raises(ValueError, match="F must be > 0"):
        law.deflection(np.array([1.0, -2.0]))
    np.testing.assert_array_equal(law.force_from_deflection(np.array([-1e-4, 0.0])), [0.0, 0.0])


def test_force_and_tangent_consistent(law):
    F = np.array([0.5, 40.0, 300.0])
    f, k_t = law.force_and_tangent(law.deflection(F))
    np.testing.assert_allclose(f, F, rtol=1e-10)
    np.testing.assert_allclose(k_t, law.tangent_stiffness(F), rtol=1e-9)
    f0, k0 = law.force_and_tangent(np.array([-1e-5, 0.0]))
    np.testing.assert_array_equal(f0, 0.0)
    np.testing.assert_array_equal(k0, 0.0)

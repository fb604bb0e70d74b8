"""APF properties: (3.31) properties (i)-(iii) of Section 3.2.1, (4.18) properties (i)-(ii) of
Section 4.1.1, φ = ψ' and the bounds φ̂ the input conditions rely on."""

from __future__ import annotations

import numpy as np

from fleetctl.laws.potentials import BoundedAPF, FlockingAPF


def test_bounded_apf_3_31():
    rng = np.random.default_rng(0)
    for _ in range(20):
        r, pm = float(rng.uniform(0.5, 10)), float(rng.uniform(1, 1000))
        apf = BoundedAPF(r=r, psi_max=pm)
        s = np.linspace(1e-6, r, 4001)
        psi, phi = apf.psi(s), apf.phi(s)
        assert abs(apf.psi(np.array([r]))[0] - pm) < 1e-9 * pm  # (i) ψ -> ψ̂ at r
        assert np.all(phi[:-1] > 0)  # (ii)
        assert abs(apf.phi_over_s(np.array([0.0]))[0] - 2 / r) < 1e-12  # (iii) φ/s -> 2/r
        h = 1e-30  # complex-step derivative of (3.31) as written in the thesis
        cs = (pm * (s + 1j * h) ** 2 / (pm * (r - (s + 1j * h)) + (s + 1j * h) ** 2)).imag / h
        np.testing.assert_allclose(phi, cs, rtol=1e-10, atol=1e-12)
        assert np.all(np.abs(phi) <= apf.phi_hat)
        assert np.all(apf.psi(np.array([r * 1.5, r * 3])) == apf.psi(np.array([r])))  # saturated beyond r
        # ψ'' (the edge stiffness sim's step_rate bounds): complex-step derivative of φ
        phi_c = lambda z: pm**2 * z * (2 * r - z) / (pm * (r - z) + z**2) ** 2  # noqa: E731
        np.testing.assert_allclose(apf.dphi(s), phi_c(s + 1j * h).imag / h, rtol=1e-8, atol=1e-10)
        # at s = r: ψ''(r) = 2ψ̂²(ψ̂ − 2r)/r⁴, which grows like 2ψ̂³/r⁴
        assert abs(apf.dphi(np.array([r]))[0] - 2 * pm**2 * (pm - 2 * r) / r**4) <= 1e-9 * 2 * pm**3 / r**4


def test_flocking_apf_4_18():
    rng = np.random.default_rng(1)
    for _ in range(20):
        r = float(rng.uniform(0.5, 10))
        d = float(rng.uniform(0.1, 0.9)) * r
        pm = float(rng.uniform(0.1, 10))
        apf = FlockingAPF(r=r, d=d, psi_max=pm)
        s = np.linspace(0, r, 8001)
        psi, phi = apf.psi(s), apf.phi(s)
        assert abs(psi[0] - pm) < 1e-9 * pm and abs(psi[-1] - pm) < 1e-9 * pm
        assert abs(apf.psi(np.array([d]))[0]) < 1e-15
        assert np.all(psi >= 0) and np.all(psi <= pm * (1 + 1e-12))
        below, above = s < d - 1e-9, s > d + 1e-9
        assert np.all(phi[below] < 0) and np.all(phi[above] > 0)  # unique minimum at d
        np.testing.assert_allclose(phi[0], -pm * r**2 / d**2, rtol=1e-12)
        np.testing.assert_allclose(phi[-1], pm * r**2 / (r - d) ** 2, rtol=1e-12)
        assert np.all(np.abs(phi) <= apf.phi_hat) and apf.phi_hat <= np.abs(phi).max() * (1 + 1e-6)
        z = s + 1e-30j  # complex-step derivative of (4.18) as written in the thesis
        cs = (pm * (d - z) ** 2 / (r * (r - z) * z + (d - z) ** 2)).imag / 1e-30
        np.testing.assert_allclose(phi, cs, rtol=1e-10, atol=1e-12 * pm)

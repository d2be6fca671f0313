"""ggx.h against the float64 oracle, and energy conservation of the device BRDF."""
import numpy as np
import pytest

from vsgl_cl import sgmath
from oracles import ggx_brdf


def _hemisphere(rng, n, zmin=1e-2):
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 2] = np.abs(v[:, 2])
    return v[v[:, 2] > zmin]


@pytest.mark.parametrize("smith", ["correlated", "separable"])
@pytest.mark.parametrize("roughness", [0.05, 0.1, 0.3, 0.6, 1.0])
def test_brdf_matches_oracle(smith, roughness):
    rng = np.random.default_rng(1)
    wi = _hemisphere(rng, 4000)
    wo = _hemisphere(rng, len(wi) + 100)[: len(wi)]
    n = np.tile([0.0, 0.0, 1.0], (len(wi), 1))
    kd, ks = np.array([0.1, 0.2, 0.3]), np.array([0.6, 0.5, 0.4])
    got = sgmath.brdf(n, wi, wo, kd, ks, roughness, smith)
    want = ggx_brdf(n, wi, wo, kd, ks, roughness, smith)
    # float32 evaluation of a few dozen operations: ~1e-5 relative; 2e-4 leaves room for the
    # GGX peak's condition number (1/alpha^2 near h = n) at roughness 0.05.
    np.testing.assert_allclose(got, want, rtol=2e-4, atol=1e-7 * want.max())


@pytest.mark.parametrize("smith", ["correlated", "separable"])
def test_brdf_is_zero_below_the_horizon(smith):
    n = np.array([[0.0, 0.0, 1.0]] * 2)
    wi = np.array([[0.0, 0.6, -0.8], [0.0, 0.6, 0.8]])
    wo = np.array([[0.0, -0.6, 0.8], [0.6, 0.0, -0.8]])
    assert np.all(sgmath.brdf(n, wi, wo, [0.5] * 3, [0.5] * 3, 0.3, smith) == 0)


def _albedo(wo_z, roughness, smith, kd, ks, m=512):
    """Directional albedo int f cos dwi by a midpoint grid over (cos theta, phi)."""
    mu = (np.arange(m) + 0.5) / m
    phi = (np.arange(m) + 0.5) / m * 2 * np.pi
    mu, phi = np.meshgrid(mu, phi)
    s = np.sqrt(1 - mu ** 2)
    wi = np.stack([s * np.cos(phi), s * np.sin(phi), mu], -1).reshape(-1, 3)
    wo = np.tile([np.sqrt(1 - wo_z ** 2), 0.0, wo_z], (len(wi), 1))
    n = np.tile([0.0, 0.0, 1.0], (len(wi), 1))
    f = sgmath.brdf(n, wi, wo, kd, ks, roughness, smith)[:, 0].astype(np.float64)
    return np.sum(f * wi[:, 2]) * (1.0 / m) * (2 * np.pi / m)


@pytest.mark.parametrize("smith", ["correlated", "separable"])
@pytest.mark.parametrize("roughness", [0.2, 0.5, 1.0])
@pytest.mark.parametrize("wo_z", [1.0, 0.5, 0.1])
def test_directional_albedo_at_most_one(smith, roughness, wo_z):
    spec = _albedo(wo_z, roughness, smith, [0, 0, 0], [1, 1, 1])
    total = _albedo(wo_z, roughness, smith, [0.3] * 3, [0.7] * 3)
    # Grid quadrature error of a smooth lobe at m = 512: < 2e-3.
    assert spec <= 1.0 + 2e-3
    assert total <= 1.0 + 2e-3
    # Fresnel 1 with Smith loses little energy for a fairly smooth lobe at normal incidence
    # (at alpha = 1 and normal view D = 1/pi makes spec <= 1/2 by construction); a broken D or G2 would not.
    assert spec <= (0.5 + 2e-3 if roughness == 1.0 and wo_z == 1.0 else 1.0)
    if wo_z == 1.0 and roughness == 0.2:
        assert spec > 0.85


def test_lambert_albedo_is_rho():
    assert _albedo(0.7, 1.0, "correlated", [0.8] * 3, [0, 0, 0]) == pytest.approx(0.8, rel=1e-3)


def test_brdf_rejects_bad_arguments():
    n = np.array([[0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match="wi"):
        sgmath.brdf(n, np.zeros((2, 3)), n, [0.1] * 3, [0.1] * 3, 0.5)
    with pytest.raises(ValueError, match="roughness"):
        sgmath.brdf(n, n, n, [0.1] * 3, [0.1] * 3, 1.5)
    with pytest.raises(ValueError, match="normal"):
        sgmath.brdf(np.array([[np.nan, 0, 1.0]]), n, n, [0.1] * 3, [0.1] * 3, 0.5)
    with pytest.raises(ValueError, match="smith"):
        sgmath.brdf(n, n, n, [0.1] * 3, [0.1] * 3, 0.5, smith="beckmann")

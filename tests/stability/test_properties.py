"""Hypothesis properties of every vsgl_cl.sgmath function and of sgmath.shade_points over their whole
valid domain, batched: each hypothesis example draws a seed (and, for the scalar functions, a decade
range of sharpnesses to concentrate half the batch on), numpy generates a batch of BATCH = 4096
inputs from it and ONE device call evaluates them (a call costs ~1 ms, a hypothesis example per case
would not reach 1e5 cases). The checks and their bounds live in tests/stability/checks.py, shared
with bench/stress_sgmath.py; each states its bound and why.

Case count with the "ci" profile (16 examples per test): 11 scalar/BRDF tests x 16 x 4096 = 720,896,
shading 6 variants x 16 x 4096 = 393,216, linearity 6 x 16 x 5 x 4096 = 1,966,080 (five VSGL sets per
batch), distance 6 x 16 x 4096 = 393,216: 3,473,408 cases, asserted >= 1e5 by test_total_case_count
(the last test of this module) and printed in the terminal summary.

Inputs that hit a device problem this suite found (checks.KNOWN) are counted apart instead of failing
these tests; each has a strict-xfail case with its exact inputs in test_hard_cases.py.
"""
import os

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from stability import checks as C

PROFILE = os.environ.get("VSGL_HYPOTHESIS_PROFILE", "ci")
prop = settings(settings.get_profile(PROFILE))
BATCH = 4096
RAN = set()

SEEDS = st.integers(0, 2 ** 63 - 1)
# a decade range [lo, hi] for half of a batch's sharpnesses (None: the whole [1e-45, 2^41])
FOCUS = st.one_of(st.none(), st.tuples(st.floats(-45, 12.3), st.floats(-45, 12.3)))
SHADING = [pytest.param(m, s, id=f"{m[0]}-{m[1]}-{s}") for m in C.METHODS for s in ("correlated", "separable")
           if not (m[1] == "ndf_filtering" and s == "separable")]


def _done(name, rep, min_cases=BATCH):
    """Record the batch, fold its known-problem hits into C.KNOWN_SEEN, fail on any violation."""
    RAN.add(name)
    for kid, (count, example) in rep.known.items():
        e = C.KNOWN_SEEN.setdefault(kid, [0, example])
        e[0] += count
    assert rep.cases >= min_cases, (rep.cases, min_cases)
    rep.assert_ok()


@prop
@given(seed=SEEDS, focus=FOCUS)
def test_sg_integral(seed, focus):
    _done("sg_integral", C.check_sg_integral(np.random.default_rng(seed), BATCH, focus))


@prop
@given(seed=SEEDS, focus=FOCUS)
def test_hemisphere_integral_and_vmf_fraction(seed, focus):
    _done("hemisphere", C.check_hemisphere(np.random.default_rng(seed), BATCH, focus))


@pytest.mark.parametrize("method", ["accurate", "sg_cosine"])
@prop
@given(seed=SEEDS, focus=FOCUS)
def test_clamped_cosine_integral(method, seed, focus):
    _done(f"psi_{method}", C.check_clamped_cosine(np.random.default_rng(seed), BATCH, method, focus))


@prop
@given(seed=SEEDS, focus=FOCUS)
def test_sharpness_to_axis_length_and_round_trip(seed, focus):
    _done("axis_length", C.check_axis_length(np.random.default_rng(seed), BATCH, focus))


@prop
@given(seed=SEEDS)
def test_axis_length_to_sharpness(seed):
    _done("sharpness", C.check_sharpness(np.random.default_rng(seed), BATCH))


@prop
@given(seed=SEEDS, focus=FOCUS)
def test_sg_product(seed, focus):
    _done("product", C.check_product(np.random.default_rng(seed), BATCH, focus))


@pytest.mark.parametrize("approximate", [False, True], ids=["exact", "iwasaki"])
@prop
@given(seed=SEEDS, focus=FOCUS)
def test_sg_product_integral(approximate, seed, focus):
    _done(f"product_integral_{approximate}",
          C.check_product_integral(np.random.default_rng(seed), BATCH, approximate, focus))


@pytest.mark.parametrize("smith", ["correlated", "separable"])
@prop
@given(seed=SEEDS)
def test_brdf(smith, seed):
    _done(f"brdf_{smith}", C.check_brdf(np.random.default_rng(seed), BATCH, smith))


@pytest.mark.parametrize("methods, smith", SHADING)
@prop
@given(seed=SEEDS, scale_exp=st.floats(-6, 6))
def test_shade_points(methods, smith, seed, scale_exp):
    """Finite, >= 0, the diffuse energy bound and the float64 model, at scene scale 10^scale_exp."""
    _done(f"shading_{methods}_{smith}",
          C.check_shading(np.random.default_rng(seed), BATCH, methods, smith, scale=10.0 ** scale_exp))


@pytest.mark.parametrize("methods, smith", SHADING)
@prop
@given(seed=SEEDS, scale_exp=st.floats(-6, 6))
def test_shade_points_clipped_emission(methods, smith, seed, scale_exp):
    """The default horizon-clipped diffuse emission is the vMF one times its ratio, on hard inputs."""
    _done(f"emission_{methods}_{smith}",
          C.check_emission(np.random.default_rng(seed), BATCH, methods, smith, scale=10.0 ** scale_exp), 2 * BATCH)


@pytest.mark.parametrize("methods, smith", SHADING)
@prop
@given(seed=SEEDS)
def test_shade_points_linear_in_intensity(methods, smith, seed):
    """Linear in the intensity, additive over VSGLs, zero for empty lobes (5 sets x BATCH cases)."""
    _done(f"linearity_{methods}_{smith}",
          C.check_shading_linearity(np.random.default_rng(seed), BATCH, methods, smith), 5 * BATCH)


@pytest.mark.parametrize("methods, smith", SHADING)
@prop
@given(seed=SEEDS)
def test_shade_points_far_vsgl_decreases_with_distance(methods, smith, seed):
    _done(f"distance_{methods}_{smith}",
          C.check_shading_distance(np.random.default_rng(seed), BATCH, methods, smith))


def test_banerjee_oracle_agrees_with_sg_oracles():
    """The vectorised float64 Banerjee root of checks.py against tests/sg_oracles.py's np.roots +
    Newton root (300 sharpnesses over [1e-40, 2^25]): r to 1e-15 absolute and relative for r < 1/2,
    1 - r to 1e-12 relative."""
    import sg_oracles as O

    lam = np.concatenate([[0.0], 10.0 ** np.linspace(-40, np.log10(2.0 ** 25), 299)])
    r, e = C.banerjee_axis_length64(lam)
    r2, e2 = O.banerjee_axis_length(lam)
    np.testing.assert_allclose(r, r2, rtol=1e-15, atol=1e-15)
    small = r2 < 0.5
    np.testing.assert_allclose(r[small], r2[small], rtol=1e-13, atol=0)
    np.testing.assert_allclose(e[~small], e2[~small], rtol=1e-12)


def test_total_case_count():
    """>= 1e5 device cases over the suite (runs last; skipped if only part of the module ran)."""
    expected = {"sg_integral", "hemisphere", "psi_accurate", "psi_sg_cosine", "axis_length", "sharpness", "product",
                "product_integral_False", "product_integral_True", "brdf_correlated", "brdf_separable"}
    for p in SHADING:
        m, s = p.values
        expected |= {f"shading_{m}_{s}", f"linearity_{m}_{s}", f"distance_{m}_{s}"}
    if not expected <= RAN:
        pytest.skip(f"only part of the module ran (missing {sorted(expected - RAN)[:3]}...)")
    total = sum(C.CASES.values())
    assert total >= 100_000, dict(C.CASES)

"""The stability suite (issue 5): hard cases (test_hard_cases.py) and batched hypothesis properties
(test_properties.py) of the device's SG math through vsgl_cl.sgmath.

- tests/ goes on sys.path, so `import sg_oracles` / `import oracles` work as in the other tests and
  the helpers here import as `stability.checks` / `stability.shading_oracle` (also from
  bench/stress_sgmath.py).
- Hypothesis profiles, chosen with VSGL_HYPOTHESIS_PROFILE (default "ci"):
  "ci": 16 examples per property, each a batch of 4096 device cases (> 1e5 cases in all, well
        under a minute), derandomised so CI always runs the same batches;
  "stress": 400 random examples per property (8.7e7 cases over the suite, ~10 minutes here;
            bench/stress_sgmath.py runs the same checks without hypothesis).
  They are registered here and applied by the property tests themselves, not loaded globally,
  so other test modules keep their own hypothesis settings.
"""
import os
import sys

from hypothesis import HealthCheck, settings

_TESTS = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)

_COMMON = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
               print_blob=True)
settings.register_profile("ci", max_examples=16, derandomize=True, database=None, **_COMMON)
settings.register_profile("stress", max_examples=400, **_COMMON)

PROFILE_ENV = "VSGL_HYPOTHESIS_PROFILE"


def pytest_terminal_summary(terminalreporter):
    """Case counts of the property checks and the known device problems they met."""
    checks = sys.modules.get("stability.checks")
    if checks is None or not checks.CASES:
        return
    tr = terminalreporter
    tr.section("stability suite")
    total = sum(checks.CASES.values())
    tr.write_line(f"{total:,} device cases in {len(checks.CASES)} property checks "
                  f"(profile {os.environ.get(PROFILE_ENV, 'ci')!r})")
    for name, n in sorted(checks.CASES.items()):
        tr.write_line(f"  {n:>12,}  {name}")
    seen = getattr(checks, "KNOWN_SEEN", {})
    if seen:
        tr.write_line("known device problems met (checks.KNOWN: below FLT_MIN intermediates and saturation, documented):")
        for kid, (count, example) in sorted(seen.items()):
            tr.write_line(f"  {kid}: {count} cases; e.g. {example[:400]}")

#!/usr/bin/env python3
"""Stress run of the stability suite's property checks (tests/stability/checks.py, the same code the
hypothesis tests in tests/stability/test_properties.py run): every sgmath function and shade_points
variant over its whole valid domain, 10^7 cases by default, in fixed-size batches (one device call
per batch; PoCL builds one launch configuration per global size, so the size never changes).

Reports per check the cases run, the violations (with the exact float32 inputs of the worst
offenders), the known device problems met (checks.KNOWN; each has a strict-xfail case in
tests/stability/test_hard_cases.py) and the worst error/bound ratio and relative error of every
accuracy check. Exit status 1 on any violation, known problems included unless --ignore-known.

    python bench/stress_sgmath.py                    # 1e7 cases
    python bench/stress_sgmath.py --cases 1e6 --only shading --json out.json
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))

from stability import checks as C  # noqa: E402


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cases", type=float, default=1e7, help="total cases over all checks (default 1e7)")
    p.add_argument("--batch", type=int, default=65536, help="cases per device call (default 65536, a multiple of 64)")
    p.add_argument("--seed", type=int, default=None, help="base seed (default: random, printed)")
    p.add_argument("--only", default="", help="run only the checks whose name contains this")
    p.add_argument("--ignore-known", action="store_true", help="exit 0 when only known device problems occur")
    p.add_argument("--json", default=None, help="also write the results to this JSON file")
    p.add_argument("--no-progress", action="store_true", help="no tqdm progress bar")
    a = p.parse_args(argv)
    if a.batch < 64 or a.batch % 64:
        p.error("--batch: must be a multiple of 64, at least 64")
    if a.cases <= 0:
        p.error("--cases: must be > 0")
    return a


def run(args):
    checks = [(name, fn) for name, fn in C.all_checks() if args.only in name]
    if not checks:
        raise SystemExit(f"--only {args.only!r}: no check matches")
    seed = args.seed if args.seed is not None else int(np.random.SeedSequence().entropy % (2 ** 63))
    total = int(args.cases)
    share = -(-total // len(checks))
    reports = {name: C.Report(name) for name, _ in checks}
    times = {name: 0.0 for name, _ in checks}
    try:
        from tqdm import tqdm
        bar = tqdm(total=share * len(checks), unit="case", unit_scale=True, disable=args.no_progress,
                   dynamic_ncols=True)
    except ImportError:  # pragma: no cover
        bar = None
    ss = np.random.SeedSequence(seed)
    pending = list(checks)
    while pending:
        nxt = []
        for name, fn in pending:
            rep = reports[name]
            if rep.cases >= share:
                continue
            rng = np.random.default_rng(ss.spawn(1)[0])
            t = time.perf_counter()
            r = fn(rng, args.batch)
            times[name] += time.perf_counter() - t
            before = rep.cases
            rep.merge(r)
            if bar is not None:
                bar.update(min(rep.cases, share) - min(before, share))
                bar.set_postfix_str(name[:40])
            if rep.cases < share:
                nxt.append((name, fn))
        pending = nxt
    if bar is not None:
        bar.close()
    return seed, reports, times


def summarize(seed, reports, times, args):
    lines = [f"stress_sgmath: seed {seed}, batch {args.batch}, {sum(r.cases for r in reports.values()):,} cases "
             f"in {sum(times.values()):.1f} s"]
    bad = known = 0
    for name, rep in reports.items():
        status = "ok" if not rep.violations and not rep.known else "VIOLATIONS" if rep.violations else "known only"
        lines.append(f"\n== {name}: {rep.cases:,} cases, {times[name]:.1f} s, {status}")
        for label, (ratio, rel, detail) in sorted(rep.worst.items()):
            lines.append(f"   worst err/bound {ratio:9.3g}  worst rel err {rel:9.3g}  {label}")
        for kid, (count, example) in sorted(rep.known.items()):
            known += count
            lines.append(f"   KNOWN {kid}: {count} cases; e.g. {example[:600]}")
        for v in rep.violations:
            bad += 1
            lines.append("   " + v.replace("\n", "\n   ")[:3000])
    lines.append("")
    if bad:
        lines.append(f"FAIL: {bad} violation reports")
    if known:
        lines.append(f"{'FAIL' if not args.ignore_known else 'note'}: {known} cases hit known device problems:")
        for kid, text in C.KNOWN.items():
            if any(kid in r.known for r in reports.values()):
                lines.append(f"  {kid}: {text}")
    if not bad and not known:
        lines.append("OK: no violations")
    return "\n".join(lines), bad, known


def main(argv=None):
    args = parse_args(argv)
    seed, reports, times = run(args)
    text, bad, known = summarize(seed, reports, times, args)
    print(text)
    if args.json:
        out = {"seed": seed, "batch": args.batch, "checks": {
            name: {"cases": r.cases, "seconds": times[name], "violations": r.violations,
                   "known": {k: {"cases": c, "example": e} for k, (c, e) in r.known.items()},
                   "worst": {k: {"ratio": a, "rel": b, "at": d} for k, (a, b, d) in r.worst.items()}}
            for name, r in reports.items()}, "known_problems": C.KNOWN}
        tmp = args.json + ".tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)
        os.replace(tmp, args.json)
    return 1 if bad or (known and not args.ignore_known) else 0


if __name__ == "__main__":
    sys.exit(main())

"""What got slower: two `bench_station.py --json` results compared, variant by variant.

    python benchmarks/compare.py benchmarks/baseline.json new.json [--tolerance 0.15]

Prints every real-time factor and every system's median cost per tick that moved by more
than the tolerance (relative), slower first; exits 1 when something got slower, so a script
can stop on it. A regression guard, not a timed test: run it on a quiet machine and read
the load averages both files record.
"""
from __future__ import annotations

import argparse
import json
import sys


def changes(old: dict, new: dict, tolerance: float) -> list[tuple[float, str]]:
    """(relative slow-down, description) of every figure that moved by more than `tolerance`."""
    out = []
    for diagram, result in new["diagrams"].items():
        before = old["diagrams"].get(diagram)
        if before is None:
            continue
        for variant, row in result["variants"].items():
            was = before["variants"].get(variant)
            if was is None:
                continue
            slower = was["real_time_factor"] / row["real_time_factor"] - 1.0
            if abs(slower) > tolerance:
                out.append((slower, f"{diagram} {variant}: real-time factor "
                                    f"{was['real_time_factor']:.2f} -> {row['real_time_factor']:.2f}"))
            for system, cost in row["systems"].items():
                if system in was["systems"]:
                    prior = was["systems"][system]["median_us"]
                    slower = cost["median_us"] / prior - 1.0 if prior > 0 else 0.0
                    if abs(slower) > tolerance:
                        out.append((slower, f"{diagram} {variant} {system}: {prior:.0f} -> "
                                            f"{cost['median_us']:.0f} µs per tick"))
    return sorted(out, reverse=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old")
    parser.add_argument("new")
    parser.add_argument("--tolerance", type=float, default=0.15, help="relative change reported")
    args = parser.parse_args()
    with open(args.old) as f:
        old = json.load(f)
    with open(args.new) as f:
        new = json.load(f)
    for name, data in (("old", old), ("new", new)):
        print(f"{name}: load average {data['machine']['load_average']}, cpu_count {data['machine']['cpu_count']}")
    found = changes(old, new, args.tolerance)
    for slower, text in found:
        print(f"{'slower' if slower > 0 else 'faster'} {abs(slower):5.0%}  {text}")
    if not found:
        print(f"nothing moved by more than {args.tolerance:.0%}")
    return 1 if any(slower > 0 for slower, _ in found) else 0


if __name__ == "__main__":
    sys.exit(main())

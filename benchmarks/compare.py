"""What got slower: two `bench_station.py --json` results compared, variant by variant.

    python benchmarks/compare.py benchmarks/baseline.json new.json [--tolerance 0.15] [--absolute]

Prints every stack's cost and every system's median cost per tick that moved by more than the
tolerance (relative), slower first; exits 1 when something got slower, so a script can stop on
it. A regression guard, not a timed test.

By default each figure is taken relative to the plant alone of its own run (the diagram's
`plant` variant, Drake's C++ only): a stack's wall time over the plant's (`ratio_to_plant`), a
system's cost per tick times the plant's real-time factor. The plant is the machine's yardstick:
on this shared host, a neighbour's load slows every figure of a run alike, and the load average
inside the machine does not show it. `--absolute` compares the raw real-time factors and µs.
Runs on two CPU models (each run records its own) are compared all the same, with a note.
"""
from __future__ import annotations

import argparse
import json
import sys


def _speed(result: dict, absolute: bool) -> float:
    """The speed of the machine in run `result`: its plant alone's real-time factor (1 when `absolute`
    or the run has no plant variant). Costs are scaled by it."""
    plant = result["variants"].get("plant")
    return 1.0 if absolute or plant is None else plant["real_time_factor"]


def cpu(run: dict) -> str:
    """The CPU model a `bench_station.py` run recorded ("CPU not recorded" in runs from before it did)."""
    return run["machine"].get("cpu", "CPU not recorded")


def changes(old: dict, new: dict, tolerance: float, absolute: bool = False) -> list[tuple[float, str]]:
    """(relative slow-down, description) of every figure that moved by more than `tolerance`;
    relative to each run's plant alone unless `absolute`."""
    out = []
    unit = "µs per tick" if absolute else "µs per tick, at the plant's speed of the old run"
    for diagram, result in new["diagrams"].items():
        before = old["diagrams"].get(diagram)
        if before is None:
            continue
        speed_was, speed = _speed(before, absolute), _speed(result, absolute)
        for variant, row in result["variants"].items():
            was = before["variants"].get(variant)
            if was is None or (variant == "plant" and not absolute):
                continue
            # wall time per simulated second, in the plant's units unless absolute
            cost_was, cost = speed_was / was["real_time_factor"], speed / row["real_time_factor"]
            slower = cost / cost_was - 1.0
            if abs(slower) > tolerance:
                figure = "real-time factor" if absolute else "wall time / the plant's"
                value_was, value = ((was["real_time_factor"], row["real_time_factor"]) if absolute
                                    else (cost_was, cost))
                out.append((slower, f"{diagram} {variant}: {figure} {value_was:.2f} -> {value:.2f}"))
            for system, timing in row["systems"].items():
                if system not in was["systems"]:
                    continue
                prior = was["systems"][system]["median_us"]
                scaled = timing["median_us"] * speed / speed_was
                slower = scaled / prior - 1.0 if prior > 0 else 0.0
                if abs(slower) > tolerance:
                    out.append((slower, f"{diagram} {variant} {system}: {prior:.0f} -> {scaled:.0f} {unit}"))
    return sorted(out, reverse=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old")
    parser.add_argument("new")
    parser.add_argument("--tolerance", type=float, default=0.15, help="relative change reported")
    parser.add_argument("--absolute", action="store_true",
                        help="raw real-time factors and µs, not relative to each run's plant alone")
    args = parser.parse_args()
    with open(args.old) as f:
        old = json.load(f)
    with open(args.new) as f:
        new = json.load(f)
    for name, data in (("old", old), ("new", new)):
        plants = ", ".join(f"{diagram} {result['variants']['plant']['real_time_factor']:.1f}x"
                           for diagram, result in data["diagrams"].items() if "plant" in result["variants"])
        print(f"{name}: {cpu(data)}; the plant alone at {plants}; load average {data['machine']['load_average']}")
    if cpu(old) != cpu(new):
        print("note: the two runs' CPUs differ (or one is not recorded); the plant is a yardstick on one "
              "CPU model, and across models C++ physics and Python code need not slow alike")
    found = changes(old, new, args.tolerance, args.absolute)
    for slower, text in found:
        print(f"{'slower' if slower > 0 else 'faster'} {abs(slower):5.0%}  {text}")
    if not found:
        print(f"nothing moved by more than {args.tolerance:.0%}")
    return 1 if any(slower > 0 for slower, _ in found) else 0


if __name__ == "__main__":
    sys.exit(main())

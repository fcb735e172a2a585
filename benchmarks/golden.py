"""The golden compare: 8 runs of the built-in diagrams whose logs, summaries and learned states
must stay bit for bit through a refactoring.

    python benchmarks/golden.py capture DIR     # run the 8 cases with the code on sys.path into DIR
    python benchmarks/golden.py compare A B     # every array, summary and learned state equal?

To capture the code before a change, check it out beside (`git worktree add /tmp/base HEAD`)
and put it first on the path: `PYTHONPATH=/tmp/base python benchmarks/golden.py capture ...`.
Wall times (`wall_time_s`, `real_time_factor`) and the learned state's echo of the scenario
(`scenario_fields`) are left out of the compare; the rest must be identical, NaN where NaN. Exit 0: all equal; 1: the first differences are printed.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

# (case, diagram, trials, extra arguments): every law, modes, contact handling, two trials of learning.
CASES = (
    ("multi_collision_avic", "multi_collision", 2, ()),
    ("impactless_avic", "impactless", 1, ()),
    ("wall_friction_impedance", "wall_friction", 1, ()),
    ("wall_friction_mrac", "wall_friction", 1, ("--controller", "mrac")),
    ("wall_friction_aic", "wall_friction", 1, ("--controller", "aic")),
    ("wall_friction_bac", "wall_friction", 2, ("--controller", "bac")),
    ("porridge_avic", "porridge", 1, ()),
    ("sliding_surfaces_avic", "sliding_surfaces", 1, ("--controller", "avic", "--set", "mode_detection.enabled=true")),
)
TIMINGS = ("wall_time_s", "real_time_factor")


def capture(out: Path, jobs: int) -> int:
    out.mkdir(parents=True, exist_ok=True)

    def run(case) -> tuple[str, int, str]:
        name, diagram, trials, extra = case
        done = subprocess.run([sys.executable, "-m", "drake_avic.cli", "run", diagram, "--trials", str(trials),
                               "--out", str(out / name), "-q", *extra], capture_output=True, text=True)
        return name, done.returncode, done.stderr.strip().splitlines()[-1:] and done.stderr.strip().splitlines()[-1]

    with ThreadPoolExecutor(jobs) as pool:
        for name, code, last in pool.map(run, CASES):
            print(f"{name}: exit {code} {last or ''}", flush=True)
    return 0


def _json(path: Path):
    data = json.loads(path.read_text())
    for trial in data.get("trials", []) if isinstance(data, dict) else []:
        for key in TIMINGS:
            trial.pop(key, None)
    if path.name.startswith("learned_state"):
        data.pop("scenario_fields", None)    # the scenario's echo (its form may change), not what was learned
    return data


def compare(a: Path, b: Path) -> int:
    differences = []
    for name, *_ in CASES:
        for path in sorted((a / name).rglob("*")):
            rel = path.relative_to(a)
            other = b / rel
            if path.suffix not in (".json", ".npz"):
                continue
            if not other.exists():
                differences.append(f"{rel}: missing in {b}")
            elif path.suffix == ".json":
                if _json(path) != _json(other):
                    differences.append(f"{rel}: differs")
            else:
                x, y = np.load(path), np.load(other)
                if set(x.files) != set(y.files):
                    differences.append(f"{rel}: signals {sorted(set(x.files) ^ set(y.files))} in one only")
                for key in sorted(set(x.files) & set(y.files)):
                    if x[key].shape != y[key].shape or not np.array_equal(x[key], y[key], equal_nan=True):
                        differences.append(f"{rel}[{key}]: differs")
    for line in differences[:40]:
        print(line)
    print("identical" if not differences else f"{len(differences)} differences")
    return 1 if differences else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    cap = sub.add_parser("capture")
    cap.add_argument("out", type=Path)
    cap.add_argument("--jobs", type=int, default=1)
    cmp_ = sub.add_parser("compare")
    cmp_.add_argument("a", type=Path)
    cmp_.add_argument("b", type=Path)
    args = parser.parse_args()
    return capture(args.out, args.jobs) if args.command == "capture" else compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())

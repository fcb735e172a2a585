"""The learning code and the baselines' laws load no Drake (design.md, "Layout")."""
import pkgutil
import subprocess
import sys

import drake_avic.baselines
import drake_avic.learning

PURE = [f"drake_avic.learning.{m.name}" for m in pkgutil.iter_modules(drake_avic.learning.__path__)]
PURE += [f"drake_avic.baselines.{m.name}" for m in pkgutil.iter_modules(drake_avic.baselines.__path__)]
PURE += ["drake_avic.laws.avic", "drake_avic.laws.hybrid", "drake_avic.laws.transition"]


def test_learning_and_the_laws_import_without_drake():
    code = ("import importlib, sys\n"
            f"for name in {PURE!r}:\n"
            "    importlib.import_module(name)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'pydrake'))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert len(PURE) > 15
    assert out.strip() == "[]", out

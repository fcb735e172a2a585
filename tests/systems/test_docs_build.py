"""`make docs` builds without a warning (Sphinx's own check of every internal link between the
pages and of every docstring autodoc reads), every module and LeafSystem is in the reference,
and `.. pydrake_system::` renders its ports. (The pages' relative links: tests/unit/test_docs.py.)"""
from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


def sphinx(source: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    """`make docs`' command (warnings as errors), from scratch, into `out`."""
    return subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-E", "-q", "-b", "html",
                           "-d", str(out / ".doctrees"), *extra, str(source), str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)


def test_docs_build_without_warnings(tmp_path):
    done = sphinx(DOCS, tmp_path)
    assert done.returncode == 0, done.stderr[-6000:]
    assert not done.stderr.strip(), done.stderr[-6000:]
    # Every public module is in the API reference (a module that failed to import is a warning).
    index = (tmp_path / "py-modindex.html").read_text()
    for module in ("drake_avic.closed_loop", "drake_avic.station", "drake_avic.controllers", "drake_avic.runner",
                   "drake_avic.learned", "drake_avic.config", "drake_avic.systems.mode_detector",
                   "drake_avic.core.laws.avic", "drake_avic.core.estimators.igmm", "drake_avic.core.motion.plan",
                   "drake_avic.core.events.mode_detection"):
        assert f">{module}<" in index, module
    # ... and every LeafSystem is, its class and its methods (undocumented ones too).
    systems = (tmp_path / "api" / "systems.html").read_text()
    for path in sorted((ROOT / "drake_avic" / "systems").glob("*.py")):
        for name in re.findall(r"^class (\w+)\((?:LeafSystem|Diagram)\)", path.read_text(), re.M):
            assert f'id="drake_avic.systems.{path.stem}.{name}"' in systems, name
    for page in sorted(DOCS.glob("*.md")):
        assert (tmp_path / f"{page.stem}.html").exists(), page.name


def test_pydrake_system_renders_the_ports_and_rejects_a_malformed_block(tmp_path):
    source = tmp_path / "src"
    source.mkdir()
    (source / "conf.py").write_text(f"import sys\nsys.path.insert(0, {str(DOCS / '_ext')!r})\n"
                                    "extensions = ['pydrake_system']\n")
    block = textwrap.dedent("""\
        Good
        ====

        .. pydrake_system::

            name: ModeDetector
            input_ports:
            - measured_force
            - tool_velocity
            output_ports:
            - mode
        """)
    (source / "index.rst").write_text(block)
    done = sphinx(source, tmp_path / "out")
    assert done.returncode == 0, done.stderr
    html = (tmp_path / "out" / "index.html").read_text()
    # the block: inputs into the system's box on the left, outputs out of it on the right
    assert "measured_force ──▶│" in html and "tool_velocity  ──▶│" in html and "│──▶ mode" in html, html
    assert "ModeDetector" in html

    (source / "index.rst").write_text(block.replace("output_ports:", "outputs:"))
    done = sphinx(source, tmp_path / "bad")
    assert done.returncode != 0 and "pydrake_system: unknown keys ['outputs']" in done.stderr, done.stderr

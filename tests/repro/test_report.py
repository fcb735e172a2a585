"""`drake-avic reproduce all`: one report of every experiment, each section from its own run.

The real `reproduce all --quick` runs once per session (conftest.quick_reproduction, shared
with the experiments' quick tests); the report's machinery (failures, HTML) is also tested
on small stand-in experiment modules.
"""
import base64
import json
import logging
import re
import sys
import types

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from conftest import experiment_status  # noqa: E402
from drake_avic.cli import main  # noqa: E402
from drake_avic.experiments.registry import EXPERIMENTS  # noqa: E402
from drake_avic.experiments import report  # noqa: E402


def _tables(md: str) -> list[list[str]]:
    """Every pipe table of a markdown text, as its lines."""
    tables, current = [], []
    for line in md.splitlines():
        if line.startswith("|"):
            current.append(line)
        elif current:
            tables.append(current)
            current = []
    return tables + ([current] if current else [])


def test_reproduce_all_quick_reports_every_experiment_from_its_own_run(quick_reproduction):
    out = quick_reproduction
    summary = json.loads((out / "report.json").read_text())
    assert summary["final"] and summary["quick"] and summary["pending"] == []
    assert [e["name"] for e in summary["experiments"]] == list(EXPERIMENTS)
    text = (out / "report.md").read_text()
    page = (out / "report.html").read_text()
    assert "nan" not in text.lower()
    for name in EXPERIMENTS:
        entry = experiment_status(out, name)
        assert f"## {name.upper()}" in text and report.HYPOTHESES[name] in text
        own = (out / name / f"{name}.md").read_text()
        # every table of the experiment's own report is in the report, row for row
        tables = _tables(own)
        assert tables, name
        for table in tables:
            block = "\n".join(table)
            assert block in text, (name, table[0])
        # every target, met or missed, with this run's numbers
        assert entry["targets"], name
        for t in entry["targets"]:
            assert f"| {report._cell(t['name'])} | {'✅ met' if t['met'] else '❌ missed'} | " \
                   f"{report._cell(t['detail'])} |" in text
        # every figure linked into its folder and inlined in the HTML
        for figure in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", own):
            assert f"]({name}/{figure})" in text, figure
            data = base64.b64encode((out / name / figure).read_bytes()).decode()
            assert f"data:image/png;base64,{data}" in page, figure
    # the wall time is reported (a figure, not a test: the machine is shared)
    assert summary["total_wall_time_s"] == pytest.approx(sum(e["wall_time_s"] for e in summary["experiments"]),
                                                         rel=0.05)
    assert f"{summary['total_wall_time_s'] / 60:.1f} min" in text
    assert page.count("<table>") == text.count("\n|---")


def _fake(name: str, fail: bool = False, value: float = 1.25):
    module = types.ModuleType(f"fake_{name}")

    def run(out_dir, quick=False, workers=2):
        out_dir.mkdir(parents=True, exist_ok=True)
        if fail:
            raise RuntimeError(f"{name} broke")
        fig, ax = plt.subplots(figsize=(2, 2))
        ax.plot([0, 1], [0, value])
        fig.savefig(out_dir / "fig.png")
        plt.close(fig)
        return {"value": value, "quick": quick}

    module.run = run
    module.targets = lambda n: [("value below 2", n["value"] < 2, f"{n['value']:.2f} < 2"),
                                ("quick run", n["quick"], str(n["quick"]))]
    module.markdown = lambda n: (f"## {name}: stand-in\n\n| x | note |\n|---|---|\n| {n['value']} | a\\|b <i> |\n\n"
                                 "![](fig.png)\n\nTargets:\n\n- ✅ value below 2\n")
    return module


def test_a_failing_experiment_is_reported_and_the_others_still_run(tmp_path, caplog):
    modules = {"h1": _fake("h1"), "h2": _fake("h2", fail=True), "h3": _fake("h3", value=2.5)}
    with caplog.at_level(logging.INFO, logger=report.__name__):
        summary = report.run_all(tmp_path, quick=True, experiments=("h1", "h2", "h3"),
                                 importer=modules.__getitem__)
    assert [e["status"] for e in summary["experiments"]] == ["ok", "failed", "ok"]
    assert "RuntimeError: h2 broke" in summary["experiments"][1]["error"]
    text = (tmp_path / "report.md").read_text()
    assert "The experiment failed" in text and "h2 broke" in text
    assert "| value below 2 | ✅ met | 1.25 < 2 |" in text          # h1
    assert "| value below 2 | ❌ missed | 2.50 < 2 |" in text       # h3: from its own numbers
    assert "| H2 | **failed** |" in text and "| H1 | 2/2 targets met |" in text
    assert "- ✅ value below 2" not in text          # the modules' own target lists are replaced by the tables
    assert "![](h1/fig.png)" in text and "![](h3/fig.png)" in text
    log = caplog.text
    assert "h2 (2/3): FAILED" in log and "h3 (3/3): done" in log and "total" in log
    page = (tmp_path / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 2
    assert "a|b &lt;i&gt;" in page and "<i>" not in page        # escaped, with the escaped pipe restored
    assert json.loads((tmp_path / "report.json").read_text())["experiments"][1]["status"] == "failed"


def test_the_report_is_written_after_each_experiment(tmp_path):
    seen = []

    def importer(name):
        if name == "h2":    # h1 is done by now: its report is on disk, h2 still pending
            seen.append((tmp_path / "report.md").read_text())
        return _fake(name)

    report.run_all(tmp_path, experiments=("h1", "h2"), importer=importer)
    assert "In progress" in seen[0] and "still to run: h2" in seen[0] and "## H1" in seen[0]
    assert "In progress" not in (tmp_path / "report.md").read_text()


def test_the_progress_display_ticks_while_an_experiment_runs(tmp_path, caplog):
    slow = _fake("h1")
    inner = slow.run

    def run(out_dir, quick=False, workers=2):
        import time
        time.sleep(0.35)
        return inner(out_dir, quick, workers)

    slow.run = run
    with caplog.at_level(logging.INFO, logger=report.__name__):
        report.run_all(tmp_path, experiments=("h1",), importer=lambda n: slow, heartbeat_s=0.1)
    assert caplog.text.count("h1 (1/1): running") >= 2


def test_bad_experiment_lists_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="twice"):
        report.run_all(tmp_path, experiments=("h1", "h1"), importer=lambda n: _fake(n))
    with pytest.raises(ValueError, match="no experiments"):
        report.run_all(tmp_path, experiments=())
    with pytest.raises(ValueError, match="not an experiment name"):
        report.import_experiment("../h1")
    summary = report.run_all(tmp_path, experiments=("nosuch",))
    assert summary["experiments"][0]["status"] == "failed" and "nosuch" in summary["experiments"][0]["error"]


def test_markdown_to_html_subset():
    md = ("# Title\n\nSome **bold** and `x < 1` text\nwrapped.\n\n- one\n- two [link](http://a.b)\n\n"
          "| a | b |\n|---|---:|\n| 1.5 | 2 mm |\n\n```\nif a < b:\n```\n")
    page = report.markdown_to_html(md, title="t")
    assert "<h1>Title</h1>" in page
    assert "<p>Some <strong>bold</strong> and <code>x &lt; 1</code> text wrapped.</p>" in page
    assert "<ul>\n<li>one</li>\n<li>two <a href=\"http://a.b\">link</a></li>\n</ul>" in page
    assert "<tr><th>a</th><th>b</th></tr>" in page and '<td class="n">1.5</td><td class="n">2 mm</td>' in page
    assert "<pre>if a &lt; b:</pre>" in page
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")


def test_reproduce_one_experiment_from_the_command_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "drake_avic.experiments.h3", _fake("h3"))
    assert main(["reproduce", "h3", "--quick", "--out", str(tmp_path / "h3")]) == 0
    out = capsys.readouterr().out
    assert "met  value below 2: 1.25 < 2" in out and "met  quick run: True" in out


def test_reproduce_all_from_the_command_line_fails_when_an_experiment_fails(tmp_path, monkeypatch):
    fakes = {name: _fake(name, fail=(name == EXPERIMENTS[-1])) for name in EXPERIMENTS}
    monkeypatch.setattr(report, "import_experiment", fakes.__getitem__)
    assert main(["reproduce", "all", "--quick", "--out", str(tmp_path)]) == 1
    assert (tmp_path / "report.html").exists()


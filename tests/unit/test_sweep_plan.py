"""Planning a sweep (no simulation): the cells of grid, random, controller and seed axes; the
table; the figure from a table; bad axes told in one line."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from drake_avic.cli import main
from drake_avic.config import ScenarioError
from drake_avic.experiments import sweep
from drake_avic.io import plots
from drake_avic.io.resources import builtin_diagrams

TEXT = builtin_diagrams()["sliding_surfaces"].read_text()


def test_values_split_at_top_level_commas_only():
    assert sweep.split_values("0.2, 0.4,0.6") == ["0.2", "0.4", "0.6"]
    assert sweep.split_values("[0.5,0,0.3],[0.6,0,0.3]") == ["[0.5,0,0.3]", "[0.6,0,0.3]"]


def test_cells_are_the_product_of_grid_random_controllers_and_seeds():
    spec = sweep.plan_sweep(TEXT, "s.yaml", grid=["surfaces[1].friction=0.2,0.4", "table.friction=0.3,0.5"],
                            random=["surfaces[0].friction=0.1:0.2"], samples=3, seeds=2,
                            controllers=["avic", "impedance"], overrides=["trials=2"])
    assert len(spec.cells) == 2 * 2 * 3 * 2 * 2
    assert [c["id"] for c in spec.cells[:3]] == ["0000", "0001", "0002"]
    first = spec.cells[0]
    assert first["values"] == {"surfaces[1].friction": "0.2", "table.friction": "0.3",
                               "surfaces[0].friction": spec.axes[2].values[0]}
    assert first["overrides"] == ["trials=2", "surfaces[1].friction=0.2", "table.friction=0.3",
                                  f"surfaces[0].friction={spec.axes[2].values[0]}", "seed=0"]
    assert [c["seed"] for c in spec.cells[:4]] == [0, 1, 0, 1]
    assert [c["controller"] for c in spec.cells[:4]] == ["avic", "avic", "impedance", "impedance"]
    drawn = [float(v) for v in spec.axes[2].values]
    assert len(set(drawn)) == 3 and all(0.1 <= v <= 0.2 for v in drawn)
    # drawn jointly: the random values go with every grid point unchanged
    assert {c["values"]["surfaces[0].friction"] for c in spec.cells} == set(spec.axes[2].values)


def test_the_spec_round_trips_through_sweep_json(tmp_path):
    spec = sweep.plan_sweep(TEXT, "s.yaml", grid=["surfaces[1].friction=0.2,0.4"], seeds=2, trials=3)
    sweep.write_spec(tmp_path, spec)
    assert sweep.read_spec(tmp_path) == spec


def test_bad_axes_are_one_line_errors():
    with pytest.raises(ScenarioError, match=r"index 5 out of range"):
        sweep.plan_sweep(TEXT, "s.yaml", grid=["surfaces[5].friction=0.2"])
    with pytest.raises(ScenarioError, match="surfaces\\[1\\].friction"):
        sweep.plan_sweep(TEXT, "s.yaml", grid=["surfaces[1].friction=0.2,-1"])
    with pytest.raises(sweep.SweepError, match="--samples"):
        sweep.plan_sweep(TEXT, "s.yaml", random=["table.friction=0.1:0.5"])
    with pytest.raises(sweep.SweepError, match="LOW must be below HIGH"):
        sweep.plan_sweep(TEXT, "s.yaml", random=["table.friction=0.5:0.1"], samples=2)
    with pytest.raises(sweep.SweepError, match="unknown"):
        sweep.plan_sweep(TEXT, "s.yaml", controllers=["avc"])
    with pytest.raises(sweep.SweepError, match="swept twice"):
        sweep.plan_sweep(TEXT, "s.yaml", grid=["table.friction=0.1", "table.friction=0.2"])


def test_the_command_tells_bad_input_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["sweep", "sliding_surfaces", "--grid", "surfaces[5].friction=0.2", "--out", str(out)]) == 2
    assert "index 5 out of range" in capsys.readouterr().err and not out.exists()
    assert main(["sweep", "--resume", str(tmp_path), "--grid", "table.friction=0.1"]) == 2
    assert "give no SCENARIO" in capsys.readouterr().err
    assert main(["sweep", "--resume", str(tmp_path)]) == 2
    assert "no readable sweep.json" in capsys.readouterr().err
    for command in (["sweep", "sliding_surfaces"], ["reproduce", "h1"]):
        assert main([*command, "--workers", "0", "--out", str(out)]) == 2
        assert "--workers: must be >= 1" in capsys.readouterr().err
        assert main([*command, "--workers", "2", "--address", "127.0.0.1:1", "--out", str(out)]) == 2
        assert "give one" in capsys.readouterr().err
    assert not out.exists()


def _records(spec):
    """Stand-in cell records: tracking error = friction x (1 for avic, 2 for impedance) + seed/100."""
    out = {}
    for cell in spec.cells:
        f = float(cell["values"]["surfaces[1].friction"])
        gain = 1.0 if cell["controller"] == "avic" else 2.0
        trial = {"trial": 1, **{k: 0.0 for k in sweep.METRICS}, "failure": None,
                 "tracking_error_rms_m": gain * f + cell["seed"] / 100, "peak_force_N": 10.0}
        out[cell["id"]] = {"status": "ok", "error": "", "attempts": 1, "worker": "w", "wall_time_s": 1.0,
                           "trials": [trial]}
    return out


def test_the_table_and_its_figure(tmp_path):
    spec = sweep.plan_sweep(TEXT, "s.yaml", grid=["surfaces[1].friction=0.2,0.4"], seeds=3,
                            controllers=["avic", "impedance"])
    records = _records(spec)
    records["0005"] = {"status": "error", "error": "ScenarioError: x", "attempts": 2, "worker": "", "trials": []}
    sweep.write_spec(tmp_path, spec)
    sweep.write_table(tmp_path, spec, records)
    with open(tmp_path / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12 and rows[0]["cell"] == "0000" and rows[5]["status"] == "error"
    assert rows[5]["trial"] == "" and rows[5]["error"] == "ScenarioError: x"
    assert list(rows[0])[:5] == ["cell", "controller", "seed", "surfaces[1].friction", "trial"]
    assert float(rows[2]["tracking_error_rms_m"]) == pytest.approx(0.2 + 0.02)
    fig = plots.sweep_figure(rows, [("surfaces[1].friction", False)], sweep.METRICS)
    (ax,) = [a for a in fig.axes if a.get_visible()]          # peak force is constant: not drawn
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert set(lines) == {"avic", "impedance"}
    np.testing.assert_allclose(lines["avic"].get_ydata(), [0.21, 0.41])         # median over seeds 0, 1, 2
    np.testing.assert_allclose(lines["impedance"].get_ydata(), [0.405, 0.81])  # at 0.2 seed 2 errored
    assert sweep.plot_sweep(tmp_path).stat().st_size > 10_000

"""Figures are written atomically: a failed write leaves the old file and no temporary."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from drake_avic.io.plots import save_figure  # noqa: E402


def _figure():
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    return fig


def test_save_figure_writes_the_png_and_nothing_else(tmp_path):
    path = save_figure(_figure(), tmp_path / "a.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["a.png"]
    assert not plt.get_fignums()                       # closed


def test_a_failed_save_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.xyz"
    path.write_bytes(b"old")
    with pytest.raises(ValueError, match="xyz"):       # matplotlib knows no .xyz format
        save_figure(_figure(), path)
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.xyz"]
    assert not plt.get_fignums()


# Three trials of `drake-avic run multi_collision --trials 3` (impact and peak forces, the
# contacts' largest std), trimmed to the fields the figure reads.
def _contact(name, std, impact=None, kind="collision", discovered=False, prior=None):
    return {"name": name, "kind": kind, "discovered": discovered, "recontact": False, "impact_force_N": impact,
            "estimate_std": [std] * 3, "prior_std": None if prior is None else [prior] * 3}


SUMMARY = {
    "scenario": "multi_collision", "nominal_duration_s": 8.0, "desired_impact_force_N": 8.0,
    "trials": [
        {"trial": 1, "duration_s": 19.38, "time_in_transition_s": 18.31, "peak_force_N": 31.6, "contacts": [
            _contact("table", 1.0e-3, 26.9, prior=0.3), _contact("wall", 1.0e-3, 10.2, prior=0.2),
            _contact("block", 1.0e-3, 16.1, prior=0.2),
            _contact("discovered_1", 1.0e-2, kind="impactless", discovered=True, prior=1.0e-2)]},
        {"trial": 2, "duration_s": 8.89, "time_in_transition_s": 3.72, "peak_force_N": 53.6, "contacts": [
            _contact("table", 7.5e-4, 12.5), _contact("wall", 7.5e-4, 10.2), _contact("block", 7.5e-4, 13.4),
            _contact("discovered_1", 1.0e-3, kind="impactless")]},
    ]}


def _lines(ax):
    return {ln.get_label(): ln for ln in ax.get_lines()}


def test_contact_learning_starts_from_the_prior_and_keeps_one_style_per_contact():
    from drake_avic.io.plots import contact_learning_figure

    fig = contact_learning_figure(SUMMARY)
    _, impacts, stds = fig.axes[:3]
    for name in ("table", "wall", "block"):
        a, b = _lines(impacts)[name], _lines(stds)[name]
        assert (a.get_color(), a.get_marker(), a.get_linestyle()) == (b.get_color(), b.get_marker(), b.get_linestyle())
        assert abs(b.get_xdata()[0]) < 0.2                      # trial 0: the prior
    assert _lines(stds)["table"].get_ydata()[0] == 0.3
    offsets = {name: _lines(stds)[name].get_xdata()[1] for name in ("table", "wall", "block")}
    assert len(set(offsets.values())) == 3                      # equal values stay apart
    label = "discovered_1: impactless, not expected, discovered in trial 1"
    assert label in _lines(stds) and len(_lines(stds)[label].get_xdata()) == 2   # no prior point
    peak = _lines(impacts)["peak force of the trial (the press after contact)"]
    assert list(peak.get_ydata()) == [31.6, 53.6]
    assert "target impact force (8 N)" in _lines(impacts)
    assert "force applied by the tool" in impacts.get_ylabel()
    assert len({ln.get_color() for ln in stds.get_lines()}) == 4
    plt.close(fig)


def _log():
    t = np.arange(0, 2.0, 0.001)
    step = lambda *ts: sum((t >= x).astype(float) for x in ts)[:, None]   # noqa: E731
    pose = np.zeros((len(t), 6))
    return {"t": t, "desired_pose": pose, "tool_pose": pose, "desired_velocity": np.zeros((len(t), 6)),
            "measured_force": np.tile([0.0, 0.0, 10.0], (len(t), 1)), "force_target": np.zeros((len(t), 3)),
            "force_axes": np.zeros((len(t), 3)), "stiffness": np.tile([1000.0] * 3 + [100.0] * 3, (len(t), 1)),
            "collision_count": step(0.5, 1.2), "transition_alpha": ((t > 0.4) & (t < 0.8)).astype(float)[:, None],
            "plan_time": 0.5 * t[:, None]}


def test_overview_marks_contacts_transitions_segments_and_labels_the_stiffness_axes():
    from drake_avic.io.plots import trial_figure

    fig = trial_figure(_log(), "test", segment_ends_s=[0.1, 0.3, 1.0])   # plan time: t / 2
    ax = fig.axes
    force = [ln for ln in ax[2].get_lines() if ln.get_label() == "Fz"][0]
    assert force.get_ydata()[0] == -10.0                         # the force the tool applies

    def vertical(color):
        return [float(ln.get_xdata()[0]) for ln in ax[1].get_lines()
                if ln.get_color() == color and list(ln.get_xdata()) == [ln.get_xdata()[0]] * 2]
    assert vertical("tab:red") == pytest.approx([0.5, 1.2], abs=1e-9)        # collision_count rises
    assert vertical("0.4") == pytest.approx([0.2, 0.6], abs=1e-9)            # the last end is left out
    assert len(ax[1].collections) == 1                                       # the transition phase
    texts = [t.get_text() for t in ax[0].texts]
    assert texts == ["contact 1", "contact 2"]
    legend = [t.get_text() for t in ax[0].get_legend().get_texts()]
    assert {"contact felt", "transition phase", "segment boundary"} <= set(legend)
    assert [t.get_text() for t in ax[3].get_legend().get_texts()] == ["Kx", "Ky", "Kz"]
    assert "translational" in ax[3].get_ylabel() and "rotational" in ax[4].get_ylabel()
    assert ax[0].get_legend().get_bbox_to_anchor().x0 > ax[0].get_window_extent().x1 - 1   # beside, not over
    plt.close(fig)


def test_a_diagram_is_drawn_with_a_box_per_system_and_its_feedback_in_grey():
    from matplotlib.patches import Rectangle
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Adder, PassThrough, ZeroOrderHold

    from drake_avic.io.plots import diagram_figure

    builder = DiagramBuilder()
    inlet = builder.AddNamedSystem("inlet", PassThrough(1))
    adder = builder.AddNamedSystem("adder", Adder(2, 1))
    gain = builder.AddNamedSystem("gain", ZeroOrderHold(0.1, 1))
    builder.ExportInput(inlet.get_input_port(), "u")
    builder.Connect(inlet.get_output_port(), adder.get_input_port(0))
    builder.Connect(adder.get_output_port(), gain.get_input_port())
    builder.Connect(gain.get_output_port(), adder.get_input_port(1))       # feedback
    builder.ExportOutput(gain.get_output_port(), "y")
    fig = diagram_figure(builder.Build(), "loop")
    ax = fig.axes[0]
    boxes = [p for p in ax.patches if isinstance(p, Rectangle)]
    assert sorted(b.get_x() for b in boxes) == pytest.approx([-1.0, 2.4, 5.8])   # one column each, in flow order
    texts = {t.get_text() for t in ax.texts}
    assert {"inlet", "adder", "gain", "PassThrough", "Adder", "ZeroOrderHold", "u", "exports y"} <= texts
    arrows = [matplotlib.colors.to_hex(a.arrow_patch.get_edgecolor()) for a in ax.texts
              if getattr(a, "arrow_patch", None) is not None]
    assert len(arrows) == 4                                       # u, inlet->adder, adder->gain, gain->adder
    assert arrows.count(matplotlib.colors.to_hex("0.55")) == 1    # the feedback
    plt.close(fig)

"""Figures are written atomically: a failed write leaves the old file and no temporary."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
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

"""MCAP export: every channel read back equals the log, exactly; units and nanosecond times."""
import json

import numpy as np
from mcap.reader import make_reader

from drake_avic.io.mcap_export import read_mcap, signal_units, write_mcap


def _log():
    t = np.arange(0, 0.05, 0.001)
    rng = np.random.default_rng(0)
    return {"t": t, "measured_force": rng.normal(size=(len(t), 3)) * 1e-7,
            "tool_pose": np.column_stack([t / 3, np.full((len(t), 5), np.pi)]),
            "collision_count": np.floor(t * 40)[:, None],
            "prediction_error": np.where(t > 0.02, 1e300, np.nan)[:, None]}


def test_the_round_trip_is_exact(tmp_path):
    log = _log()
    back = read_mcap(write_mcap(log, tmp_path / "log.mcap"))
    assert set(back) == set(log)
    np.testing.assert_allclose(back["t"], log["t"], rtol=0, atol=1e-9)
    for name in set(log) - {"t"}:
        assert back[name].dtype == np.float64
        np.testing.assert_array_equal(back[name], log[name])     # NaN == NaN here; bit-exact otherwise


def test_channels_carry_names_units_and_nanosecond_times(tmp_path):
    log = _log()
    with open(write_mcap(log, tmp_path / "log.mcap"), "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {f"/{n}" for n in log if n != "t"}
        pose = channels["/tool_pose"]
        assert pose.message_encoding == "json" and pose.metadata == {"units": "m,m,m,rad,rad,rad", "size": "6"}
        schema = summary.schemas[pose.schema_id]
        assert schema.encoding == "jsonschema"
        assert json.loads(schema.data)["properties"]["data"]["x-units"] == signal_units("tool_pose", 6)
        times = [m.log_time for _, c, m in reader.iter_messages() if c.topic == "/measured_force"]
    assert times == [round(t * 1e9) for t in log["t"]]
    assert summary.statistics.message_count == len(log["t"]) * (len(log) - 1)

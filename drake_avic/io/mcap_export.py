"""A trial's log (`trial_K/log.npz`) as an MCAP file that Foxglove opens.

One channel per logged signal, topic `/<signal>`, JSON encoding with a JSON schema: each
message is `{"data": [v0, v1, ...]}` (one row of the signal), its log time the sample time in
nanoseconds. The units of every component are in the schema (`description`, `x-units`) and in
the channel metadata (`units`, comma-separated). Values are float64 and survive the round trip
exactly (JSON numbers are written with Python's shortest repr); a non-finite value is written as
null and read back as NaN. In Foxglove, plot e.g. `/measured_force.data[2]`.
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Mapping

import numpy as np

from drake_avic.io import results

ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"

_XYZ_RPY = ("m", "m", "m", "rad", "rad", "rad")
_WRENCH = ("N", "N", "N", "N·m", "N·m", "N·m")
# Units of each logged signal's components (docs/formats.md, "Trial logs"); one entry for
# all components when they share it. The measured force is the environment's ON the tool.
SIGNAL_UNITS: dict[str, tuple[str, ...]] = {
    "desired_pose": _XYZ_RPY, "tool_pose": _XYZ_RPY,
    "desired_velocity": ("m/s",) * 3 + ("rad/s",) * 3, "tool_velocity": ("m/s",) * 3 + ("rad/s",) * 3,
    "desired_acceleration": ("m/s²",) * 3 + ("rad/s²",) * 3,
    "force_target": ("N",), "force_axes": ("1",), "force_error": ("N",),
    "stiffness": ("N/m",) * 3 + ("N·m/rad",) * 3, "transition_stiffness": ("N/m",) * 3 + ("N·m/rad",) * 3,
    "commanded_wrench": _WRENCH, "predicted_wrench": _WRENCH,
    "measured_force": ("N",), "measured_torque": ("N·m",), "contact_force": ("N",), "contact_torque": ("N·m",),
    "joint_positions": ("rad",), "joint_velocities": ("rad/s",), "joint_torques": ("N·m",),
    "lambda": ("1",), "prediction_error": ("1",), "mode": ("1",), "confidence": ("1",),
    "runner_up_confidence": ("1",), "in_detection": ("1",),
    "plan_time": ("s",), "transition_alpha": ("1",),
    "collision_count": ("1",), "collision_state": ("1",), "next_contact_kind": ("1",),
    "distance_to_region": ("m",), "in_region": ("1",),
}


def signal_units(name: str, size: int) -> list[str]:
    """The unit of each of the `size` components of signal `name` ('' when unknown)."""
    units = SIGNAL_UNITS.get(name, ("",))
    return list(units) * size if len(units) == 1 else list(units[:size])


def _schema(name: str, units: list[str]) -> bytes:
    return json.dumps({
        "title": name, "type": "object",
        "properties": {"data": {
            "type": "array", "items": {"type": ["number", "null"]},
            "minItems": len(units), "maxItems": len(units),
            "description": f"{name} ({', '.join(units)})", "x-units": units}},
        "required": ["data"]}, allow_nan=False).encode()


def _encode(row: np.ndarray) -> bytes:
    return json.dumps({"data": [v if math.isfinite(v) else None for v in row.tolist()]}, allow_nan=False).encode()


def write_mcap(log: Mapping[str, np.ndarray], path: Path) -> Path:
    """Write `log` (`t` and one array per signal, a row per sample) as MCAP to `path`."""
    from mcap.writer import Writer

    t_ns = np.round(np.asarray(log["t"], float) * 1e9).astype(np.int64)
    signals = {name: np.asarray(v, float).reshape(len(t_ns), -1) for name, v in log.items() if name != "t"}

    def write(f) -> None:
        writer = Writer(f)
        writer.start(profile="", library="drake_avic")
        channels = {}
        for name, data in signals.items():
            units = signal_units(name, data.shape[1])
            schema = writer.register_schema(name=name, encoding=SCHEMA_ENCODING, data=_schema(name, units))
            channels[name] = writer.register_channel(
                topic=f"/{name}", message_encoding=ENCODING, schema_id=schema,
                metadata={"units": ",".join(units), "size": str(data.shape[1])})
        for i, t in enumerate(t_ns.tolist()):           # time order across channels
            for name, data in signals.items():
                writer.add_message(channel_id=channels[name], log_time=t, publish_time=t,
                                   data=_encode(data[i]), sequence=i)
        writer.finish()

    return results._atomic(path, write)


def read_mcap(path: Path) -> dict[str, np.ndarray]:
    """The signals of an MCAP file written by `write_mcap`, as `read_log` gives a log.npz:
    `t` (s) and one float64 array per topic, a row per message."""
    from mcap.reader import make_reader

    rows: dict[str, list] = {}
    times: dict[str, list] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            name = channel.topic.lstrip("/")
            rows.setdefault(name, []).append(
                [math.nan if v is None else v for v in json.loads(message.data)["data"]])
            times.setdefault(name, []).append(message.log_time)
    out = {"t": np.array(next(iter(times.values())), dtype=np.int64) / 1e9} if times else {}
    out.update({name: np.array(r, dtype=float) for name, r in rows.items()})
    return out


def export_run(run_dir: Path) -> list[Path]:
    """Every `trial_K/log.npz` under `run_dir` as `trial_K/log.mcap`; the files written."""
    logs = [p for p in Path(run_dir).glob("trial_*/log.npz") if re.fullmatch(r"trial_\d+", p.parent.name)]
    return [write_mcap(results.read_log(p), p.with_suffix(".mcap"))
            for p in sorted(logs, key=lambda p: int(p.parent.name[6:]))]

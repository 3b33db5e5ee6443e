"""Recordings of one flexid simulation written in every format ``flexid ingest`` reads (test helpers).

The files are written here with the formats' own libraries (numpy.savetxt, scipy.io.savemat,
h5py, mcap's JSON writer, mcap-ros2-support's CDR writer), never by flexid, so that the ingest
stage is checked against the arrays put into them.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

#: the simulation the recordings are made from: 6 FD sections, 2.4 s at 1 ms, PRBS torque, noisy tip
SIM_CONFIG = """name: sim
seed: 3
simulate:
  sections: 6
  time_step: 1.0e-3
  duration: 2.4
  damping_ratio: 0.02
  torque: {kind: prbs, amplitude: 0.1, clock: 0.004, start: 0.05}
  output_noise_std: 1.0e-4
identify:
  orders: [2, 4]
"""

IDENTIFY = """identify:
  input: torque
  output: tip
  orders: [2, 4]
"""

ROS2_JOINT_STATE = """std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""


def write_text(path: Path, t, u, y, *, delimiter=",", header=True, time=True, crlf=False, comments=()) -> None:
    cols = [t, u, y] if time else [u, y]
    names = ["t", "torque", "tip"] if time else ["torque", "tip"]
    newline = "\r\n" if crlf else "\n"
    lines = [f"# {c}" for c in comments]
    if header:
        lines.append(delimiter.join(names))
    lines += [delimiter.join(repr(float(v)) for v in row) for row in zip(*cols)]
    path.write_bytes((newline.join(lines) + newline).encode())


def write_mat(path: Path, t, u, y) -> None:
    import scipy.io

    scipy.io.savemat(path, {"t": t, "data": np.column_stack([u, y]), "meta": {"rig": "sim"}})


def write_mat73(path: Path, t, u, y) -> None:
    import h5py

    with h5py.File(path, "w", userblock_size=512) as f:  # MATLAB v7.3 stores column vectors as 1×N datasets
        f.create_dataset("t", data=t[None, :])
        f.create_dataset("u", data=u[None, :])
        f.create_dataset("y", data=y[None, :])
    head = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Wed Dec 23 12:00:00 2026 HDF5 schema 1.00 ."
    with open(path, "r+b") as f:  # MATLAB's 128-byte header in the user block: text, subsystem offset, version, 'IM'
        f.write(head.ljust(116, b" ") + b"\0" * 8 + b"\x00\x02" + b"IM")


def write_json_mcap(path: Path, t, u, y, dt_ns: int) -> None:
    import json

    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("JointState", "jsonschema", json.dumps({"type": "object"}).encode())
        cid = w.register_channel("/joint_states", "json", sid)
        for k, (uk, yk) in enumerate(zip(u, y)):
            msg = {"position": [float(yk)], "effort": [float(uk)], "name": ["tip"]}
            w.add_message(cid, log_time=1_700_000_000_000_000_000 + k * dt_ns, data=json.dumps(msg).encode(),
                          publish_time=k * dt_ns)
        w.finish()


def write_ros2_mcap(path: Path, t, u, y, dt_ns: int) -> None:
    from mcap_ros2.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("sensor_msgs/msg/JointState", ROS2_JOINT_STATE)
        for k, (uk, yk) in enumerate(zip(u, y)):
            ns = 1_000_000_000 + k * dt_ns  # header stamps from 1 s; the log time is late by a random 0-0.3 ms
            msg = {"header": {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}, "frame_id": "base"},
                   "name": ["tip"], "position": [float(yk)], "velocity": [0.0], "effort": [float(uk)]}
            w.write_message("/joint_states", schema, msg, log_time=ns + (k * 7919 % 300_000), publish_time=ns)
        w.finish()


#: the rig configs/recording.yaml stands for: flexid's FD beam, PRBS torque, encoder and tip sensor noise
EXAMPLE_RIG = """name: example-rig
seed: 11
simulate:
  sections: 6
  time_step: 2.0e-4
  duration: 6.0
  damping_ratio: 0.01
  torque: {kind: prbs, amplitude: 0.1, clock: 0.004, start: 0.1}
  output_noise_std: 2.0e-5
  hub_angle_noise_std: 0.0
"""
#: every 5th FD sample (1 kHz, as a DAQ would sample) goes into the CSV
EXAMPLE_STRIDE = 5
#: encoder resolution of the example (counts per revolution); configs/recording.yaml scales counts → rad
ENCODER_COUNTS = 4096


def write_example_recording(folder: Path) -> Path:
    """Simulate the example rig with flexid and write ``folder/recordings/rig-prbs.csv`` (configs/recording.yaml's file).

    Columns: time (s), torque (N m), encoder (counts, rounded), tip (m); a comment header, CRLF
    line ends as a Windows DAQ writes them.
    """
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "rig.yaml").write_text(EXAMPLE_RIG)
        proc = subprocess.run([sys.executable, "-m", "flexid", "simulate", "rig.yaml", "--quiet"], cwd=tmp,
                              capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(proc.stderr)
        rec = read_mcap_record(Path(tmp) / "runs/example-rig/simulate/signals.mcap")
    rows = [dict(zip(rec, vals)) for vals in zip(*rec.values())]
    rows = rows[::EXAMPLE_STRIDE]
    out = folder / "recordings" / "rig-prbs.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    lines = ["# example rig: flexid FD beam, 6 sections, PRBS 0.1 N m, sampled at 1 kHz",
             "# time s, torque N m, encoder counts (4096 per rev), tip displacement m",
             "time,torque,encoder,tip"]
    for r in rows:
        counts = round(r["hub_angle"] * ENCODER_COUNTS / (2 * np.pi))
        lines.append(f"{r['t']:.6f},{float(r['torque'])!r},{counts},{r['tip_displacement']:.6e}")
    out.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    return out


def read_mcap_record(path: Path, topic: str = "/signals") -> dict:
    """The full-rate record of ``topic`` (blocks of samples: ``first_index``, ``sample_time`` and one array per
    field, docs/artifacts.md) as arrays, read with the mcap library and json, not flexid; null → nan."""
    import json

    from mcap.reader import make_reader

    blocks = []
    with open(path, "rb") as f:
        for _s, _c, m in make_reader(f).iter_messages(topics=[topic], log_time_order=True):
            blocks.append(json.loads(m.data))
    blocks.sort(key=lambda b: b["first_index"])
    keys = [k for k in blocks[0] if k not in ("first_index", "sample_time")]
    return {k: np.array([np.nan if v is None else v for b in blocks for v in b[k]], dtype=float) for k in keys}


if __name__ == "__main__":  # python tests/ingest_fixtures.py configs/  -> configs/recordings/rig-prbs.csv
    print(write_example_recording(Path(sys.argv[1] if len(sys.argv) > 1 else ".")))

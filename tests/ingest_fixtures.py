"""Recordings of one flexid simulation written in every format ``flexid ingest`` reads (test helpers).

The files are written here with the formats' own libraries (numpy.savetxt, scipy.io.savemat,
h5py, mcap's JSON writer, mcap-ros2-support's CDR writer), never by flexid, so that the ingest
stage is checked against the arrays put into them.
"""

from __future__ import annotations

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

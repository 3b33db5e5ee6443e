"""Recordings of one flexid simulation written in every format ``flexid ingest`` reads (test helpers).

The files are written here with the formats' own libraries (numpy.savetxt, scipy.io.savemat,
h5py, mcap's JSON writer, mcap-ros2-support's CDR writer), never by flexid, so that the ingest
stage is checked against the arrays put into them.
"""

from __future__ import annotations

import json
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


def write_json_messages(path: Path, topic: str, messages: list, log_times_ns=None) -> None:
    """An MCAP of JSON ``messages`` on ``topic`` (a dict is serialised, bytes are written as they are), by the mcap
    library's public Writer; log and publish time of message k: ``log_times_ns[k]`` (default k · 10 ms)."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        cid = w.register_channel(topic, "json", w.register_schema("any", "jsonschema", b'{"type": "object"}'))
        for k, m in enumerate(messages):
            t = k * 10_000_000 if log_times_ns is None else int(log_times_ns[k])
            w.add_message(cid, log_time=t, publish_time=t, data=m if isinstance(m, bytes) else json.dumps(m).encode())
        w.finish()


def write_json_mcap(path: Path, t, u, y, dt_ns: int) -> None:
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


#: the rig configs/recording.yaml stands for: configs/recommended.yaml's aluminium beam (first modes 13.25,
#: 34.83, 63.49 Hz), a PRBS experiment and a separate bang-bang manoeuvre from rest, a laser tip sensor
#: (0.1 mm noise, ~0.01 % of the tip's swing) and a 4096-count encoder (the rounding is the CSV writer's)
EXAMPLE_RIG = """name: example-rig
seed: 11
simulate:
  beam: {length: 0.9, width: 0.019008, thickness: 0.0032004, youngs_modulus: 71e9, density: 2710}
  hub_inertia: 5.8598e-4
  damping_ratio: 0.01
  sections: 20
  time_step: 2.0e-5
  duration: 6.0
  torque: {kind: prbs, amplitude: 0.1, clock: 0.004, start: 0.1}
  output_noise_std: 1.0e-4
  hub_angle_noise_std: 0.0
  validation:
    torque: {kind: bang_bang, amplitude: 0.3, start: 0.1, width: 0.275}
    duration: 3.0
"""
#: every 50th FD sample (1 kHz, as a DAQ would sample) goes into the CSV
EXAMPLE_STRIDE = 50
#: encoder resolution of the example (counts per revolution); configs/recording.yaml scales counts → rad
ENCODER_COUNTS = 4096
#: the two recordings of the example: the PRBS estimation experiment and the bang-bang manoeuvre
EXAMPLE_FILES = {"signals": "rig-prbs.csv", "validation": "rig-manoeuvre.csv"}


def write_example_recording(folder: Path, simulated: dict | None = None) -> Path:
    """Simulate the example rig with flexid and write ``folder/recordings/rig-prbs.csv`` (configs/recording.yaml's
    estimation recording) and ``rig-manoeuvre.csv`` beside it (its validation recording); returns the first.
    ``simulated`` (a dict), if given, receives the simulation's summary.json (the FD beam's natural frequencies).

    Columns: time (s, to the ms), torque (N m), encoder (counts, rounded), tip (m, 7 digits); a comment
    header, CRLF line ends as a Windows DAQ writes them.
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
        recs = {key: read_mcap_record(Path(tmp) / f"runs/example-rig/simulate/{key}.mcap") for key in EXAMPLE_FILES}
        if simulated is not None:
            simulated.update(json.loads((Path(tmp) / "runs/example-rig/simulate/summary.json").read_text()))
    out = folder / "recordings"
    out.mkdir(parents=True, exist_ok=True)
    for key, name in EXAMPLE_FILES.items():
        rec = recs[key]
        lines = [f"# example rig: flexid FD beam (configs/recommended.yaml's), 20 sections, "
                 f"{'PRBS 0.1 N m' if key == 'signals' else 'bang-bang 0.3 N m manoeuvre'}, sampled at 1 kHz",
                 "# time s, torque N m, encoder counts (4096 per rev), tip displacement m",
                 "time,torque,encoder,tip"]
        for k in range(0, rec["t"].size, EXAMPLE_STRIDE):
            counts = round(rec["hub_angle"][k] * ENCODER_COUNTS / (2 * np.pi))
            lines.append(f"{rec['t'][k]:.3f},{float(rec['torque'][k])!r},{counts},{rec['tip_displacement'][k]:.6e}")
        (out / name).write_bytes(("\r\n".join(lines) + "\r\n").encode())
    return out / EXAMPLE_FILES["signals"]


def read_mcap_record(path: Path, topic: str = "/signals") -> dict:
    """The full-rate record of ``topic`` (CDR blocks of samples: ``first_index``, ``sample_time`` and one float64[]
    per field, docs/artifacts.md) as arrays, read with the mcap library and mcap-ros2-support's decoder, not flexid."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    blocks, keys = [], []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, _c, _m, msg in reader.iter_decoded_messages(topics=[topic], log_time_order=True):
            keys = [line.split()[1] for line in schema.data.decode().splitlines() if line.startswith("float64[] ")]
            blocks.append(msg)
    blocks.sort(key=lambda b: b.first_index)
    return {k: np.concatenate([np.asarray(getattr(b, k), dtype=float) for b in blocks]) for k in keys}


if __name__ == "__main__":  # python tests/ingest_fixtures.py configs/  -> configs/recordings/rig-prbs.csv, rig-manoeuvre.csv
    print(write_example_recording(Path(sys.argv[1] if len(sys.argv) > 1 else ".")))

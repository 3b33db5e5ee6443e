"""One flexid simulation recorded in every format: ingest gives back the same arrays and identify the same model.

The recordings are written by the formats' own libraries (tests/ingest_fixtures.py) from the
simulated run's torque and tip displacement; the reference is those arrays (the files hold them to
full double precision: repr() in text, float64 in .mat and MCAP), so the ingested signals must be
equal bit for bit, and the model identified from them equal to the simulated run's to 1e-9
(relative; the same arrays through the same code give the same bits, the tolerance only allows
for a different summation order should one appear).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from ingest_fixtures import (
    IDENTIFY,
    SIM_CONFIG,
    read_mcap_record,
    write_json_mcap,
    write_json_messages,
    write_mat,
    write_mat73,
    write_ros2_mcap,
    write_text,
)
from small_config import flexid_cli

DT_NS = 1_000_000


def _read_mcap_signals(path):
    return read_mcap_record(path, "/signals")


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("sim")
    (cwd / "sim.yaml").write_text(SIM_CONFIG)
    for stage in ("simulate", "identify"):
        r = flexid_cli(stage, "sim.yaml", "--quiet", cwd=cwd)
        assert r.returncode == 0, r.stderr
    sig = _read_mcap_signals(cwd / "runs/sim/simulate/signals.mcap")
    model = json.loads((cwd / "runs/sim/identify/model.json").read_text())
    return cwd, sig, model


CHANNELS = {
    "csv": ("rec.csv", "time: t\n    channels:\n      torque: {column: torque, unit: N m}\n      tip: {column: tip, unit: m}"),
    "tsv_crlf": ("rec.tsv", "sample_time: 0.001\n    channels:\n      torque: {column: 0, unit: N m}\n      tip: {column: 1, unit: m}"),
    "whitespace_crlf": ("rec.dat", "sample_time: 0.001\n    channels:\n      torque: {column: 0}\n      tip: {column: 1}"),
    "mat": ("rec.mat", "time: t\n    channels:\n      torque: {variable: \"data[0]\"}\n      tip: {variable: \"data[1]\"}"),
    "mat73": ("rec73.mat", "time: t\n    channels:\n      torque: {variable: u}\n      tip: {variable: \"y\"}"),
    "json_mcap": ("rec.mcap", "channels:\n      torque: {topic: /joint_states, field: \"effort[0]\"}\n"
                  "      tip: {topic: /joint_states, field: \"position[0]\"}"),
    "ros2_mcap": ("ros2.mcap", "timestamps: header\n    channels:\n      torque: {topic: /joint_states, field: \"effort[0]\"}\n"
                  "      tip: {topic: /joint_states, field: \"position[0]\"}"),
}


def _write(kind: str, path, sig) -> None:
    t, u, y = sig["t"], sig["torque"], sig["tip_displacement"]
    if kind == "csv":
        write_text(path, t, u, y, comments=("recorded by flexid simulate", "t s, torque N m, tip m"))
    elif kind == "tsv_crlf":
        write_text(path, t, u, y, delimiter="\t", header=False, time=False, crlf=True)
    elif kind == "whitespace_crlf":
        write_text(path, t, u, y, delimiter="   ", header=False, time=False, crlf=True)
    elif kind == "mat":
        write_mat(path, t, u, y)
    elif kind == "mat73":
        pytest.importorskip("h5py", reason="h5py reads MATLAB v7.3 files")
        write_mat73(path, t, u, y)
    elif kind == "json_mcap":
        write_json_mcap(path, t, u, y, DT_NS)
    else:
        pytest.importorskip("mcap_ros2", reason="mcap-ros2-support writes the ROS 2 bag")
        write_ros2_mcap(path, t, u, y, DT_NS)


@pytest.mark.parametrize("kind", list(CHANNELS))
def test_every_format_gives_the_simulated_arrays_and_model(simulated, tmp_path, kind):
    cwd, sig, model = simulated
    name, spec = CHANNELS[kind]
    _write(kind, tmp_path / name, sig)
    (tmp_path / "rec.yaml").write_text(f"name: rec\ningest:\n  estimation:\n    path: {name}\n    {spec}\n{IDENTIFY}")
    for stage in ("ingest", "identify"):
        r = flexid_cli(stage, "rec.yaml", "--quiet", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    got = _read_mcap_signals(tmp_path / "runs/rec/ingest/signals.mcap")
    assert list(got) == ["t", "torque", "tip"]
    np.testing.assert_array_equal(got["torque"], sig["torque"])
    np.testing.assert_array_equal(got["tip"], sig["tip_displacement"])
    np.testing.assert_array_equal(got["t"], sig["t"])
    rec_model = json.loads((tmp_path / "runs/rec/identify/model.json").read_text())
    assert rec_model["order"] == model["order"]
    for key in ("a", "b", "b_physical"):
        np.testing.assert_allclose(rec_model[key], model[key], rtol=1e-9, atol=0)
    assert rec_model["units"]["input"] == ("N m" if kind in ("csv", "tsv_crlf") else "")


def test_blanks_around_cells_give_the_same_numbers_as_clean_cells(tmp_path):
    """Blanks around a number, a blank-only cell (a gap) and a blank before a quoted number: read as the
    clean file's values (the parser's fast path without skipinitialspace, then the padded retry)."""
    from flexid.ingest.text import read_text
    from flexid.settings.ingest import Recording

    clean = ["t,u,y", "0,1.5,2", "0.001,-2.25e-3,3", "0.002,4.0,5", "0.003,,6", "0.004,8.5,9"]
    cases = {"around": ["t, u ,y", "0, 1.5,2", "0.001 ,  -2.25e-3 , 3", "0.002,\t4.0,  5", "0.003,,6", "0.004,8.5 ,9"],
             "blank_cell": ["t,u,y", "0,1.5,2", "0.001,-2.25e-3,3", "0.002,4.0,5", "0.003,  ,6", "0.004,8.5,9"],
             "quoted": ["t,u,y", "0,1.5,2", "0.001,-2.25e-3,3", "0.002, \"4.0\",5", "0.003,,6", "0.004,8.5,9"]}
    rec = Recording(path="x.csv", time=0, channels={"u": {"column": 1}, "y": {"column": 2}})
    (tmp_path / "clean.csv").write_text("\n".join(clean) + "\n")
    want = read_text(tmp_path / "clean.csv", rec)
    for name, lines in cases.items():
        (tmp_path / f"{name}.csv").write_text("\n".join(lines) + "\n")
        got = read_text(tmp_path / f"{name}.csv", rec)
        np.testing.assert_array_equal(got.time, want.time)
        for ch in ("u", "y"):
            np.testing.assert_array_equal(got.channels[ch], want.channels[ch], err_msg=f"{name} {ch}")


def test_a_comment_line_past_the_head_is_skipped(tmp_path):
    """The comment character is looked for in the whole file, not only in the head the delimiter comes from: a
    comment line (and a trailing comment) after 100 000 clean rows reads as the file without them."""
    from flexid.ingest.text import read_text
    from flexid.settings.ingest import Recording

    rows = [f"{k * 0.001!r},{float(np.sin(k * 0.01))!r}" for k in range(100_000)]
    assert len("\n".join(rows[:-2])) > 1 << 16  # the 64 kB the first data line was once looked for in
    (tmp_path / "clean.csv").write_text("\n".join(["t,u", *rows]) + "\n")
    commented = ["t,u", *rows[:-2], "# the rig paused here", rows[-2] + "  # last two", rows[-1]]
    (tmp_path / "commented.csv").write_text("\n".join(commented) + "\n")
    rec = Recording(path="x.csv", time="t", channels={"u": {"column": "u"}})
    want, got = read_text(tmp_path / "clean.csv", rec), read_text(tmp_path / "commented.csv", rec)
    assert got.info["rows"] == want.info["rows"] == 100_000
    np.testing.assert_array_equal(got.time, want.time)
    np.testing.assert_array_equal(got.channels["u"], want.channels["u"])


def test_the_manifest_records_each_recordings_sha256(tmp_path):
    """The recordings are hashed in a thread while they are checked: the manifest's inputs are the sha256 of the
    files' bytes (hashlib on the bytes read here), the estimation and the validation recording each."""
    import hashlib

    n = 3000
    rng = np.random.default_rng(3)
    u = np.repeat(rng.choice([-1.0, 1.0], size=n // 4), 4)
    y = np.convolve(u, [0.0, 0.5, 0.2])[:n]
    t = np.arange(n) * 1e-3
    write_text(tmp_path / "est.csv", t, u, y)
    write_text(tmp_path / "val.csv", t, -u, -y)
    rec = "path: {}\n    time: t\n    channels:\n      torque: {{column: torque}}\n      tip: {{column: tip}}"
    (tmp_path / "rec.yaml").write_text(f"name: rec\ningest:\n  estimation:\n    {rec.format('est.csv')}\n"
                                       f"  validation:\n    {rec.format('val.csv')}\n{IDENTIFY}")
    r = flexid_cli("ingest", "rec.yaml", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    inputs = json.loads((tmp_path / "runs/rec/ingest/manifest.json").read_text())["inputs"]
    assert inputs == {str(tmp_path / name): hashlib.sha256((tmp_path / name).read_bytes()).hexdigest()
                      for name in ("est.csv", "val.csv")}


def test_a_channel_named_like_a_simulated_field_is_titled_by_its_configured_name_and_unit(tmp_path):
    """signals.mcap's schemas (the ros2msg comments and the plot topic's JSON Schema, read with the mcap library):
    a recorded channel named ``torque`` or ``tip_displacement`` has its configured name as title and its configured
    unit (none: "1"), not the simulator's "hub torque [N m]" or "tip displacement y(L, t) [m]"."""
    from mcap.reader import make_reader

    n = 3000
    rng = np.random.default_rng(3)
    u = np.repeat(rng.choice([-1.0, 1.0], size=n // 4), 4)
    write_text(tmp_path / "rec.csv", np.arange(n) * 1e-3, u, np.convolve(u, [0.0, 0.5, 0.2])[:n])
    (tmp_path / "rec.yaml").write_text(
        "name: rec\ningest:\n  estimation:\n    path: rec.csv\n    time: t\n    channels:\n"
        "      torque: {column: torque, unit: V}\n      tip_displacement: {column: tip}\n"
        "identify:\n  input: torque\n  output: tip_displacement\n  orders: [2]\n")
    r = flexid_cli("ingest", "rec.yaml", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    with open(tmp_path / "runs/rec/ingest/signals.mcap", "rb") as f:
        schemas = {s.name: s.data.decode() for s in make_reader(f).get_summary().schemas.values()}
    block = [line for line in schemas["flexid/msg/Signals"].splitlines() if line.startswith("float64[] ")]
    assert block == ["float64[] t  # time [s]", "float64[] torque  # torque [V]",
                     "float64[] tip_displacement  # tip_displacement [1]"]
    props = json.loads(schemas["SignalsSample"])["properties"]
    assert {k: (p["title"], p["unit"]) for k, p in props.items()} == {
        "t": ("time", "s"), "torque": ("torque", "V"), "tip_displacement": ("tip_displacement", "1")}
    assert "hub torque" not in props["torque"]["description"] and "N m" not in schemas["SignalsSample"]


@pytest.mark.parametrize("head", [["t,u,y"], [], ["# logged by the DAQ", "t,u,y"], ["# logged by the DAQ"]],
                         ids=["header", "no header", "comment then header", "comment, no header"])
def test_a_utf8_byte_order_mark_reads_as_the_file_without_it(tmp_path, head):
    """Excel's "CSV UTF-8" starts the file with a byte order mark (EF BB BF): the same samples, names and
    line numbers as without it (it turned the header 't' into '\\ufefft', and made a first data row the header)."""
    from flexid.errors import DataError
    from flexid.ingest.text import read_text
    from flexid.settings.ingest import Recording

    rows = [f"{0.01 * k!r},{float(np.sin(k))!r},{float(np.cos(k))!r}" for k in range(50)]
    rec = Recording(path="x.csv", time=0, channels={"u": {"column": 1}, "y": {"column": 2}})
    if head and head[-1] == "t,u,y":
        rec = Recording(path="x.csv", time="t", channels={"u": {"column": "u"}, "y": {"column": "y"}})
    text = "\n".join([*head, *rows]) + "\n"
    (tmp_path / "plain.csv").write_text(text, encoding="utf-8")
    (tmp_path / "bom.csv").write_text(text, encoding="utf-8-sig")
    assert (tmp_path / "bom.csv").read_bytes()[:3] == b"\xef\xbb\xbf"
    want, got = read_text(tmp_path / "plain.csv", rec), read_text(tmp_path / "bom.csv", rec)
    assert got.info["rows"] == want.info["rows"] == 50
    np.testing.assert_array_equal(got.time, np.array([0.01 * k for k in range(50)]))
    for ch in ("u", "y"):
        np.testing.assert_array_equal(got.channels[ch], want.channels[ch])
    # a bad cell is named by its line in the file: the BOM does not shift the count
    bad = [*head, *rows[:9], "0.09,ovfl,1.0", *rows[10:]]
    (tmp_path / "bad.csv").write_text("\n".join(bad) + "\n", encoding="utf-8-sig")
    with pytest.raises(DataError, match=rf"line {len(head) + 10}, column 1"):
        read_text(tmp_path / "bad.csv", rec)


def test_an_mcap_time_field_keeps_its_values_as_a_csv_time_column_does(tmp_path):
    """``time: stamp`` in s from 100 s on: start/stop trim in those values (they were shifted to 0 before, so that
    ``start: 101`` kept nothing); a log time stays relative to the first message (ns since an epoch)."""
    from flexid.ingest.mcap_file import read_mcap
    from flexid.ingest.process import to_record
    from flexid.settings.ingest import Recording

    n = 400
    write_json_messages(tmp_path / "rig.mcap", "/rig", [{"stamp": 100 + 0.01 * k, "u": float(np.sin(k))} for k in range(n)],
                        [1_700_000_000_000_000_000 + k * 10_000_000 for k in range(n)])
    rec = Recording(path="rig.mcap", time="stamp", start=101.0, channels={"u": {"topic": "/rig", "field": "u"}})
    raw = read_mcap(tmp_path / "rig.mcap", rec)
    np.testing.assert_allclose(raw.time, 100 + 0.01 * np.arange(n), rtol=0, atol=1e-12)
    record = to_record(raw, rec)
    assert record.t[0] >= 101.0 - 1e-9 and record.t.size == n - 100
    by_log = read_mcap(tmp_path / "rig.mcap", Recording(path="rig.mcap", channels={"u": {"topic": "/rig", "field": "u"}}))
    np.testing.assert_array_equal(by_log.time, np.arange(n) * 10_000_000 / 1e9)


def test_json_mcap_keys_that_are_not_ascii_identifiers_are_addressed(tmp_path):
    """JSON keys such as 'µ' (a Unicode name), 'tip pos' and 'motor-current' (quoted: ["tip pos"]), on topics with
    blanks and non-ASCII letters, written by the mcap library's public Writer: read back as written."""
    from flexid.ingest.mcap_file import read_mcap
    from flexid.settings.ingest import Recording

    n = 40
    u = [float(np.sin(0.3 * k)) for k in range(n)]
    write_json_messages(tmp_path / "rig.mcap", "/Spitze Δ",
                        [{"µ": 2.0 * u[k], "tip pos": {"x": 3.0 * u[k]}, "motor-current": [0.0, 4.0 * u[k]]} for k in range(n)],
                        [k * 1_000_000 for k in range(n)])
    rec = Recording(path="rig.mcap", channels={
        "a": {"topic": "/Spitze Δ", "field": "µ"},
        "b": {"topic": "/Spitze Δ", "field": '["tip pos"].x'},
        "c": {"topic": "/Spitze Δ", "field": "['motor-current'][1]"}})
    raw = read_mcap(tmp_path / "rig.mcap", rec)
    np.testing.assert_array_equal(raw.time, np.arange(n) * 1_000_000 / 1e9)  # whole ns / 1e9
    for name, factor in (("a", 2.0), ("b", 3.0), ("c", 4.0)):
        np.testing.assert_array_equal(raw.channels[name], [factor * v for v in u])


def _same_tree(a, b, where="") -> None:
    """``a`` and ``b`` the same nested dicts, lists and arrays (dtype, shape and values); a MATLAB object (a function
    handle, an MCOS object) of the same scipy class (loaded as records in one, as mat_struct in the other)."""
    from scipy.io.matlab import MatlabFunction, MatlabOpaque

    if isinstance(b, (MatlabFunction, MatlabOpaque)):
        assert type(a) is type(b), where
        return
    assert type(a) is dict if type(b) is dict else isinstance(a, list) == isinstance(b, list), where
    if isinstance(b, dict):
        assert list(a) == list(b), where
        for k in b:
            _same_tree(a[k], b[k], f"{where}.{k}")
    elif isinstance(b, list):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b)):
            _same_tree(x, y, f"{where}[{k}]")
    elif isinstance(b, np.ndarray) and b.dtype == object:
        assert a.shape == b.shape, where
        for k, (x, y) in enumerate(zip(a.flat, b.flat)):
            _same_tree(x, y, f"{where}{{{k}}}")
    else:
        assert type(a) is type(b) and np.asarray(a).dtype == np.asarray(b).dtype, where
        np.testing.assert_array_equal(a, b, err_msg=where)


def test_the_mat_reader_loads_what_simplify_cells_loads(tmp_path):
    """flexid's .mat reader tells struct arrays from cell arrays (a struct_as_record load, simplified by
    flexid.ingest.mat), which loadmat(simplify_cells=True) does not; everything else is what that gave."""
    import scipy.io

    from flexid.ingest.mat import _load

    rng = np.random.default_rng(1)
    v = rng.standard_normal(7)
    runs = np.zeros((3,), dtype=[("u", object), ("tip", object)])
    one = np.zeros((1,), dtype=[("u", object), ("tip", object)])
    for r in (*runs, *one):
        r["u"], r["tip"] = v, 2 * v
    cells = {name: np.empty((n,), dtype=object) for name, n in (("nums", 3), ("vecs", 2), ("first_struct", 3),
                                                                ("structs", 2), ("texts", 2))}
    cells["nums"][:] = [1.0, 2.0, 3.0]
    cells["vecs"][0], cells["vecs"][1] = v, 3 * v
    cells["structs"][0], cells["structs"][1] = {"tip": v}, {"tip": -v}
    cells["first_struct"][0], cells["first_struct"][1], cells["first_struct"][2] = {"tip": v}, v, cells["structs"]
    cells["texts"][:] = ["a", "bc"]
    grid = np.empty((2, 2), dtype=object)
    grid[:] = [[1.0, 2.0], [3.0, 4.0]]
    scipy.io.savemat(tmp_path / "all.mat", {
        "x": 1.5, "v": v, "row": v[None, :], "m": rng.standard_normal((5, 3)), "i16": np.arange(4, dtype=np.int16),
        "b": np.array([True, False]), "z": v * 1j, "s": "text", "empty": np.zeros((0, 0)),
        "st": {"a": v, "inner": {"b": 2 * v}, "arr": runs, "c": cells["first_struct"]},
        "runs": runs, "one": one, "grid": grid, "nofields": {}, "in": {"nofields": {}, "v": v}, **cells})
    _same_tree(_load(tmp_path / "all.mat")[0], scipy.io.loadmat(tmp_path / "all.mat", simplify_cells=True))


@pytest.mark.parametrize("name", ["test_empty_struct.mat", "sqr.mat", "some_functions.mat", "parabola.mat", "testfunc_7.4_GLNX86.mat",
                                  "testobject_7.4_GLNX86.mat", "teststructarr_7.4_GLNX86.mat",
                                  "teststructnest_7.4_GLNX86.mat", "testcellnest_7.4_GLNX86.mat"])
def test_the_mat_reader_loads_matlab_written_files_as_simplify_cells(name):
    """MATLAB's own files (scipy's test data, installed with scipy): function handles stay MATLAB objects (they
    were taken for structs), a struct with no fields a dict (it was None), the rest as loadmat(simplify_cells=True) loads it."""
    from pathlib import Path

    import scipy.io

    from flexid.ingest.mat import _load

    path = Path(scipy.io.matlab.__file__).parent / "tests" / "data" / name
    if not path.is_file():
        pytest.skip(f"scipy's MATLAB-written test file {name} is not installed ({path})")
    _same_tree(_load(path)[0], scipy.io.loadmat(path, simplify_cells=True))


def test_a_v73_file_reads_as_the_same_variables_saved_as_v5(tmp_path):
    """MATLAB v7.3 keeps a struct array's fields and a cell array's cells as HDF5 references into ``#refs#``; they
    were named unread. Written in MATLAB's layout by hdf5storage (an independent writer), the variables read as
    scipy's v5 file of the same variables does: every spec gives the same vector, and every spec that names none the
    same message (struct arrays of 1 and 2 dimensions, cell arrays of vectors, of structs and of numbers, nested
    structs, a char array, a complex and a logical array; a struct's fields listed in MATLAB's order, not HDF5's)."""
    rng = np.random.default_rng(1)
    u, y = rng.standard_normal(50), rng.standard_normal(50)
    run = np.empty((1, 2), dtype=[("tip", object), ("name", object)])
    run[0, 0], run[0, 1] = (y, "first"), (2 * y, "second")
    grid = np.empty((2, 3), dtype=[("tip", object)])
    for i, j in np.ndindex(grid.shape):
        grid[i, j] = (y * (10 * i + j),)
    vectors, numbers, structs = (np.empty((1, n), dtype=object) for n in (2, 3, 2))
    vectors[0, 0], vectors[0, 1] = u, y
    numbers[0] = [1.0, 2.0, 3.0]
    structs[0, 0], structs[0, 1] = {"tip": y}, {"tip": u}
    data = {"u": u, "run": run, "grid": grid, "c": vectors, "n": numbers, "sc": structs,
            "s": {"tip": u, "label": "text", "inner": {"v": y}},  # fields not in alphabetical order (HDF5's)
            "z": u + 1j * y, "flags": u > 0}
    vectors = ("u", "run[0].tip", "run[1].tip", "grid[1][2].tip", "grid[0][1].tip", "c[0]", "c[1]", "n", "sc[1].tip",
               "s.tip", "s.inner.v", "flags")
    named = ("run", "run.tip", "run[2].tip", "grid.tip", "grid[0].tip", "c", "c.tip", "sc.tip", "s", "s.label", "z")
    read = _read_alike(tmp_path, data, vectors + named)
    assert [spec for spec in vectors if isinstance(read[spec], str)] == [], read
    assert [spec for spec in named if not isinstance(read[spec], str)] == [], read


def _v5_and_v73(tmp_path, data: dict) -> tuple[Path, Path]:
    """``data`` saved as v5 by scipy and as v7.3 in MATLAB's layout by hdf5storage (an independent writer)."""
    pytest.importorskip("h5py", reason="h5py reads MATLAB v7.3 files")
    hdf5storage = pytest.importorskip("hdf5storage", reason="hdf5storage writes the MATLAB v7.3 reference files")
    import scipy.io

    scipy.io.savemat(tmp_path / "v5.mat", data)
    hdf5storage.savemat(str(tmp_path / "v73.mat"), data, format="7.3", oned_as="column", matlab_compatible=True)
    return tmp_path / "v5.mat", tmp_path / "v73.mat"


def _read_alike(tmp_path, data: dict, specs) -> dict:
    """``data`` as :func:`_v5_and_v73` saves it: each spec gives the same vector from both files, or the same message
    (a DataError, not a crash); returns v7.3's vector or message by spec."""
    from flexid.errors import DataError
    from flexid.ingest.mat import _load, _pick

    (v5, five), (v73, seven) = (_load(path) for path in _v5_and_v73(tmp_path, data))
    assert (five, seven) == ("v5", "v7.3")

    def read(loaded, spec):
        try:
            return _pick(tmp_path / "f.mat", loaded, spec)
        except DataError as exc:
            return str(exc)

    found = {}
    for spec in specs:
        want, got = read(v5, spec), read(v73, spec)
        if isinstance(want, str) or isinstance(got, str):
            assert isinstance(got, str) and isinstance(want, str) and got == want, (spec, got, want)
        else:
            np.testing.assert_array_equal(got, want, err_msg=spec)
            assert got.shape == want.shape, spec
        found[spec] = got
    return found


def test_a_v73_cell_array_of_one_cell_reads_as_its_cell_as_in_v5(tmp_path):
    """loadmat squeezes a 1 × 1 cell array to its cell (``c = {y}``: ``c`` is y); v7.3's was left a 0-d array of
    it, on which every spec crashed (TypeError: len() of unsized object, a traceback). It reads as v5's."""
    y = np.random.default_rng(2).standard_normal(20)
    vector, struct = np.empty((1, 1), dtype=object), np.empty((1, 1), dtype=object)
    vector[0, 0], struct[0, 0] = y, {"tip": y}
    _read_alike(tmp_path, {"c": vector, "sc": struct},
                ["c", "c[0]", "c[1]", "c.tip", "sc", "sc.tip", "sc[0].tip", "sc[0]", "sc[1].tip"])


def test_a_v73_array_is_squeezed_as_loadmat_squeezes_one(tmp_path):
    """Simulink's To Workspace block logs a [2 1] signal as a 2 × 1 × n array (a [1 3] one as 1 × 3 × n); loadmat
    squeezes it to 2 × n, whose v[1] is the second signal. v7.3's was left 2 × 1 × n: v[1] was "column 1 does not
    exist", v[0] "has shape (2, n)". It reads as v5's, in a Structure With Time too."""
    rng = np.random.default_rng(3)
    values, row = rng.standard_normal((2, 1, 40)), rng.standard_normal((1, 3, 40))
    signals = {"values": values, "dimensions": np.array([2.0, 1.0]), "label": "tip", "blockName": "m/To Workspace"}
    _read_alike(tmp_path, {"v": values, "r": row, "simout": {"time": np.arange(40.0)[:, None], "signals": signals}},
                ["v", "v[0]", "v[1]", "v[2]", "r[2]", "simout.signals.values[1]", "simout.signals.dimensions",
                 "simout.time", "simout.time[1]"])


def test_a_v73_empty_struct_array_is_named_an_empty_struct_array_as_in_v5(tmp_path):
    """MATLAB saves an empty struct array (``struct('tip', {})``) as its dimensions, marked MATLAB_empty; v7.3's
    was read as an empty double array, a channel of no samples. It is named an empty struct array, as in v5."""
    empty = np.empty((0,), dtype=[("tip", object), ("label", object)])
    _read_alike(tmp_path, {"runs": empty, "s": {"runs": empty, "u": np.arange(5.0)}},
                ["runs", "runs[0].tip", "runs.tip", "s.runs", "s.runs[0].tip", "s.u"])


def test_a_sparse_matrix_gives_its_columns_dense_from_v5_and_v73(tmp_path):
    """MATLAB's sparse(...) (a pulse input logged sparse): v7.3 keeps it as a group of ``data`` (the nonzeros),
    ``ir`` and ``jc``, which was read as a struct, ``S.data`` the nonzeros alone taken for the samples; v5's (a
    scipy.sparse matrix) was "not numeric (csc_matrix)", its ``S[1]`` "column 1 does not exist". Both give the
    columns (rows, wider than tall) and vectors as the matrix they densify to, a sparse matrix named as one."""
    h5py = pytest.importorskip("h5py", reason="h5py writes MATLAB's v7.3 sparse layout")
    import scipy.io
    import scipy.sparse

    from flexid.errors import DataError
    from flexid.ingest.mat import _load, _pick

    rng = np.random.default_rng(4)
    dense = rng.standard_normal((30, 2)) * (rng.random((30, 2)) < 0.3)
    mats = {"S": dense, "v": dense[:, :1], "w": dense.T, "zero": np.zeros((30, 1)), "on": dense != 0}
    scipy.io.savemat(tmp_path / "v5.mat", {k: scipy.sparse.csc_matrix(m) for k, m in mats.items()})
    with h5py.File(tmp_path / "v73.mat", "w") as f:  # MATLAB's layout: no data nor ir when all are zero
        for name, m in mats.items():
            c, g = scipy.sparse.csc_matrix(m), f.create_group(name)
            g.attrs["MATLAB_class"] = np.bytes_("logical" if m.dtype == bool else "double")
            g.attrs["MATLAB_sparse"] = np.uint64(m.shape[0])
            if c.nnz:
                g.create_dataset("data", data=c.data.astype(np.uint8) if m.dtype == bool else c.data)
                g.create_dataset("ir", data=c.indices.astype(np.uint64))
            g.create_dataset("jc", data=c.indptr.astype(np.uint64))
    for name in ("v5.mat", "v73.mat"):
        data = _load(tmp_path / name)[0]
        for spec, want in (("S[0]", dense[:, 0]), ("S[1]", dense[:, 1]), ("v", dense[:, 0]), ("v[0]", dense[:, 0]),
                           ("w[1]", dense[:, 1]), ("zero", np.zeros(30)), ("on[1]", dense[:, 1] != 0)):
            np.testing.assert_array_equal(_pick(tmp_path / name, data, spec), want, err_msg=f"{name} {spec}")
        for spec, said in (("S", "'S' is a 30 × 2 sparse matrix; a channel needs a vector (pick a column with S[k])"),
                           ("S[2]", "column 2 does not exist (the matrix is 30 × 2: 2 columns)"),
                           ("v[1]", "'v' is a vector of 30 samples, not a matrix"),
                           ("S.data", "no variable 'S.data' (there is: none (not a struct))")):
            with pytest.raises(DataError, match=re.escape(said)):
                _pick(tmp_path / name, data, spec)


def test_text_of_digits_is_named_text_not_read_as_numbers_from_v5_and_v73(tmp_path):
    """A char array of digits (num2str's ['12'; '34'], a mode column ['1'; '2'; '3']) was read as numbers by numpy's
    cast: [12, 34] from v5, and [123] from v7.3 (its char column joined into one string); a char matrix was one
    string of its columns interleaved. Text is named text, from both files alike."""
    h5py = pytest.importorskip("h5py", reason="h5py writes MATLAB's v7.3 char layout")
    import scipy.io

    from flexid.errors import DataError
    from flexid.ingest.mat import _load, _pick

    scipy.io.savemat(tmp_path / "v5.mat", {"num": np.array(["12", "34"]), "col": np.array(["1", "2", "3"]),
                                           "one": "42", "s": {"label": "7"}})
    with h5py.File(tmp_path / "v73.mat", "w") as f:  # MATLAB's layout: UTF-16 code units, transposed
        for name, rows in (("num", ["12", "34"]), ("col", ["1", "2", "3"]), ("one", ["42"]), ("s/label", ["7"])):
            d = f.create_dataset(name, data=np.array([[ord(c) for c in row] for row in rows], dtype=np.uint16).T)
            d.attrs["MATLAB_class"] = np.bytes_("char")
    assert list(_load(tmp_path / "v73.mat")[0]["num"]) == list(_load(tmp_path / "v5.mat")[0]["num"]) == ["12", "34"]
    for name in ("v5.mat", "v73.mat"):
        data = _load(tmp_path / name)[0]
        for spec in ("num", "num[0]", "col", "col[0]", "one", "s.label"):
            with pytest.raises(DataError, match=re.escape(f"variable {spec!r} is text (a MATLAB char array), not "
                                                          f"numbers")):
                _pick(tmp_path / name, data, spec)


def test_only_the_variables_a_config_names_are_read_from_a_mat_file(tmp_path):
    """A Simulink log holds many signals, and loading every one took 10× the time of the two a config names: only
    those are read (v5 and v7.3); the others are kept by name, so a misspelt variable still lists them all."""
    from flexid.errors import DataError
    from flexid.ingest.mat import NOT_READ, _load, _pick

    u, y = np.linspace(0.0, 1.0, 20), np.cos(np.arange(20.0))
    data = {"u": u, "y": y, "other": np.ones(5), "log": {"tip": y}}
    for path in _v5_and_v73(tmp_path, data):
        read, _ = _load(path, {"u", "log"})
        np.testing.assert_array_equal(_pick(path, read, "log.tip"), y)
        np.testing.assert_array_equal(_pick(path, read, "u"), u)
        assert read["y"] is NOT_READ and read["other"] is NOT_READ, path
        with pytest.raises(DataError, match="no variable 'tipp' .there is: ") as exc:
            _pick(path, read, "tipp")
        assert all(n in str(exc.value) for n in data), str(exc.value)


def test_a_header_or_a_comment_block_longer_than_the_head_is_read_whole(tmp_path):
    """The first data line is found however far into the file it is and read however long it is: a header of
    6000 strain gauges before the channels (120 kB, twice the 64 kB the head was once read in) named its columns up to the 2429th only (no
    column 'torque'), and 3000 comment lines (100 kB) of a DAQ's settings were 'no data line'."""
    from flexid.ingest.text import read_text
    from flexid.settings.ingest import Recording

    n, gauges = 50, 6000
    t, u, y = (list(map(float, a)) for a in (np.arange(n) * 1e-3, np.sin(np.arange(n) * 0.3), np.cos(np.arange(n) * 0.2)))
    names = ["time", *(f"strain_gauge_{i:05d}" for i in range(gauges)), "torque", "tip"]
    rows = [",".join([f"{t[k]!r}", *["0.5"] * gauges, f"{u[k]!r}", f"{y[k]!r}"]) for k in range(n)]
    assert len(",".join(names)) > 1 << 16
    (tmp_path / "wide.csv").write_text("\r\n".join([",".join(names), *rows]) + "\r\n")
    comments = [f"# parameter_{i} = {0.1 * i!r}" for i in range(3000)]
    assert len("\n".join(comments)) > 1 << 16
    short = [f"{t[k]!r},{u[k]!r},{y[k]!r}" for k in range(n)]
    (tmp_path / "commented.csv").write_text("\n".join([*comments, "time,torque,tip", *short]) + "\n")
    rec = Recording(path="x.csv", time="time", channels={"u": {"column": "torque"}, "y": {"column": "tip"}})
    for name in ("wide.csv", "commented.csv"):
        got = read_text(tmp_path / name, rec)
        assert got.info["header"] is True and got.info["rows"] == n, name
        np.testing.assert_array_equal(got.time, t)
        np.testing.assert_array_equal(got.channels["u"], u)
        np.testing.assert_array_equal(got.channels["y"], y)


@pytest.mark.parametrize("end", ["\n", "\r\n", "\r"])
def test_the_first_data_line_is_found_where_pandas_splits_lines(tmp_path, end):
    """Its line number and text with LF, CR LF or lone-CR line ends (pandas' parser ends a line at each), after
    comment, blank and indented comment lines; a form feed inside a line ends no line (pandas reads it into the
    cell), as the error path's line numbers (:func:`_data_lines`) count them too."""
    import flexid.ingest.text as text

    p = tmp_path / "r.csv"
    p.write_bytes((end.join(["# rig", "", "  # indented", "t,u\x0cnote,y", "0,1,2"]) + end).encode())
    assert text._head_line(p, "#") == (4, "t,u\x0cnote,y")
    assert text._data_lines(p, "#", True, {0}) == {0: (5, "0,1,2")}


def test_a_gap_in_the_first_row_of_a_headerless_file_is_a_gap_not_a_header(tmp_path):
    """An empty cell is a gap (docs/recordings.md), also in the first row: header detection took '0.0,0.1,' for a
    header, so the first sample was dropped without a word (2999 rows, no gap reported, gaps: error passed)."""
    from flexid.errors import DataError
    from flexid.ingest.process import to_record
    from flexid.ingest.text import read_text
    from flexid.settings.ingest import Recording

    n = 40
    t, u, y = (k * 1e-3 for k in range(n)), [0.1 * (-1) ** (k // 3) for k in range(n)], [1e-3 * k for k in range(n)]
    rows = [f"{a!r},{b!r},{c!r}" for a, b, c in zip(t, u, y)]
    rows[0] = rows[0].rsplit(",", 1)[0] + ","  # the tip sensor not ready at t = 0
    (tmp_path / "rec.csv").write_text("\n".join(rows) + "\n")
    rec = Recording(path="rec.csv", time=0, gaps="interpolate", channels={"u": {"column": 1}, "y": {"column": 2}})
    raw = read_text(tmp_path / "rec.csv", rec)
    assert raw.info["header"] is False and raw.info["rows"] == n
    record = to_record(raw, rec)
    np.testing.assert_array_equal(record.channels["u"], u)
    np.testing.assert_array_equal(record.channels["y"], [y[1], *y[1:]])  # a gap at the start holds the next value
    assert record.gaps["y"]["count"] == 1 and record.gaps["y"]["runs"][0]["start"] == 0
    with pytest.raises(DataError, match=r"line 1, column 2: channel 'y' is nan"):
        to_record(raw, rec.model_copy(update={"gaps": "error"}))
    for cell in ("#N/A", "NA", "null"):  # what pandas reads as NaN further down (Excel's #N/A): a gap in row 0 too
        (tmp_path / "rec.csv").write_text("\n".join([rows[0] + cell, *rows[1:]]) + "\n")
        raw = read_text(tmp_path / "rec.csv", rec)
        assert raw.info["header"] is False and raw.info["rows"] == n, cell
        np.testing.assert_array_equal(to_record(raw, rec).channels["y"], [y[1], *y[1:]])


@pytest.mark.parametrize("sep", [",", "\t", " "])
def test_an_indented_comment_line_is_skipped_as_a_comment_line(tmp_path, sep):
    """'   # the rig paused' is a comment line (docs/recordings.md: '#' comment lines), as this reader's line numbers
    count it; pandas' parser read it as a row: a row of gaps (a time 'nan is not finite' named on the next line),
    a tab cell "not a number" two lines off, or with sample_time and gaps: interpolate one more sample, filled."""
    from flexid.errors import DataError
    from flexid.ingest.process import to_record
    from flexid.ingest.text import read_text
    from flexid.settings.ingest import Recording

    n = 300
    t, u, y = [k * 1e-3 for k in range(n)], [0.1 * (-1) ** (k // 3) for k in range(n)], [1e-3 * k for k in range(n)]
    rows = [sep.join(["t", "u", "y"]), *(sep.join([f"{a!r}", f"{b!r}", f"{c!r}"]) for a, b, c in zip(t, u, y))]
    rows.insert(101, "   # the rig paused")  # line 102, between the samples 99 and 100
    rows.insert(202, "\t# restarted")
    (tmp_path / "rec.txt").write_text("\n".join(rows) + "\n")
    for time in ("t", None):
        rec = Recording(path="rec.txt", time=time, sample_time=None if time else 1e-3, gaps="interpolate",
                        channels={"u": {"column": "u"}, "y": {"column": "y"}})
        record = to_record(read_text(tmp_path / "rec.txt", rec), rec)
        np.testing.assert_array_equal(record.channels["u"], u)
        np.testing.assert_array_equal(record.channels["y"], y)
        assert record.gaps["y"]["count"] == 0
    rows[250] = rows[250].replace(f"{y[247]!r}", "ovfl")  # line 251: sample 247, after both comment lines
    (tmp_path / "rec.txt").write_text("\n".join(rows) + "\n")
    with pytest.raises(DataError, match=r"line 251, column 2 \('y'\): 'ovfl' is not a number"):
        read_text(tmp_path / "rec.txt", rec)


@pytest.mark.parametrize("sep, header", [
    (",", 'time,"torque, N m","tip, m"'),  # Excel and csv.writer quote a name that holds the delimiter
    (";", '"time";"torque; N m";"tip, m"'),  # the comma inside quotes made the delimiter 'comma'
    (" ", 'time "torque; N m" "tip, m"'),
])
def test_a_quoted_header_name_that_holds_the_delimiter_is_one_column(tmp_path, sep, header):
    """A quoted name is one field, as pandas' parser reads the data: 'torque, N m' was split in two, so the header had
    5 columns for 3 in each row ('ragged rows: ... line 1: 5') and the name was 'no column'."""
    from flexid.ingest.text import read_text
    from flexid.settings.ingest import Recording

    n = 30
    t, u, y = [k * 1e-3 for k in range(n)], [0.1 * (-1) ** (k // 3) for k in range(n)], [1e-3 * k for k in range(n)]
    rows = [header, *(sep.join([f"{a!r}", f"{b!r}", f"{c!r}"]) for a, b, c in zip(t, u, y))]
    (tmp_path / "rec.csv").write_text("\n".join(rows) + "\n")
    torque = "torque, N m" if sep == "," else "torque; N m"
    for columns in ((torque, "tip, m"), (1, 2)):
        rec = Recording(path="rec.csv", time="time" if columns[0] != 1 else 0,
                        channels={"u": {"column": columns[0]}, "y": {"column": columns[1]}})
        raw = read_text(tmp_path / "rec.csv", rec)
        assert raw.info["delimiter"] == {",": "comma", ";": "semicolon", " ": "whitespace"}[sep]
        np.testing.assert_array_equal(raw.time, t)
        np.testing.assert_array_equal(raw.channels["u"], u)
        np.testing.assert_array_equal(raw.channels["y"], y)


def test_a_file_whose_lines_end_in_a_lone_cr_has_its_lines_named(tmp_path):
    """pandas' parser ends a line at a lone CR (classic Mac OS text) too; the line numbers were counted at LF only, so
    the whole file was line 1: a short row passed the ragged check (gaps: interpolate filled it as a gap) and a
    bad cell was named 'data row 100'."""
    from flexid.errors import DataError
    from flexid.ingest.text import read_text
    from flexid.settings.ingest import Recording

    n = 300
    rows = ["t,u,y", *(f"{k * 1e-3!r},{0.1 * (-1) ** (k // 3)!r},{1e-3 * k!r}" for k in range(n))]
    rec = Recording(path="rec.csv", time="t", gaps="interpolate", channels={"u": {"column": "u"}, "y": {"column": "y"}})
    short = [*rows[:201], rows[201].rsplit(",", 1)[0], *rows[202:]]  # line 202: sample 200 without its y
    (tmp_path / "rec.csv").write_bytes("\r".join(short).encode() + b"\r")
    with pytest.raises(DataError, match=r"ragged rows: line 202 has 2 fields, the columns read need 3"):
        read_text(tmp_path / "rec.csv", rec)
    bad = [*rows[:101], rows[101].rsplit(",", 1)[0] + ",ovfl", *rows[102:]]
    (tmp_path / "rec.csv").write_bytes("\r".join(bad).encode() + b"\r")
    with pytest.raises(DataError, match=r"line 102, column 2 \('y'\): 'ovfl' is not a number"):
        read_text(tmp_path / "rec.csv", rec)

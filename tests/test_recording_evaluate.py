"""Evaluate on a recording names the recording's channels: the figures, responses.mcap, report.json and report.md
call the input and the output by their configured names and units (as ingest's own figures and signals.mcap do),
never the simulated beam's "hub torque" (N m) and "tip displacement" (m).

The recording is configs/recording.yaml's example rig (flexid's own simulation written to CSV by
tests/ingest_fixtures.py), read as channels ``drive`` (V) and ``laser`` (mm, scale 1000). ingest, identify and tune run as the CLI
does; evaluate runs in this process so that its figures can be read through matplotlib's public API
(``Figure.savefig`` is wrapped to keep each figure, as tests/test_plots.py does) instead of as pixels.
"""

from __future__ import annotations

import json

import pytest
from ingest_fixtures import write_example_recording
from matplotlib.figure import Figure
from matplotlib.text import Text
from small_config import flexid_cli

from flexid.settings import load_config
from flexid.stages import StageContext
from flexid.stages import evaluate as evaluate_stage
from flexid.store.folder import RunFolder

RECORDING = """name: rec
seed: 1
ingest:
  estimation:
    path: recordings/rig-prbs.csv
    time: time
    channels: &channels
      drive: {column: torque, unit: V}
      laser: {column: tip, unit: mm, scale: 1000.0}
  validation:
    path: recordings/rig-manoeuvre.csv
    time: time
    channels: *channels
identify:
  input: drive
  output: laser
  decimate: 4
  decimation_filter: causal
  orders: [12]
  integrators: 2
  validation: experiment
  initial_covariance: exact
tune:
  controller: pid2dof
  filter_coefficient: 10.0
  notch: {enabled: true, mode: 1, zeta_zero: 0.05, zeta_pole: 0.5}
  bounds: {kp: [0, 8], ki: [0, 8], kd: [0, 3], b: [0, 2]}
  horizon: 4.0
  plants: [model, model_samples]
  uncertainty: {samples: 2}
  optimizers: [pso]
  pso: {particles: 6, iterations: 3}
evaluate:
  plants: [model]
"""
#: the simulated beam's names, which no evaluate artifact of a recording may show
SIMULATED = ("hub torque", "tip displacement", "N m")


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """The recording run up to tune by the CLI, then evaluate here; ``(root, {figure name: Figure})``."""
    cwd = tmp_path_factory.mktemp("rec")
    write_example_recording(cwd)
    (cwd / "rec.yaml").write_text(RECORDING)
    for stage in ("ingest", "identify", "tune"):
        r = flexid_cli(stage, "rec.yaml", "--quiet", cwd=cwd)
        assert r.returncode == 0, r.stderr
    config, text = load_config(cwd / "rec.yaml")
    ctx = StageContext(config=config, config_text=text, run=RunFolder(cwd / "runs", "rec", cwd / "rec.yaml"), quiet=True)
    figures: dict[str, Figure] = {}
    original = Figure.savefig

    def capture(self, path, **kw):
        original(self, path, **kw)  # the stage commits the file
        figures[path.name] = self

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Figure, "savefig", capture)
        evaluate_stage.run(ctx)
    return cwd / "runs/rec", figures


def _texts(fig: Figure) -> list[str]:
    return [t.get_text() for t in fig.findobj(Text) if t.get_text()]


def test_the_evaluate_figures_label_the_recordings_channels_and_units(evaluated):
    _, figures = evaluated
    assert {"control.png", "disturbance.png", "step_responses.png", "disturbed.png"} <= set(figures)
    control = figures["control.png"].axes[0]
    assert control.get_ylabel() == "drive (V)" and "drive" in control.get_title()
    for name in ("step_responses.png", "step_responses_all.png", "disturbed.png"):
        ax = figures[name].axes[0]
        assert ax.get_ylabel() == "laser (normalised)", name
        assert [c.get_ylabel() for c in ax.child_axes] == ["laser (mm)"], name
    assert [c.get_ylabel() for c in figures["disturbance.png"].axes[0].child_axes] == ["drive (V)"]
    for name, fig in figures.items():
        shown = " | ".join(_texts(fig))
        assert not any(s in shown for s in SIMULATED), (name, shown)
        assert "FD beam" not in shown, (name, shown)  # a recording has no FD beam


def test_responses_mcap_titles_the_torque_field_by_the_input_channel_and_its_unit(evaluated):
    from mcap.reader import make_reader

    root, _ = evaluated
    with open(root / "evaluate/responses.mcap", "rb") as f:
        schemas = {s.name: s.data.decode() for s in make_reader(f).get_summary().schemas.values()}
    block = [line for line in schemas["flexid/msg/Response"].splitlines() if line.startswith("float64[] ")]
    assert "float64[] torque  # drive [V]" in block
    assert "float64[] output  # laser (normalised) [1 (normalised output)]" in block
    props = json.loads(schemas["ResponseSample"])["properties"]
    assert (props["torque"]["title"], props["torque"]["unit"]) == ("drive", "V")
    for text in schemas.values():
        assert not any(s in text for s in SIMULATED), text


def test_report_json_and_report_md_state_the_recordings_units(evaluated):
    root, _ = evaluated
    report = json.loads((root / "evaluate/report.json").read_text())
    assert report["units"]["effort"] == "V"
    assert report["units"]["deviation"].endswith("mm)")
    md = (root / "evaluate/report.md").read_text()
    assert "V of drive" in md and "| peak drive (V) |" in md
    assert not any(s in md for s in ("hub torque", "N m", "tip displacement")), md
    # tune's uncertainty models, the table report.json has, in the report too
    assert "## Robustness: the controllers on the model's uncertainty" in md
    for row in report["model_robustness"]:
        assert f"| {row['optimizer'].upper()} | {row['plant']} |" in md


def test_the_exported_controller_names_the_recordings_channels_and_units(evaluated, tmp_path):
    """flexid export of a recording: flexid_controller.h/.c and controller.json's saturation call the control
    signal by the input channel and its unit (drive, V) and the measurement by the output's (laser, mm), not
    "the torque (N m)"; the limits of export.torque_limits are in the input channel's unit."""
    import shutil

    root, _ = evaluated
    cwd = tmp_path / "rec"
    shutil.copytree(root.parents[1], cwd)
    with open(cwd / "rec.yaml", "a") as f:
        f.write("export:\n  torque_limits: [-0.5, 0.5]\n")
    r = flexid_cli("export", "rec.yaml", "--quiet", cwd=cwd)
    assert r.returncode == 0, r.stderr
    export = cwd / "runs/rec/export"
    header, source = (export / "flexid_controller.h").read_text(), (export / "flexid_controller.c").read_text()
    assert "r, y: laser (mm); returns drive (V)" in header, header
    assert "u: normalised control (drive / FLEXID_U_SCALE)" in header, header
    assert "[-0.5, 0.5] V" in source, source
    for text in (header, source):
        assert not any(s in text for s in SIMULATED) and "torque (" not in text
    saturation = json.loads((export / "controller.json").read_text())["saturation"]
    assert saturation["unit"] == "V"
    assert "drive = u_scale * u" in saturation["equation"] and "torque" not in saturation["equation"], saturation

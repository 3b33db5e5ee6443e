"""The exported C99 controller reproduces evaluate's control signal from its recorded r and y.

``flexid export`` writes flexid_controller.h/.c; they are compiled here with the system C compiler
(skipped with the reason when there is none) into a driver that reads r[k], y[k] and prints u[k]
(%.17g). The reference is evaluate's ``responses.mcap`` (read with the mcap library): the control
each loop applied, computed by flexid's closed-loop simulation (a different realisation: the loop's
joint state space). Tolerances: double 1e-12 of max|u| (two realisations of the same recurrence
round differently, ~1e-16 per operation over a few thousand samples); float 1e-5 of max|u|
(float's 6e-8 per operation, accumulated by the integrator over the horizon).
"""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
from ingest_fixtures import read_mcap_record
from small_config import flexid_cli

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc, clang) on PATH")

DRIVER = r"""
#include <stdio.h>
#include "flexid_controller.h"
int main(int argc, char **argv) {
    flexid_controller_state s;
    double r, y;
    flexid_controller_init(&s, (flexid_controller_id)(argv[1][0] - '0'));
    while (scanf("%lf %lf", &r, &y) == 2) printf("%.17g\n", (double)flexid_controller_step(&s, (FLEXID_REAL)r, (FLEXID_REAL)y));
    return argc > 2;
}
"""


def _responses(path, topic):
    return read_mcap_record(path, topic)


def _compile(folder, out, *flags):
    (folder / "driver.c").write_text(DRIVER)
    cmd = [CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", *flags, "-o", str(out),
           str(folder / "driver.c"), str(folder / "flexid_controller.c"), "-I", str(folder)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out


def _drive(exe, index, r, y):
    text = "\n".join(f"{a!r} {b!r}" for a, b in zip(r.tolist(), y.tolist())) + "\n"
    proc = subprocess.run([str(exe), str(index)], input=text, capture_output=True, text=True, check=True)
    return np.array([float(v) for v in proc.stdout.split()])


@pytest.mark.parametrize("fixture", ["small_run", "constrained_run"])
def test_c_controller_gives_evaluates_control(request, tmp_path, fixture):
    run = request.getfixturevalue(fixture).copy(tmp_path / "run")
    proc = flexid_cli("export", run.config.name, "--runs-dir", "runs", "--quiet", cwd=run.cwd)
    assert proc.returncode == 0, proc.stderr
    export = run.root / "export"
    doc = json.loads((export / "controller.json").read_text())
    names = list(doc["controllers"])
    assert names and all(doc["controllers"][n]["difference_equation"]["den"][0] == 1.0 for n in names)
    exe_d = _compile(export, tmp_path / "drv_double")
    exe_f = _compile(export, tmp_path / "drv_float", "-DFLEXID_CONTROLLER_FLOAT")
    plants = json.loads((run.root / "evaluate/report.json").read_text())["plants"]
    for name in names:
        i = doc["c_ids"][name]
        for plant in plants:
            for label in ("step", "disturbed"):
                rec = _responses(run.root / "evaluate/responses.mcap", f"/{name}/{plant}/{label}")
                u = rec["control"]
                scale = np.max(np.abs(u))
                np.testing.assert_allclose(_drive(exe_d, i, rec["reference"], rec["output"]), u, rtol=0, atol=1e-12 * scale)
                np.testing.assert_allclose(_drive(exe_f, i, rec["reference"], rec["output"]), u, rtol=0, atol=1e-5 * scale)


def test_difference_equations_match_the_realisation(small_run, tmp_path):
    """controller.json's difference equations, run as a literal loop, give the C controller's u."""
    run = small_run.copy(tmp_path / "run")
    assert flexid_cli("export", run.config.name, "--runs-dir", "runs", "--quiet", cwd=run.cwd).returncode == 0
    doc = json.loads((run.root / "export/controller.json").read_text())
    rng = np.random.default_rng(2)
    r, y = np.ones(400), np.cumsum(rng.standard_normal(400)) * 0.01
    exe = _compile(run.root / "export", tmp_path / "drv")
    for name, c in doc["controllers"].items():
        i = doc["c_ids"][name]
        de = c["difference_equation"]
        den, nr, ny = (np.array(de[k], dtype=float) for k in ("den", "num_r", "num_y"))
        u = np.zeros(r.size)
        for k in range(r.size):  # den(q⁻¹) u = num_r(q⁻¹) r + num_y(q⁻¹) y, ascending powers of q⁻¹
            acc = sum(nr[j] * r[k - j] + ny[j] * y[k - j] for j in range(len(nr)) if k - j >= 0)
            acc -= sum(den[j] * u[k - j] for j in range(1, len(den)) if k - j >= 0)
            u[k] = acc
        np.testing.assert_allclose(_drive(exe, i, r, y), u, rtol=0, atol=1e-9 * np.max(np.abs(u)))


@pytest.mark.parametrize("controller", ["pid", "pid2dof"])
def test_c_controller_with_a_notch_matches_python_control(tmp_path, controller):
    """With the notch on the measurement: the C code against python-control's simulation of
    u = C_r r − C_y y (flexid.api.Controller.to_control_2dof, transfer functions built from eq. 24,
    the notch polynomials and the set-point weight; tolerance 1e-9 of max|u|: two realisations of the
    same rational functions over 600 samples)."""
    control = pytest.importorskip("control")
    from flexid.api import Controller
    from flexid.controller_c import c_sources, difference_equation, realisation

    c = Controller("ga", 1.3, 0.7, 0.05, 0.6 if controller == "pid2dof" else None, 40.0, 0.002, 0.1, raw={},
                   notch={"frequency_hz": 13.0, "zeta_zero": 0.05, "zeta_pole": 0.5}, controller=controller)
    m = realisation(c)
    assert m["A"].shape == (4, 4)
    doc = {"controllers": {"ga": {"state_space": {k: v.tolist() for k, v in m.items()}, "Ts": c.Ts,
                                  "difference_equation": difference_equation(m)}},
           "c_ids": {"ga": 0}, "u_scale": 1.0, "y_scale": 1.0}
    header, source = c_sources(doc, "test")
    (tmp_path / "flexid_controller.h").write_text(header)
    (tmp_path / "flexid_controller.c").write_text(source)
    exe = _compile(tmp_path, tmp_path / "drv")
    rng = np.random.default_rng(8)
    k = 600
    r = np.where(np.arange(k) > 20, 1.0, 0.0)
    y = np.cumsum(rng.standard_normal(k)) * 0.02
    Cr, Cy = c.to_control_2dof()
    t = np.arange(k) * c.Ts
    u_ref = control.forced_response(Cr, t, r).outputs - control.forced_response(Cy, t, y).outputs
    u = _drive(exe, 0, r, y)
    np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-9 * np.max(np.abs(u_ref)))


def _accepted(*flags) -> bool:
    """Whether the C compiler builds an empty unit with ``flags`` (e.g. x86's -mfpmath=387 elsewhere: no)."""
    proc = subprocess.run([CC, *flags, "-x", "c", "-c", "-o", "/dev/null", "-"], input="int x;\n", capture_output=True,
                          text=True)
    return proc.returncode == 0


#: an FPU with excess precision: x87 arithmetic in GCC's default GNU C mode (-fexcess-precision=fast)
X87 = ("-std=gnu99", "-mfpmath=387")


@pytest.mark.parametrize("flags", [(), pytest.param(X87, marks=pytest.mark.skipif(
    CC is None or not _accepted(*X87), reason="the compiler does not build for x87 (-mfpmath=387)"))])
def test_a_float_controller_holds_over_a_long_run_at_a_fast_rate(tmp_path, flags):
    """The paper's loop rate (20 µs) over 10 s, 500 000 samples: the float build within 1e-6 of max|u| of the
    realisation run in float64 by scipy.signal.lfilter (its transfer functions from scipy.signal.ss2tf).

    The PID's poles sit at z = 1 (integrator) and 1 − N·Ts = 0.998 (derivative filter): a float table of A holds
    0.998 to 3e-8, 1e-5 of the filter's 1 − a, and the integrator adds increments of ~1e-4·e to a state of order 1
    every sample, each rounded to float's 6e-8 · |x|. The step takes A − I in double and adds the increment with
    the rounding carried (Kahan): before, 8.9e-6 of max|u| after 10 000 samples and 4e-5 after 500 000 (measured);
    now a few of float's 6e-8 per term of u (1.6e-7 measured), so 1e-6. With x87 arithmetic in GNU C mode the
    sum stayed in an 80-bit register, its carry was 0 and the float build lost 7.4e-6 of max|u| again (measured);
    the new state is volatile (stored, so rounded to float) and holds 1e-6 there too."""
    from scipy.signal import lfilter, ss2tf

    from flexid.control.pid import PIDStructure, controller_state_space
    from flexid.controller_c import c_sources

    Ts, N, gains = 2e-5, 100.0, np.array([110.0, 10.0, 0.2])  # the paper config's tuned PID (on its bounds)
    M = controller_state_space(PIDStructure.named("pid", N, Ts, None), gains)
    A, B, C, D = M.A[0], M.B[0], M.C[0], M.D[0]
    doc = {"controllers": {"ga": {"state_space": {"A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": D.tolist()},
                                  "Ts": Ts}}, "c_ids": {"ga": 0}, "u_scale": 1.0, "y_scale": 1.0}
    header, source = c_sources(doc, "test")
    (tmp_path / "flexid_controller.h").write_text(header)
    (tmp_path / "flexid_controller.c").write_text(source)
    exe = _compile(tmp_path, tmp_path / "drv", "-DFLEXID_CONTROLLER_FLOAT", *flags)
    t = np.arange(500_000) * Ts
    r = np.ones(t.size)
    y = (1 - np.exp(-t / 0.5) + 1e-3 * np.sin(2 * np.pi * 13.25 * t)).astype(np.float32).astype(float)  # as fed
    u_ref = sum(lfilter(*(np.ravel(p) for p in ss2tf(A, B[:, j:j + 1], C[None, :], np.array([[D[j]]]))), x)
                for j, x in enumerate((r, y)))
    np.testing.assert_allclose(_drive(exe, 0, r, y), u_ref, rtol=0, atol=1e-6 * np.max(np.abs(u_ref)))


# -- with the input shaper on the reference (tune.shaper, docs/shaping.md) --------------------------------

#: ``drv R0 ID``: init_at(R0) (``-``: plain init) of controller ID, then u[k] of every "r y" line on stdin
INIT_AT_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "flexid_controller.h"
int main(int argc, char **argv) {
    flexid_controller_state s;
    double r, y;
    flexid_controller_id id = (flexid_controller_id)atoi(argv[2]);
    if (argv[1][0] == '-') flexid_controller_init(&s, id);
    else flexid_controller_init_at(&s, id, (FLEXID_REAL)atof(argv[1]));
    while (scanf("%lf %lf", &r, &y) == 2) printf("%.17g\n", (double)flexid_controller_step(&s, (FLEXID_REAL)r, (FLEXID_REAL)y));
    return argc != 3;
}
"""


def _pass_through_export(folder, shaper):
    """flexid_controller.h/.c of one controller u = r (A, B, C = 0, D = [1, 0]) behind ``shaper``
    (a GridShaper): its u is the C shaper's output alone."""
    from flexid.controller_c import c_sources, shaper_document
    from flexid.documents import ShaperDocument

    m = {"A": [[0.0]], "B": [[0.0, 0.0]], "C": [0.0], "D": [1.0, 0.0]}
    doc = {"controllers": {"ga": {"state_space": m, "Ts": shaper.time_step}}, "c_ids": {"ga": 0},
           "u_scale": 1.0, "y_scale": 1.0, "shaper": shaper_document(ShaperDocument.model_validate(shaper.as_dict()))}
    header, source = c_sources(doc, "test")
    (folder / "flexid_controller.h").write_text(header)
    (folder / "flexid_controller.c").write_text(source)
    (folder / "driver.c").write_text(INIT_AT_DRIVER)
    return doc["shaper"]


def _run(exe, r, r0: str = "-", index: int = 0, y=None):
    """u[k] of INIT_AT_DRIVER's controller ``index`` started by init_at(``r0``) (``-``: init) on ``r`` and ``y`` (default 0)."""
    y = np.zeros(len(r)) if y is None else y
    text = "\n".join(f"{a!r} {b!r}" for a, b in zip(np.asarray(r).tolist(), np.asarray(y).tolist())) + "\n"
    proc = subprocess.run([str(exe), r0, str(index)], input=text, capture_output=True, text=True, check=True)
    return np.array([float(v) for v in proc.stdout.split()])


@pytest.mark.parametrize("flags, tol", [((), 1e-15), (("-DFLEXID_CONTROLLER_FLOAT",), 1e-6)])
def test_c_shaper_is_the_sum_of_delayed_amplitudes(tmp_path, flags, tol):
    """The C ring buffer (behind a pass-through controller) on a random reference against
    Σ A_i r[k − n_i] written out here (r = 0 before k = 0, as init leaves it) and GridShaper.apply;
    a ZVD × ZV × ZV shaper split between samples (10 impulses over 57 samples). Tolerances: double
    rounding of the 10-term sum (1e-15 of max|r|), float's 6e-8 per term (1e-6 of max|r|)."""
    from flexid.control.shaping import design_shaper

    g = design_shaper(["zvd", "zv", "zv"], [13.0, 34.8, 63.5], [0.02, 0.01, 0.01]).on_grid(1e-3, "split")
    sh = _pass_through_export(tmp_path, g)
    assert sh["samples"] == g.samples.tolist() and len(sh["fir"]) == g.samples[-1] + 1
    exe = _compile_driver(tmp_path, tmp_path / "drv", *flags)
    rng = np.random.default_rng(11)
    r = rng.standard_normal(3 * (g.samples[-1] + 1) + 7)
    want = np.zeros(r.size)
    for k in range(r.size):
        for n, a in zip(sh["samples"], sh["amplitudes"]):
            if k - n >= 0:
                want[k] += a * r[k - n]
    got = _run(exe, r)
    np.testing.assert_allclose(got, want, rtol=0, atol=tol * np.max(np.abs(r)))
    np.testing.assert_allclose(got, g.apply(r), rtol=0, atol=tol * np.max(np.abs(r)))


def test_shaper_initialised_at_a_reference_stays_at_rest(tmp_path):
    """init_at(r0) fills the buffer with r0: a constant r0 comes out as r0 at every sample, while plain
    init (buffer 0) gives the shaped step r0 Σ_{n_i ≤ k} A_i (tolerance 1e-15: the sum of A_i r0 rounds)."""
    from flexid.control.shaping import design_shaper

    g = design_shaper(["zvd"], [13.0], [0.02]).on_grid(1e-3, "split")
    _pass_through_export(tmp_path, g)
    exe = _compile_driver(tmp_path, tmp_path / "drv")
    r = np.full(3 * (g.samples[-1] + 1), 0.75)
    np.testing.assert_allclose(_run(exe, r, "0.75"), r, rtol=0, atol=1e-15)
    levels = np.array([sum(a for n, a in zip(g.samples, g.amplitudes) if n <= k) for k in range(r.size)])
    np.testing.assert_allclose(_run(exe, r), 0.75 * levels, rtol=0, atol=1e-15)
    assert np.ptp(_run(exe, r)) > 0.5  # the shaped step does move: the at-rest case is not vacuous


@pytest.fixture(scope="module")
def shaped_run(tmp_path_factory):
    """The small run, pid2dof with a ZVD × ZV shaper on the reference (as tests/test_shaping.py), tuned and evaluated."""
    from small_config import SMALL_REST, SmallRun, small_config

    tmp = tmp_path_factory.mktemp("shaped_c")
    rest = SMALL_REST.replace("tune:\n", "tune:\n  controller: pid2dof\n"
                              "  shaper: {kinds: [zvd, zv], frequencies_hz: [13.0, 40.0], damping: 0.02}\n", 1)
    (tmp / "small.yaml").write_text(small_config("small", 5, rest))
    proc = flexid_cli("run", "small.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp, timeout=600)
    assert proc.returncode == 0, proc.stderr
    proc = flexid_cli("export", "small.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    return SmallRun(tmp, tmp / "small.yaml", tmp / "runs")


def _compile_driver(folder, out, *flags):
    cmd = [CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", *flags, "-o", str(out),
           str(folder / "driver.c"), str(folder / "flexid_controller.c"), "-I", str(folder)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out


def test_shaped_c_controller_gives_evaluates_control_from_the_unshaped_reference(shaped_run, tmp_path):
    """The C step function, fed the commanded (unshaped) reference and the recorded y of the shaped
    loops, shapes it itself and returns flexid's u (double 1e-12, float 1e-5 of max|u|, as above)."""
    export = shaped_run.root / "export"
    doc = json.loads((export / "controller.json").read_text())
    result = json.loads((shaped_run.root / "tune/result.json").read_text())["shaper"]
    sh = doc["shaper"]
    assert sh["samples"] == result["samples"] and sh["amplitudes"] == result["amplitudes"]
    assert sh["times"] == result["times"] and len(sh["fir"]) == result["samples"][-1] + 1
    np.testing.assert_array_equal(np.array(sh["fir"])[result["samples"]], result["amplitudes"])
    exe_d = _compile(export, tmp_path / "drv_double")
    exe_f = _compile(export, tmp_path / "drv_float", "-DFLEXID_CONTROLLER_FLOAT")
    plants = json.loads((shaped_run.root / "evaluate/report.json").read_text())["plants"]
    responses = shaped_run.root / "evaluate/responses.mcap"
    for name in doc["controllers"]:
        i = doc["c_ids"][name]
        for plant in plants:
            r = _responses(responses, f"/{name}/{plant}/unshaped")["reference"]  # the commanded step
            assert np.ptp(r) == 0 and r[0] != 0
            for label in ("step", "disturbed"):
                rec = _responses(responses, f"/{name}/{plant}/{label}")
                assert r.size == rec["output"].size
                # the loop was driven by the shaped step: the C code must shape it, not be given it
                assert np.max(np.abs(rec["reference"] - r)) > 0.1 * abs(r[0])
                u = rec["control"]
                scale = np.max(np.abs(u))
                np.testing.assert_allclose(_drive(exe_d, i, r, rec["output"]), u, rtol=0, atol=1e-12 * scale)
                np.testing.assert_allclose(_drive(exe_f, i, r, rec["output"]), u, rtol=0, atol=1e-5 * scale)


def test_unshaped_export_has_no_shaper(small_run, tmp_path):
    run = small_run.copy(tmp_path / "run")
    assert flexid_cli("export", run.config.name, "--runs-dir", "runs", "--quiet", cwd=run.cwd).returncode == 0
    assert "shaper" not in json.loads((run.root / "export/controller.json").read_text())
    assert "SHAPER" not in (run.root / "export/flexid_controller.h").read_text()


def _pass_through(folder, u_scale, saturation):
    """flexid_controller.h/.c of one controller u = r (normalised) with ``saturation`` (controller.json's)."""
    from flexid.controller_c import c_sources

    m = {"A": [[0.0]], "B": [[0.0, 0.0]], "C": [0.0], "D": [1.0, 0.0]}
    doc = {"controllers": {"ga": {"state_space": m, "Ts": 0.004}}, "c_ids": {"ga": 0}, "u_scale": u_scale,
           "y_scale": 1.0, "saturation": saturation}
    header, source = c_sources(doc, "test")
    (folder / "flexid_controller.h").write_text(header)
    (folder / "flexid_controller.c").write_text(source)


@pytest.mark.parametrize("flags", [(), ("-DFLEXID_CONTROLLER_FLOAT",)])
def test_configured_torque_limits_saturate_the_generated_step(tmp_path, flags):
    from flexid.controller_c import saturation_document

    sat = saturation_document((-1.0, 0.5), u_scale=2.0)  # N m -> u in [-0.5, 0.25]
    assert (sat["u_min"], sat["u_max"]) == (-0.5, 0.25)
    _pass_through(tmp_path, 2.0, sat)
    exe = _compile(tmp_path, tmp_path / "drv", *flags)
    r = np.arange(-64, 65) / 64.0  # multiples of 1/64: exact in float too
    np.testing.assert_array_equal(_drive(exe, 0, r, np.zeros_like(r)), np.clip(r, -0.5, 0.25))


def test_limits_defined_when_compiling_take_precedence_over_the_configured_ones(tmp_path):
    """export.torque_limits' clamp is a default: -DFLEXID_U_MAX=... wins (the source redefined it: with
    -Werror a compile error, without it the configured 0.25 clamp stayed)."""
    from flexid.controller_c import saturation_document

    _pass_through(tmp_path, 2.0, saturation_document((-1.0, 0.5), u_scale=2.0))  # u in [-0.5, 0.25]
    exe = _compile(tmp_path, tmp_path / "drv", "-DFLEXID_U_MAX=0.125")
    r = np.arange(-64, 65) / 64.0
    np.testing.assert_array_equal(_drive(exe, 0, r, np.zeros_like(r)), np.clip(r, -0.5, 0.125))


def test_a_run_with_torque_limits_exports_a_clamped_controller(small_run, tmp_path):
    run = small_run.copy(tmp_path / "run")
    export = run.root / "export"
    assert flexid_cli("export", run.config.name, "--runs-dir", "runs", "--quiet", cwd=run.cwd).returncode == 0
    doc = json.loads((export / "controller.json").read_text())
    assert "saturation" not in doc  # no export section: the clamp stays the optional macros
    name = next(iter(doc["controllers"]))
    rec = _responses(run.root / "evaluate/responses.mcap", f"/{name}/model/step")
    u = rec["control"]
    peak = float(np.max(np.abs(u))) * doc["u_scale"]
    lo, hi = -0.5 * peak, 0.25 * peak  # N m; the step response reaches both
    with open(run.config, "a") as f:
        f.write(f"export:\n  torque_limits: [{lo!r}, {hi!r}]\n")
    proc = flexid_cli("export", run.config.name, "--runs-dir", "runs", "--quiet", cwd=run.cwd)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((export / "controller.json").read_text())
    assert doc["saturation"]["torque_min"] == lo and doc["saturation"]["torque_max"] == hi
    exe = _compile(export, tmp_path / "drv")
    clamped = np.clip(u, lo / doc["u_scale"], hi / doc["u_scale"])
    assert np.any(clamped != u)
    out = _drive(exe, doc["c_ids"][name], rec["reference"], rec["output"])
    np.testing.assert_allclose(out, clamped, rtol=0, atol=1e-12 * np.max(np.abs(u)))


def test_torque_limits_that_exclude_zero_are_noted(small_run, tmp_path):
    """Limits [0.1, 0.2] clamp the controller's output at rest (u = 0) to 0.1: exported without a word before."""
    run = small_run.copy(tmp_path / "run")
    with open(run.config, "a") as f:
        f.write("export:\n  torque_limits: [0.1, 0.2]\n")
    proc = flexid_cli("export", run.config.name, "--runs-dir", "runs", "--quiet", cwd=run.cwd)
    assert proc.returncode == 0, proc.stderr
    assert "export.torque_limits [0.1, 0.2] exclude 0" in proc.stderr and "clamped to 0.1" in proc.stderr, proc.stderr


def test_torque_limits_out_of_order_exit_2_naming_the_key(small_run, tmp_path):
    run = small_run.copy(tmp_path / "run")
    with open(run.config, "a") as f:
        f.write("export:\n  torque_limits: [1.0, -1.0]\n")
    proc = flexid_cli("export", run.config.name, "--runs-dir", "runs", "--quiet", cwd=run.cwd)
    assert proc.returncode == 2 and "export.torque_limits" in proc.stderr and "Traceback" not in proc.stderr


def test_torque_limits_beyond_the_bound_say_the_unit_is_the_plant_inputs(small_run, tmp_path):
    """The bound ±1e5 is on the plant input in its own unit: on a recording that is the input channel's (V, counts),
    and the message said "N m ... for a hub torque" without the values given."""
    run = small_run.copy(tmp_path / "run")
    with open(run.config, "a") as f:
        f.write("export:\n  torque_limits: [-200000.0, 1.0]\n")
    proc = flexid_cli("export", run.config.name, "--runs-dir", "runs", "--quiet", cwd=run.cwd)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert "export.torque_limits" in proc.stderr and "±100000" in proc.stderr and "got [-200000, 1]" in proc.stderr
    assert "recording's input channel" in proc.stderr, proc.stderr


CXX = shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")


@pytest.mark.skipif(CXX is None, reason="no C++ compiler (c++, g++, clang++) on PATH")
def test_the_header_links_from_cpp(tmp_path):
    """C++ firmware (an Arduino sketch, a ros2_control hardware interface) includes flexid_controller.h and links
    the C-compiled flexid_controller.c: the header gives its declarations C linkage (extern "C" under
    __cplusplus), else the link fails on the C++-mangled names."""
    _pass_through(tmp_path, 2.0, None)
    obj = tmp_path / "flexid_controller.o"
    c = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-c", "-o", str(obj),
                        str(tmp_path / "flexid_controller.c"), "-I", str(tmp_path)], capture_output=True, text=True)
    assert c.returncode == 0, c.stderr
    (tmp_path / "driver.cpp").write_text(DRIVER.replace("<stdio.h>", "<cstdio>"))
    exe = tmp_path / "drv_cpp"
    cpp = subprocess.run([CXX, "-std=c++11", "-Wall", "-Wextra", "-Werror", "-o", str(exe), str(tmp_path / "driver.cpp"),
                          str(obj), "-I", str(tmp_path)], capture_output=True, text=True)
    assert cpp.returncode == 0, cpp.stderr
    r = np.arange(-8, 9) / 8.0
    np.testing.assert_array_equal(_drive(exe, 0, r, np.zeros_like(r)), r)  # u = r, no clamp


def test_a_file_built_for_double_does_not_link_against_the_float_build(tmp_path):
    """FLEXID_CONTROLLER_FLOAT given to the controller's .c only (a library target's private definition): the
    application's double structs would be passed to float code. The float build's symbols end in _f, so the link
    fails naming one, and each build links with a file built the same way."""
    _pass_through(tmp_path, 2.0, None)
    (tmp_path / "driver.c").write_text(DRIVER)
    objects = {}
    for name, flags in (("double", ()), ("float", ("-DFLEXID_CONTROLLER_FLOAT",))):
        for src in ("driver", "flexid_controller"):
            obj = tmp_path / f"{src}_{name}.o"
            proc = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", *flags, "-c", "-o",
                                   str(obj), str(tmp_path / f"{src}.c"), "-I", str(tmp_path)], capture_output=True, text=True)
            assert proc.returncode == 0, proc.stderr
            objects[src, name] = obj

    def link(app: str, lib: str):
        return subprocess.run([CC, "-o", str(tmp_path / f"drv_{app}_{lib}"), str(objects["driver", app]),
                               str(objects["flexid_controller", lib])], capture_output=True, text=True)

    assert link("double", "double").returncode == 0 and link("float", "float").returncode == 0
    for app, lib in (("double", "float"), ("float", "double")):
        proc = link(app, lib)
        assert proc.returncode != 0 and "flexid_controller_init" in proc.stderr, (app, lib, proc.stderr)


#: -Wdeclaration-after-statement (C90's rule, kept by many firmware code bases): the shaped step called the shaper
#: before its declarations
STRICT = ("-Wconversion", "-Wfloat-conversion", "-Wdouble-promotion", "-Wshadow", "-Wstrict-prototypes",
          "-Wdeclaration-after-statement")


@pytest.mark.parametrize("flags", [(), ("-DFLEXID_CONTROLLER_FLOAT",)])
def test_the_source_compiles_under_an_embedded_builds_warnings(tmp_path, flags):
    """A float build for a microcontroller commonly adds -Wconversion / -Wdouble-promotion with -Werror: every
    double coefficient literal initialising a float table warned (31 errors for configs/recording.yaml's two
    controllers). Coefficients that are not exact in float (0.1, 1/3), a shaper and a saturation, compiled -c."""
    from flexid.control.shaping import design_shaper
    from flexid.controller_c import c_sources, saturation_document, shaper_document
    from flexid.documents import ShaperDocument

    g = design_shaper(["zv"], [13.0], [0.02]).on_grid(1e-3, "split")
    m = {"A": [[0.1, 1 / 3], [0.0, 0.7]], "B": [[0.2, -0.3], [1.0, 0.0]], "C": [0.3, -1 / 7], "D": [0.11, -2.2]}
    doc = {"controllers": {"ga": {"state_space": m, "Ts": 1e-3}}, "c_ids": {"ga": 0}, "u_scale": 0.123,
           "y_scale": 0.456, "saturation": saturation_document((-0.5, 0.5), 0.123),
           "shaper": shaper_document(ShaperDocument.model_validate(g.as_dict()))}
    header, source = c_sources(doc, "test")
    (tmp_path / "flexid_controller.h").write_text(header)
    (tmp_path / "flexid_controller.c").write_text(source)
    cmd = [CC, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", *STRICT, *flags, "-c", "-o",
           str(tmp_path / "fc.o"), str(tmp_path / "flexid_controller.c"), "-I", str(tmp_path)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[:3000]


@pytest.mark.parametrize("unit", ["V */ int oops; /*", "V */ oops /*", "m/*s"])
def test_a_unit_that_closes_a_c_comment_stays_inside_it(tmp_path, unit):
    """A channel's unit (any printable line in the config) is written into the header's comments: ``*/`` ended the
    comment and the rest compiled as code (``int oops;`` became a global, ``oops`` a syntax error)."""
    from flexid.controller_c import c_sources, saturation_document

    m = {"A": [[0.0]], "B": [[0.0, 0.0]], "C": [0.0], "D": [1.0, 0.0]}
    signals = {"input": "u", "input_unit": unit, "output": "tip", "output_unit": unit}
    doc = {"controllers": {"ga": {"state_space": m, "Ts": 0.004}}, "c_ids": {"ga": 0}, "u_scale": 1.0,
           "y_scale": 1.0, "signals": signals, "saturation": saturation_document((-1.0, 1.0), 1.0, unit)}
    header, source = c_sources(doc, "test")
    (tmp_path / "flexid_controller.h").write_text(header)
    (tmp_path / "flexid_controller.c").write_text(source)
    proc = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-c", "-o", str(tmp_path / "fc.o"),
                           str(tmp_path / "flexid_controller.c"), "-I", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[:2000]
    symbols = subprocess.run(["nm", str(tmp_path / "fc.o")], capture_output=True, text=True).stdout
    assert "oops" not in symbols
    assert ("oops" in header) == ("oops" in unit)  # the unit is still said, inside its comment


def _exported(folder, controllers: dict, shaper=None):
    """flexid_controller.h/.c of ``controllers`` (name -> SimpleNamespace of a :class:`flexid.api.Controller`'s
    fields), as controller_document writes them (realisation and rest_state), with the INIT_AT_DRIVER."""
    from flexid.controller_c import c_sources, realisation, rest_state

    doc = {"controllers": {}, "c_ids": {}, "u_scale": 1.0, "y_scale": 0.5}
    for i, (name, c) in enumerate(controllers.items()):
        m = realisation(c)
        doc["c_ids"][name] = i
        doc["controllers"][name] = {"state_space": {k: np.asarray(v).tolist() for k, v in m.items()}, "Ts": c.Ts,
                                    "rest_state": rest_state(m).tolist()}
    if shaper is not None:
        from flexid.controller_c import shaper_document
        from flexid.documents import ShaperDocument

        doc["shaper"] = shaper_document(ShaperDocument.model_validate(shaper.as_dict()))
    header, source = c_sources(doc, "test")
    (folder / "flexid_controller.h").write_text(header)
    (folder / "flexid_controller.c").write_text(source)
    (folder / "driver.c").write_text(INIT_AT_DRIVER)
    return doc




def _pid(controller="pid2dof", kp=3.0, ki=2.5, kd=0.2, b=0.3, notch=None, Ts=0.004):
    from types import SimpleNamespace

    return SimpleNamespace(controller=controller, kp=kp, ki=ki, kd=kd, b=b if controller == "pid2dof" else None,
                           N=20.0, Ts=Ts, notch=notch)


@pytest.mark.parametrize("flags, tol", [((), 1e-12), (("-DFLEXID_CONTROLLER_FLOAT",), 1e-5)])
def test_a_loop_started_at_rest_at_a_reference_stays_at_rest(tmp_path, flags, tol):
    """init_at(r0) then r = y = r0 at every sample: u = 0 throughout (the arm is held where it is: no torque on
    the free hub), for eq. 24, a 2-DOF PID (b = 0.3: its proportional term Kp (b − 1) r0 ≠ 0, made up by the
    integrator's state) and a 2-DOF PID with a notch on the measurement (its states at the notch's DC point);
    with a shaper too. Plain init at the same r0 kicks the 2-DOF controllers by ≈ Kp (b − 1) r0 (the test
    is not vacuous). Tolerance: the state r0·rest rounds to 1e-16 (double) / 6e-8 (float) relative, and the
    integrator accumulates it over 2 000 samples: 1e-12 / 1e-5 of Kp·|r0|."""
    from flexid.control.shaping import design_shaper

    notch = {"frequency_hz": 12.0, "zeta_zero": 0.05, "zeta_pole": 0.5}
    controllers = {"ga": _pid("pid", b=None), "pso": _pid(), "de": _pid(notch=notch)}
    for shaper in (None, design_shaper(["zvd"], [13.0], [0.02]).on_grid(0.004, "split")):
        _exported(tmp_path, controllers, shaper)
        exe = _compile_driver(tmp_path, tmp_path / "drv", *flags)
        r0 = 0.37
        r = np.full(2000, r0)
        for i, c in enumerate(controllers.values()):
            u = _run(exe, r, repr(r0), i, y=r)
            assert u.size == r.size
            np.testing.assert_allclose(u, 0.0, rtol=0, atol=tol * c.kp * r0)
            u0 = _run(exe, r, "-", i, y=r)[0]
            if c.controller == "pid2dof":
                assert abs(u0) > 0.5 * c.kp * (1 - c.b) * r0


def test_the_rest_state_is_stationary_with_no_control(tmp_path):
    """rest_state against its definition: x = A x + B [1 1]ᵀ, and u = C x + D [1 1]ᵀ = 0 for a PID with an integrator;
    without one (Ki = 0, b = 0.3: u's DC path is not free) the stationary state, with u = its DC gain
    Kp (b − 1) (python-control's dcgain of the 2-DOF controller's C_r minus C_y, to 1e-12)."""
    control = pytest.importorskip("control")
    from flexid.controller_c import realisation, rest_state

    for c in (_pid(), _pid(notch={"frequency_hz": 12.0, "zeta_zero": 0.05, "zeta_pole": 0.5}), _pid("pid", b=None)):
        m = realisation(c)
        x = rest_state(m)
        np.testing.assert_allclose(m["A"] @ x + m["B"] @ np.ones(2), x, rtol=0, atol=1e-12)
        assert abs(m["C"] @ x + m["D"] @ np.ones(2)) < 1e-12 * c.kp
    c = _pid(ki=0.0)
    m = realisation(c)
    x = rest_state(m)
    np.testing.assert_allclose(m["A"] @ x + m["B"] @ np.ones(2), x, rtol=0, atol=1e-12)
    ss = control.ss(m["A"], m["B"], m["C"][None, :], m["D"][None, :], c.Ts)
    dc = np.asarray(control.dcgain(ss)).ravel()  # [u/r, u/y] at z = 1
    assert abs(m["C"] @ x + m["D"] @ np.ones(2) - dc.sum()) < 1e-12 * c.kp
    assert abs(dc.sum() - c.kp * (c.b - 1)) < 1e-9 * c.kp


def test_the_default_clamp_is_a_number_a_float_build_can_hold(tmp_path):
    """Without export.torque_limits the clamp is none in effect, and its macros must still convert to FLEXID_REAL
    as C defines it: a double beyond FLT_MAX (the former ±1e300) made a float build's conversion undefined
    (C99 6.3.1.5). Both bounds lie within float's range and far beyond any normalised control."""
    import re

    from flexid.controller_c import c_sources

    m = {"A": [[0.0]], "B": [[0.0, 0.0]], "C": [0.0], "D": [1.0, 0.0]}
    _, source = c_sources({"controllers": {"ga": {"state_space": m, "Ts": 0.004}}, "c_ids": {"ga": 0}, "u_scale": 1.0,
                           "y_scale": 1.0}, "test")
    bounds = [float(v) for v in re.findall(r"#define FLEXID_U_M(?:IN|AX) \(([^)]+)\)", source)]
    assert len(bounds) == 2 and bounds[0] == -bounds[1]
    assert 1e20 < bounds[1] <= float(np.finfo(np.float32).max)

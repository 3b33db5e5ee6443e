"""Figures: the min/max envelope against brute force, and what issue 10 item 15 asks of the plots
(legends beside the data, GA visible under PSO, FD panels on one time axis and unit, a diverging
free run not setting the y range, physical units beside normalised ones)."""

from __future__ import annotations

import io

import numpy as np
import pytest
from matplotlib.figure import Figure

from flexid.plots import evaluate as ev
from flexid.plots import identify as idp
from flexid.plots import tune as tp
from flexid.plots.lines import DEFAULT_BINS, envelope


@pytest.fixture
def figures(monkeypatch):
    """Figures the plot functions save, drawn to memory instead of a file."""
    saved: list[Figure] = []
    original = Figure.savefig

    def capture(self, path, **kw):
        original(self, io.BytesIO(), format="png")  # draws, so extents are known
        saved.append(self)

    monkeypatch.setattr(Figure, "savefig", capture)
    return saved


@pytest.mark.parametrize("n, bins", [(10_000, 100), (137_686, 2000), (4001, 2000), (999, 2000)])
def test_envelope_keeps_every_group_extreme(n, bins):
    rng = np.random.default_rng(n)
    x = np.arange(n) * 2e-5
    y = np.cumsum(rng.standard_normal(n)) + 5 * np.sin(x * 900)
    xe, ye = envelope(x, y, bins)
    assert xe[0] == x[0] and xe[-1] == x[-1] and ye[0] == y[0] and ye[-1] == y[-1]
    assert np.all(np.diff(xe) > 0)  # time order, no duplicates
    if n <= 2 * bins:
        assert xe.size == n
        return
    assert xe.size <= 2 * bins + 2
    # brute force: in every group of `per` samples, the group's min and max are among the points
    per = -(-n // bins)
    for g in range(0, n, per):
        seg = y[g : g + per]
        inside = (xe >= x[g]) & (xe <= x[min(g + per, n) - 1])
        assert ye[inside].min() == seg.min() and ye[inside].max() == seg.max()
    # and every returned point is a sample of the input
    assert np.all(y[np.searchsorted(x, xe)] == ye)


@pytest.mark.parametrize("n, bins", [(10_000, 100), (250_001, 2000), (4003, 2000)])
def test_envelope_of_an_envelope_is_itself(n, bins):
    """A stage sends a figure the envelope of a long record; the figure's own envelope of it must
    draw the same points (a second grouping would drop extremes of the first)."""
    rng = np.random.default_rng(n)
    x = np.arange(n) * 4e-5
    y = np.cumsum(rng.standard_normal(n))
    xe, ye = envelope(x, y, bins)
    assert xe.size < n
    xe2, ye2 = envelope(xe, ye, bins)
    assert np.array_equal(xe2, xe) and np.array_equal(ye2, ye)


def test_envelope_non_finite_samples_never_win_and_empty_groups_break_the_line():
    y = np.arange(10_000, dtype=float)
    y[100] = np.inf
    y[5000:6000] = np.nan
    x = np.arange(y.size, dtype=float)
    xe, ye = envelope(x, y, bins=100)
    assert np.inf not in ye
    assert np.isnan(ye).any()  # the all-nan groups keep a nan: the drawn line breaks there
    fin = ye[np.isfinite(ye)]
    assert fin.max() == 9999.0


def _outside(inner, outer) -> bool:
    """Boxes do not overlap (inner is entirely left/right/above/below outer)."""
    return inner.x0 >= outer.x1 or inner.x1 <= outer.x0 or inner.y0 >= outer.y1 or inner.y1 <= outer.y0


def test_legends_beside_the_data(figures, tmp_path):
    t = np.linspace(0, 1, 5000)
    idp.absolute_error(tmp_path / "a.png", t, 1e-6 * np.sin(50 * t), 1e-3 * t, "m")
    idp.mse_vs_order(tmp_path / "m.png", [2, 4, 6, 8], [1e-8, 2e-8, 4e-7, 6e-7], [1e-2, 1e-3, np.inf, 1e-1], 1, "mse")
    poles = [np.exp(np.array([0.99 + 0.1j, 0.99 - 0.1j, 0.5])) for _ in range(4)]
    idp.pole_map(tmp_path / "p.png", [2, 4, 6, 8], poles, 1)
    for fig in figures:
        legends = [a.get_legend() for a in fig.axes if a.get_legend() is not None] + list(fig.legends)
        assert legends, "a legend is expected"
        for leg in legends:
            box = leg.get_window_extent()
            for ax in fig.axes:
                assert _outside(box, ax.get_window_extent()), f"legend over the axes in {fig.axes[0].get_title()}"


def test_ga_stays_visible_under_pso(figures, tmp_path):
    t = np.linspace(0, 10, 1000)
    y = 1 - np.exp(-t)
    tp.step_final(tmp_path / "f.png", t, {"ga": y, "pso": y}, 1.0, {"ga": "GA", "pso": "PSO"})
    ev.step_responses(tmp_path / "s.png", {("ga", "model"): (t, y), ("pso", "model"): (t, y)}, 1.0, "x")
    for fig in figures:
        lines = {ln.get_label().split()[0].rstrip(":"): ln for ln in fig.axes[0].get_lines()}
        ga, pso = lines["GA"], lines["PSO"]
        assert ga.get_marker() != pso.get_marker()
        assert ga.get_linewidth() > pso.get_linewidth()  # the wide GA line shows around the narrow PSO one
        assert pso.get_zorder() > ga.get_zorder()
        assert ga.get_markevery() != pso.get_markevery()  # markers interleave, not overlap


def test_the_palette_passed_with_the_data_decides_each_optimisers_look(figures, tmp_path):
    """A figure drawn in a plot process knows the optimisers only from the palette the stage passes: a name in
    its first place gets the first look (wide, underneath) and its label; a name it lacks, a look of its own."""
    from flexid.plots.style import Palette

    look = Palette(("mine", "ga"), {"mine": "Mine", "ga": "GA"})
    t = np.linspace(0, 10, 1000)
    y = 1 - np.exp(-t)
    ev.step_responses(tmp_path / "s.png", {("mine", "model"): (t, y), ("ga", "model"): (t, y),
                                           ("other", "model"): (t, y)}, 1.0, "x", palette=look)
    lines = {ln.get_label(): ln for ln in figures[0].axes[0].get_lines()}
    mine, ga, other = lines["MINE on model"], lines["GA on model"], lines["OTHER on model"]
    assert mine.get_linewidth() > ga.get_linewidth() and mine.get_zorder() < ga.get_zorder()
    assert len({mine.get_color(), ga.get_color(), other.get_color()}) == 3
    assert look.label("mine") == "Mine" and look.label("other") == "other"
    assert Palette.of_registry().names[:3] == ("ga", "pso", "de")  # the built-in registry's order


def test_fd_panels_share_time_axis_and_unit_and_cut_together(figures, tmp_path):
    t = np.linspace(0, 1, 20_000)
    grow = np.exp(40 * t) * 1e-6
    tip = {("ga", "fd"): (t, grow), ("pso", "fd"): (t, 0.5 * (1 - np.exp(-5 * t)))}
    t_fine = np.linspace(0, 1, 80_000)
    defl = {("ga", "fd"): (t_fine, np.exp(40 * t_fine) * 3e-7), ("pso", "fd"): (t_fine, 1e-3 * np.sin(60 * t_fine))}
    ev.fd_responses(tmp_path / "fd.png", tip, defl, 0.5, "FD", diverging={("ga", "fd")})
    top, bottom = figures[0].axes[:2]
    assert top.get_xlim() == bottom.get_xlim()
    assert "(mm)" in top.get_ylabel() and "(mm)" in bottom.get_ylabel()
    ends = []
    for ax in (top, bottom):
        ga = next(ln for ln in ax.get_lines() if ln.get_label().startswith("GA"))
        x, y = ga.get_data()
        ends.append(float(np.asarray(x)[np.isfinite(y)][-1]))
        assert np.nanmax(np.abs(y)) <= 3e3 * 0.5 * 1.01 or ax is bottom
    # both panels end the diverging loop at one instant (within a coarse sample)
    assert abs(ends[0] - ends[1]) <= t[1] - t[0]


def test_diverging_free_run_does_not_set_the_y_range(figures, tmp_path):
    t = np.linspace(0, 1, 5000)
    y = 0.5 + 0.01 * np.sin(40 * t)
    free = y + np.exp(30 * t) - 1  # leaves the measured range by 1e13
    idp.output_fit(tmp_path / "o.png", t, y, y + 1e-5, free, 4, "m")
    lo, hi = figures[0].axes[0].get_ylim()
    assert lo > 0.45 and hi < 0.55
    assert any("diverges" in ln.get_label() for ln in figures[0].axes[0].get_lines())


def test_physical_units_beside_normalised(figures, tmp_path):
    t = np.linspace(0, 10, 500)
    y = 1 - np.exp(-t)
    tp.step_final(tmp_path / "f.png", t, {"ga": y}, 1.0, {"ga": "GA"}, physical=(0.52, "m"))
    ev.step_responses(tmp_path / "s.png", {("ga", "model"): (t, y)}, 1.0, "x", y_scale=0.52, unit="m")
    ev.disturbance(tmp_path / "d.png", t, np.mod(t, 2.0), "d", u_scale=0.34)
    for fig, label, scale in zip(figures, ("output (m)", "tip displacement (m)", "hub torque (N m)"), (0.52, 0.52, 0.34)):
        ax = fig.axes[0]
        sec = [c for c in ax.child_axes]
        assert len(sec) == 1 and sec[0].get_ylabel() == label
        # the secondary axis reads value × scale
        lo, hi = ax.get_ylim()
        slo, shi = sec[0].get_ylim()
        assert slo == pytest.approx(lo * scale, rel=1e-12, abs=1e-12) and shi == pytest.approx(hi * scale, rel=1e-12)


def test_control_signals_y_label_and_ticks_lie_inside_the_figure(figures, tmp_path):
    """control.png: a torque of ±0.1 N m has tick labels such as "−0.100"; they and the y label "hub torque (N m)"
    start right of the figure's left edge (at the default left margin of 0.1 the label started 11.6 px left of it)."""
    t = np.linspace(0, 5, 2000)
    curves = {("ga", "model"): (t, -0.1 * np.sin(t)), ("pso", "model"): (t, 0.1 * np.cos(t))}
    ev.control_signals(tmp_path / "c.png", curves, "control")
    fig = figures[0]
    ax = fig.axes[0]
    ticks = [tl for tl in ax.get_yticklabels() if tl.get_text()]
    assert any(tl.get_text().startswith("−0.1") for tl in ticks)
    for text in [ax.yaxis.label, *ticks]:
        assert text.get_window_extent().x0 >= 0, f"{text.get_text()!r} starts left of the figure"


@pytest.mark.parametrize("unit, label", [("m", "PSD (m²/Hz)"), ("", "PSD (1/Hz)"), ("rad/s", "PSD ((rad/s)²/Hz)"),
                                         ("(1e-250 m)", "PSD ((1e-250 m)²/Hz)")])
def test_output_spectrum_y_label_names_the_unit_squared_per_hertz(figures, tmp_path, unit, label):
    """A unitless output channel (a recording's channel with no unit) reads "PSD (1/Hz)", not "PSD (²/Hz)"; a
    compound unit is squared whole ("rad/s²/Hz" read as an acceleration), a tiny channel's decade unit as it is."""
    f = np.linspace(0.0, 50.0, 200)
    idp.output_spectrum(tmp_path / "s.png", f, 1.0 / (1.0 + f), None, [], 40.0, unit)
    assert figures[0].axes[0].get_ylabel() == label


def test_a_physical_axis_of_values_near_the_float_limit_is_left_out(figures, tmp_path):
    """Values near 1e308 (normalised) × a scale of 13.8 overflow: the physical axis made matplotlib raise ("Axis
    limits cannot be NaN or Inf"), ending flexid run with exit 1. The figure is drawn without it; bounded values
    keep it."""
    t = np.linspace(0, 1, 50)
    ev.disturbance(tmp_path / "d.png", t, np.exp(np.linspace(0, 709, 50)), "d", u_scale=13.8)  # up to 8.2e307
    ev.disturbance(tmp_path / "e.png", t, np.sin(t), "e", u_scale=13.8, physical="drive (V)")
    assert len(figures) == 2
    assert figures[0].axes[0].child_axes == [] and figures[0].axes[0].get_ylim()[1] > 1e306
    assert [c.get_ylabel() for c in figures[1].axes[0].child_axes] == ["drive (V)"]


def test_generations_that_diverge_to_the_float_limit_are_cut_and_drawn(figures, tmp_path):
    """GA's best step of every generation when no candidate was stable: values up to 1.8e308 and inf made
    matplotlib's tick formatter raise (OverflowError), ending flexid run with exit 1. The curves are cut where
    they leave ±10 × |reference|; the figure is drawn with a y range the bounded curves set."""
    t = np.linspace(0, 1, 200)
    huge = np.concatenate([np.exp(np.linspace(0, 709.7, 150)), [np.inf] * 50])  # to 1.7e308, then inf
    tp.step_generations(tmp_path / "g.png", t, [huge, -huge, 1 - np.exp(-5 * t)], 1.0, "gens", physical=(13.8, "m"))
    lo, hi = figures[0].axes[0].get_ylim()
    assert -10.5 < lo < 0 and 1.0 < hi < 10.5, (lo, hi)


def test_a_figure_from_the_stages_envelopes_is_the_figure_from_the_whole_curves(tmp_path):
    """evaluate sends each loop's curves as their envelope (a few MB less to pickle per figure): for loops that do
    not diverge the PNG is byte-identical to the one drawn from every sample (a diverging loop's cut may move by
    up to one envelope group, DEFAULT_BINS per record, where it leaves ±3 × reference)."""
    import flexid.plots.evaluate as pe

    t = np.arange(60_000) * 1e-4
    ripple = 1e-2 * np.sin(2 * np.pi * 2000 * t + 1.0)  # 5 samples a period: each group's extremes lie inside it
    curves = {("ga", "model"): (t, 1 - np.exp(-t) * np.cos(40 * t) + ripple),
              ("pso", "fd"): (t, 1 - np.exp(-2 * t) * np.cos(25 * t) + ripple)}
    sent = {key: envelope(*curve) for key, curve in curves.items()}
    assert all(s[0].size == 2 * DEFAULT_BINS + 2 for s in sent.values())  # the most an envelope keeps
    for name, draw in (("step", lambda p, c: pe.step_responses(p, c, 1.0, "step", (), 0.5)),
                       ("control", lambda p, c: pe.control_signals(p, c, "control", 3.0)),
                       ("fd", lambda p, c: pe.fd_responses(p, c, c, 0.5, "fd"))):
        draw(tmp_path / f"{name}_all.png", curves)
        draw(tmp_path / f"{name}_sent.png", sent)
        assert (tmp_path / f"{name}_all.png").read_bytes() == (tmp_path / f"{name}_sent.png").read_bytes(), name


def test_a_diverging_loop_is_sent_up_to_past_its_cut_and_draws_the_same_figure(tmp_path):
    """A diverging loop's curve is sent up to where it first leaves twice the figure's cut (and its last sample), not
    as its envelope: the figure cuts it and, when every loop diverges, zooms onto it, from every sample there."""
    import flexid.plots.evaluate as pe
    from flexid.stages.evaluate import _sent

    t = np.arange(250_000) * 4e-5
    curves = {("ga", "model"): (t, 1 - np.exp(-t) * np.cos(40 * t) + 1e-2 * np.exp(3 * t) * np.sin(300 * t)),
              ("pso", "fd"): (t, np.exp(0.5 * t) * np.sin(60 * t))}
    sent = {key: _sent(*curve, 3.0) for key, curve in curves.items()}
    assert all(s[0].size < t.size // 2 for s in sent.values())
    for name, draw in (("step", lambda p, c: pe.step_responses(p, c, 1.0, "step", set(curves), 0.5)),
                       ("control", lambda p, c: pe.control_signals(p, c, "control", 3.0, set(curves)))):
        draw(tmp_path / f"{name}_all.png", curves)
        draw(tmp_path / f"{name}_sent.png", sent)
        assert (tmp_path / f"{name}_all.png").read_bytes() == (tmp_path / f"{name}_sent.png").read_bytes(), name


@pytest.mark.parametrize("lo, hi, minor_labels", [(0.05, 0.02, True), (1.0, 1e-4, False)])
def test_the_cost_history_labels_its_log_axis_in_plain_text(figures, tmp_path, lo, hi, minor_labels):
    """No mathtext labels (10⁻² in matplotlib's default: its parser is ~0.05 s of a plot process): "1e−02", and on an
    axis spanning about a decade its minor ticks too ("2e−02"), where matplotlib's default labels them."""
    h = {n: {"best": np.geomspace(lo, hi, 30), "mean": np.geomspace(lo * 3, hi * 1.2, 30)} for n in ("ga", "pso")}
    tp.cost_history(tmp_path / "c.png", h, "mse")
    ax = figures[0].axes[0]
    major = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
    minor = [t.get_text() for t in ax.get_yticklabels(minor=True) if t.get_text()]
    assert major and not any("$" in s for s in major + minor), (major, minor)
    assert ("1e\u221202" in major) and (("2e\u221202" in minor) == minor_labels), (major, minor)

"""The adapt stage's verdicts on the issue's "must show" figures, and its report.md text (from report.json)."""

from __future__ import annotations

from flexid.text import moves_text, number


def _fmt(v, spec: str = ".3g") -> str:
    """A figure of the adapt report: :func:`flexid.text.number` with 3 significant digits by default."""
    return number(v, spec)


def must_show(report: dict, constraints) -> dict:
    """Each figure of the issue's "must show" list, measured, with ``met``."""
    k0 = report["scenario"]["first_manoeuvre_after_change"]
    fx, ad = report["fixed"]["manoeuvres"], report["adaptive"]["manoeuvres"]
    ratios = [a["residual_tip_deflection"] / f["residual_tip_deflection"] if f["residual_tip_deflection"] > 0 else None
              for a, f in zip(ad[k0:], fx[k0:])]
    from_move = next((i + 1 for i in range(len(ratios)) if all(r is not None and r <= 1 / 3 for r in ratios[i:])), None)
    f_true = report["true_first_mode_hz"]["after"]
    end2 = ad[k0 + 1]["end"] if k0 + 1 < len(ad) else None
    tracked = [m for m in report["adaptive"]["tracked_modes"] if m["frequency_hz"] is not None
               and end2 is not None and m["t"] <= end2 and m["t"] >= report["scenario"]["payload_change"]["time"]]
    last = tracked[-1]["frequency_hz"] if tracked else None
    err = None if last is None else (last - f_true) / f_true
    os_lim = constraints.overshoot_percent or 5.0
    st_lim = constraints.settling_time or 3.0
    ms_lim = constraints.sensitivity_peak or 2.0

    def in_spec(moves) -> dict:
        return {"met": bool(moves) and all(m["overshoot_percent"] <= os_lim and m["settling_time"] <= st_lim
                                           and m["ms_true_plant"] <= ms_lim and m["stable_on_true_plant"] for m in moves),
                "worst_overshoot_percent": max((m["overshoot_percent"] for m in moves), default=None),
                "worst_settling_time": max((m["settling_time"] for m in moves), default=None),
                "worst_ms_true_plant": max((m["ms_true_plant"] for m in moves), default=None)}

    rest = report["adaptive"]["rest_check"]
    return {
        "residual_ratio_after_change": ratios,
        "residual_at_most_one_third_from_move": from_move,
        "residual_within_3_moves": {"met": from_move is not None and from_move <= 3},
        "no_update_destabilises": {"met": all(u["stable_on_true_plant"] for u in report["adaptive"]["updates"]),
                                   "largest_ms_true_plant": max((u["ms_true_plant"] for u in report["adaptive"]["updates"]),
                                                                default=None)},
        "tracked_mode_end_of_second_move": {"t": end2, "frequency_hz": last, "true_hz": f_true, "relative_error": err,
                                            "met": err is not None and abs(err) <= 0.02},
        "in_spec_from_third_move": {
            "adaptive": in_spec(ad[k0 + 2:]), "fixed": in_spec(fx[k0 + 2:]),
            "limits": {"overshoot_percent": os_lim, "settling_time": st_lim, "sensitivity_peak": ms_lim}},
        "bounded_at_rest": {"met": bool(rest.get("bounded", False)), "duration": rest.get("duration"),
                            "max_trace_P": rest.get("max_trace_P"),
                            "max_relative_parameter_change": rest.get("max_relative_parameter_change")},
        "residual_ratio_text": ", ".join(_fmt(r, ".2f") for r in ratios[:4])
                               + f" (adaptive/fixed, {_moves_label(len(ratios[:4]))} after it)",
        "tracked_mode_text": f"{_fmt(last, '.3f')} Hz vs true {f_true:.3f} Hz ({_fmt(None if err is None else 100 * err, '+.2f')} %) "
                             f"at the end of the 2nd move after the change",
    }


def _moves_label(n: int) -> str:
    """``moves 1-4``, ``move 1``, ``no move``: the moves a list of ``n`` per-move values covers."""
    return "no move" if n == 0 else ("move 1" if n == 1 else f"moves 1-{n}")


def render_markdown(report: dict) -> str:
    """report.md of the adapt stage."""
    ms = report["must_show"]
    sc = report["scenario"]
    k0 = sc["first_manoeuvre_after_change"]
    lines = [
        "# Adapt: the beam picks up a payload", "",
        f"{sc['manoeuvres']} moves of {sc['manoeuvre_duration']:g} s; the tip payload becomes "
        f"{sc['payload_change']['mass'] * 1000:g} g at {sc['payload_change']['time']:g} s (before move {k0 + 1}); true first mode "
        f"{report['true_first_mode_hz']['before']:.3f} → {report['true_first_mode_hz']['after']:.3f} Hz. "
        f"Same reference, load, sensor noise ({sc['sensor_noise_std'] * 1e6:.1f} µm) and dither for both loops.", "",
        "## Must show", "",
        "| figure | measured | met |", "|---|---|---|",
        f"| residual ≤ 1/3 of fixed within 3 moves of the change | ratios {ms['residual_ratio_text']}; from move "
        f"{_fmt(ms['residual_at_most_one_third_from_move'])} | {ms['residual_within_3_moves']['met']} |",
        f"| no update destabilises (true plant) | largest Ms of an update {_fmt(ms['no_update_destabilises']['largest_ms_true_plant'])} "
        f"| {ms['no_update_destabilises']['met']} |",
        f"| tracked first mode within 2 % by the end of the 2nd move after | {ms['tracked_mode_text']} | "
        f"{ms['tracked_mode_end_of_second_move']['met']} |",
    ]
    spec = ms["in_spec_from_third_move"]
    for who in ("adaptive", "fixed"):
        s = spec[who]
        lines.append(f"| {who}: in spec from the 3rd move after (overshoot ≤ {spec['limits']['overshoot_percent']:g} %, "
                     f"settling ≤ {spec['limits']['settling_time']:g} s, Ms ≤ {spec['limits']['sensitivity_peak']:g}) | worst "
                     f"{_fmt(s['worst_overshoot_percent'], '.2f')} %, {_fmt(s['worst_settling_time'], '.2f')} s, "
                     f"Ms {_fmt(s['worst_ms_true_plant'], '.3f')} | {s['met']} |")
    rest = ms["bounded_at_rest"]
    lines += [f"| estimate and P bounded at rest ({_fmt(rest['duration'])} s) | max tr P {_fmt(rest['max_trace_P'])}, "
              f"max ‖Δθ‖/‖θ0‖ {_fmt(rest['max_relative_parameter_change'])} | {rest['met']} |", "",
              f"Time to adapt (first move after the change with residual ≤ 1.2 × the level before, "
              f"{_fmt(report['residual_before_change'] * 1e3)} mm): {moves_text(report['time_to_adapt_manoeuvres'])}.", "",
              "## Moves", "",
              "| # | start s | payload g | fixed residual mm | adaptive residual mm | fixed overshoot % | adaptive overshoot % "
              "| fixed settling s | adaptive settling s | adaptive Ms (true) | adaptive notch Hz |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for i, (f, a) in enumerate(zip(report["fixed"]["manoeuvres"], report["adaptive"]["manoeuvres"]), start=1):
        lines.append(f"| {i} | {a['start']:g} | {a['payload_mass'] * 1000:g} | {f['residual_tip_deflection'] * 1e3:.3f} | "
                     f"{a['residual_tip_deflection'] * 1e3:.3f} | {_fmt(f['overshoot_percent'], '.2f')} | "
                     f"{_fmt(a['overshoot_percent'], '.2f')} | {_fmt(f['settling_time'], '.2f')} | {_fmt(a['settling_time'], '.2f')} | "
                     f"{_fmt(a['ms_true_plant'], '.3f')} | {_fmt(a['controller']['notch_hz'], '.2f')} |")
    lines += ["", "## Controller updates", "", "| t s | kind | kp | ki | kd | b | notch Hz | shaper Hz | Ms model | Ms true |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for u in report["adaptive"]["updates"]:
        lines.append(f"| {u['t']:.2f} | {u['kind']} | {u['kp']:.3f} | {u['ki']:.3f} | {u['kd']:.3f} | {u['b']:.3f} | "
                     f"{_fmt(u['notch_hz'], '.2f')} | {_fmt(u['shaper_hz'], '.2f')} | {u['ms_running_model']:.3f} | "
                     f"{u['ms_true_plant']:.3f} |")
    w = report["wall_time_s"]
    lines += ["", f"Wall time: fixed {w['fixed']:.2f} s, adaptive {w['adaptive']:.2f} s (ratio {_fmt(w['ratio'], '.2f')}).", "",
              "Figures: plots/tracked_mode.png, plots/residual_per_manoeuvre.png, plots/manoeuvres.png.", ""]
    return "\n".join(lines)

"""The tuned controllers for a real-time target: ``controller.json`` and dependency-free C99 (``flexid export``).

Each optimiser's controller (eq. 24 or the 2-DOF PID, with the notch on the measurement when
tuned with one) is the two-input realisation flexid's loops use
(:func:`flexid.control.pid.controller_state_space`):

    x[k+1] = A x[k] + B [r[k], y[k]]ᵀ,     u[k] = C x[k] + D [r[k], y[k]]ᵀ,     x[0] = 0

in normalised units (r, y in output units / y_scale, u in control units / u_scale, as tuned);
``flexid_controller_step_si`` takes r, y in the output's unit and returns the torque in N m
(u_scale · u); on a recording the input channel in its unit, and the header's comments and
controller.json's ``signals`` and ``saturation.unit`` name the channels (a beam's files are unchanged). ``controller.json`` also gives the difference equations
``den(q⁻¹) u = num_r(q⁻¹) r + num_y(q⁻¹) y`` (ascending powers of q⁻¹, ``den[0] = 1``), the same
transfer functions (scipy.signal.ss2tf of the realisation).

The C code has no dependency beyond ``<math.h>``-free C99: ``FLEXID_REAL`` is ``double`` unless
``FLEXID_CONTROLLER_FLOAT`` is defined (then the header renames every public symbol with ``_f``, so a file compiled
for double does not link against the float build); the output is clamped to ``[FLEXID_U_MIN, FLEXID_U_MAX]``
(normalised). With ``export.torque_limits: [min, max]`` (N m, or the input channel's unit) in the config, the source defines them
as min / u_scale and max / u_scale, so ``flexid_controller_step`` saturates at the actuator's limits
as generated (controller.json ``saturation``); without it they default to ±1e30 (no clamp; within float's range, so a
float build converts it as C defines). Either
way a ``-DFLEXID_U_MIN=...`` / ``-DFLEXID_U_MAX=...`` when compiling takes precedence (``#ifndef``). The state update does not depend on u, so the clamp changes no state (add
anti-windup on the target if the actuator saturates for long).

The step advances the state by ``(A − I) x + B [r y]`` (the table ``A_minus_I`` is taken in double when generated),
added to x with the rounding of each sum carried to the next sample (a compensated, Kahan sum; the state's
``carry``): the PID's poles at z = 1 and 1 − N·Ts, a float ``A`` and ``x = A x + B [r y]`` lost 9e-6 of max|u|
within 10 000 samples at the paper's 20 µs and 4e-5 over its 500 000 (1.6e-7 so; docs/recordings.md). The new
state is ``volatile``, so it is rounded to FLEXID_REAL before the carry is taken from it: an FPU that keeps excess
precision in its registers (x87, the float build with GCC's default ``-std=gnu99`` on i386) otherwise carried 0 and
lost 7.4e-6 of max|u| again. A compiler allowed to reassociate (``-ffast-math``) may still drop the compensation.

With ``tune.shaper`` (docs/shaping.md) controller.json has a ``shaper`` (times s, amplitudes A_i,
delays n_i, FIR) and the C code shapes the commanded reference itself: a ring buffer of the last
n_last + 1 references in the state, ``r_shaped[k] = Σ A_i r[k − n_i]`` fed to the controller;
``flexid_controller_init`` fills the buffer with 0, ``flexid_controller_init_at(s, id, r0)`` with
r0.

``flexid_controller_init_at(s, id, r0)`` (and ``_si``, r0 in the output's unit) starts a loop at rest at
the reference r0 with the measurement there too, for a bumpless start where the arm is: the state is
``r0 · rest_state`` (controller.json), the rest of the controller at r = y = 1, :func:`rest_state`: stationary,
and with u = 0 where an integrator leaves the state free (the beam's free hub needs no torque to stay).
``flexid_controller_init`` (x = 0) is the start of flexid evaluate's loops, from rest at r = y = 0: started at
r0 ≠ 0 a 2-DOF PID (b ≠ 1) or a notch would kick the arm by their r0 terms first.
"""

from __future__ import annotations

import numpy as np

from flexid.documents import ShaperDocument

#: states of the largest controller (PID 2 + notch 2)
MAX_STATES = 4


def realisation(c) -> dict:
    """A, B, C, D of one :class:`flexid.api.Controller` (normalised units)."""
    from flexid.control.pid import Notch, PIDStructure, controller_state_space

    notch = Notch.from_dict(c.notch, c.Ts) if c.notch else None
    structure = PIDStructure.named(c.controller, c.N, c.Ts, notch)
    gains = [c.kp, c.ki, c.kd] + ([1.0 if c.b is None else c.b] if c.controller == "pid2dof" else [])
    M = controller_state_space(structure, np.array(gains, dtype=float))
    return {"A": M.A[0], "B": M.B[0], "C": M.C[0], "D": M.D[0]}


def rest_state(m: dict) -> np.ndarray:
    """The controller's state at rest at r = y = 1 (normalised): stationary, x = A x + B [1 1]ᵀ, and among
    those states (an integrator adds a free direction, the null space of I − A) the one with the least
    |u| = |C x + D [1 1]ᵀ| — u = 0 for a PID, whose integrator makes up its proportional term's Kp (b − 1).

    Linear in the reference: at r = y = r0 the state is r0 times this one (``flexid_controller_init_at``).
    """
    A, B, C, D = (np.asarray(m[k], dtype=float) for k in ("A", "B", "C", "D"))
    w = np.ones(2)
    M = np.eye(len(A)) - A
    x = np.linalg.lstsq(M, B @ w, rcond=None)[0]  # stationary (the minimum-norm such state)
    _, sv, Vt = np.linalg.svd(M)
    free = Vt[sv <= len(A) * np.finfo(float).eps * max(1.0, sv[0])].T  # the integrators' directions
    if free.size:
        x = x + free @ np.linalg.lstsq((C @ free)[None, :], [-(C @ x + D @ w)], rcond=None)[0]
    return x


def difference_equation(m: dict) -> dict:
    """``den``, ``num_r``, ``num_y`` in ascending powers of q⁻¹ (scipy.signal.ss2tf of each input)."""
    from scipy.signal import ss2tf

    out = {}
    for j, key in enumerate(("num_r", "num_y")):
        num, den = ss2tf(m["A"], m["B"][:, j:j + 1], m["C"][None, :], np.array([[m["D"][j]]]))
        out[key] = num[0].tolist()
        out["den"] = den.tolist()
    return out


def controller_document(run) -> dict:
    """controller.json: per optimiser the gains, the realisation and the difference equations."""
    scales = run.model
    doc = {"units": {"r": "output / y_scale", "y": "output / y_scale", "u": "control / u_scale"},
           "u_scale": scales.u_scale, "y_scale": scales.y_scale,
           "equations": "x[k+1] = A x[k] + B [r y]; u[k] = C x[k] + D [r y]; x[0] = 0, or r0 * rest_state "
                        "to start at rest at r = y = r0",
           "controllers": {}, "c_ids": {}}
    for name, c in run.controllers.items():
        doc["c_ids"][name] = len(doc["c_ids"])  # flexid_controller_id FLEXID_CONTROLLER_<NAME> in the C code
        m = realisation(c)
        doc["controllers"][name] = {
            "controller": c.controller, "kp": c.kp, "ki": c.ki, "kd": c.kd, "b": c.b, "N": c.N, "Ts": c.Ts,
            "notch": c.notch, "feasible": c.feasible,
            "state_space": {k: np.asarray(v).tolist() for k, v in m.items()},
            "rest_state": rest_state(m).tolist(),
            "difference_equation": difference_equation(m),
        }
    shaper = shaper_document(run.result_document.shaper)
    if shaper:
        doc["shaper"] = shaper
    signals = recorded_signals(run)
    if signals is not None:  # a recording's channels name u and y (a simulated beam's files are unchanged)
        doc["signals"] = signals
    limits = getattr(getattr(run.config, "export", None), "torque_limits", None)
    if limits is not None:
        doc["saturation"] = saturation_document(limits, scales.u_scale, *((signals["input_unit"], signals["input"])
                                                                          if signals else ()))
    return doc


def recorded_signals(run) -> dict | None:
    """A recording's input and output channels with their units (identify/model.json), or None when simulated."""
    from flexid.store import catalog

    if catalog.source_of(run.config) == "simulate":
        return None
    ps = run.document("identify", "model")[1].plant_signals(recorded=True)
    return {"input": ps.input, "input_unit": ps.input_unit, "output": ps.output, "output_unit": ps.output_unit}


def saturation_document(limits: tuple[float, float], u_scale: float, unit: str = "N m", name: str = "torque") -> dict:
    """controller.json's ``saturation``: the limits of u in the input's unit (the torque, N m, on the beam; a
    recording's input channel ``name`` in its ``unit``) and the normalised clamp of u."""
    lo, hi = float(limits[0]), float(limits[1])
    return {"torque_min": lo, "torque_max": hi, "unit": unit, "u_min": lo / u_scale, "u_max": hi / u_scale,
            "equation": f"u = min(max(u, u_min), u_max) (normalised; {name} = u_scale * u), after the state update"}


def shaper_document(shaper: ShaperDocument | None) -> dict:
    """controller.json's ``shaper`` (tune.shaper on the reference, docs/shaping.md; result.json's typed
    ``shaper``); ``{}`` without one.

    ``times`` (s), ``amplitudes`` A_i, ``samples`` n_i (delays on the controller grid), ``fir``
    (coefficients of z⁰, z⁻¹, …): the controllers' r is ``r_shaped[k] = Σ A_i r[k − n_i]``.
    """
    from flexid.control.shaping import shaper_export_fields

    fields = shaper_export_fields(shaper)
    if not fields:
        return {}
    out = {k: np.asarray(v).tolist() for k, v in fields.items()}
    out.update({"time_step": shaper.time_step, "duration": shaper.duration,
                "modes": [m.model_dump(exclude_unset=True) for m in shaper.modes],
                "equation": "r_shaped[k] = sum_i amplitudes[i] r[k - samples[i]]; the controllers take r_shaped "
                            "as their r (r before the first sample: the initial reference, 0 from init)"})
    return out


def _lit(v: float) -> str:
    return repr(float(v))  # shortest round-trip: the C compiler reads back the same double


def _coef(v: float) -> str:
    """A table coefficient: the double literal converted explicitly to FLEXID_REAL (FLEXID_K), so a float build
    rounds it as before and -Wconversion / -Wfloat-conversion have no implicit conversion to warn about."""
    return f"FLEXID_K({_lit(v)})"


def _matrix(name: str, a: np.ndarray, rows: int, cols: int) -> str:
    full = np.zeros((rows, cols))
    full[:a.shape[0], :a.shape[1]] = a
    body = ", ".join("{" + ", ".join(_coef(v) for v in row) + "}" for row in full)
    return f"    .{name} = {{{body}}},"


HEADER = """/* flexid_controller.h -- the controllers tuned by flexid {version} (flexid export). Generated; do not edit.
 *
 * x[k+1] = A x[k] + B [r[k] y[k]]',  u[k] = C x[k] + D [r[k] y[k]]',  x[0] = 0 (init) or r0 rest (init_at)
 * r, y: normalised output (value / FLEXID_Y_SCALE); u: normalised control ({control} / FLEXID_U_SCALE).
 * Define FLEXID_CONTROLLER_FLOAT before including for float arithmetic; FLEXID_U_MIN / FLEXID_U_MAX
 * clamp u (normalised). C99, no library calls. The step adds (A - I) x + B [r y]' to x with the rounding
 * carried (a compensated sum: float keeps small increments at fast rates); do not compile with -ffast-math.
 */
#ifndef FLEXID_CONTROLLER_H
#define FLEXID_CONTROLLER_H

#ifdef __cplusplus
extern "C" {{  /* C linkage when included from C++ (the source is compiled as C) */
#endif

#ifdef FLEXID_CONTROLLER_FLOAT
typedef float FLEXID_REAL;
/* The float build's symbols end in _f: a file compiled for double (the header included without
 * FLEXID_CONTROLLER_FLOAT) then fails to link against it, where it would pass structs of another layout. */
#define flexid_controllers flexid_controllers_f
#define flexid_controller_init flexid_controller_init_f
#define flexid_controller_init_at flexid_controller_init_at_f
#define flexid_controller_init_at_si flexid_controller_init_at_si_f
#define flexid_controller_step flexid_controller_step_f
#define flexid_controller_step_si flexid_controller_step_si_f
#define flexid_shaper_delay flexid_shaper_delay_f
#define flexid_shaper_amplitude flexid_shaper_amplitude_f
#else
typedef double FLEXID_REAL;
#endif
#define FLEXID_K(x) ((FLEXID_REAL)(x)) /* a coefficient (a double literal) as FLEXID_REAL */

#define FLEXID_MAX_STATES {max_states}
#define FLEXID_SAMPLE_TIME {ts}
#define FLEXID_U_SCALE {u_scale}
#define FLEXID_Y_SCALE {y_scale}
{shaper_defines}
typedef enum {{
{ids}
    FLEXID_CONTROLLER_COUNT
}} flexid_controller_id;

typedef struct {{
    int n;                                   /* states used */
    FLEXID_REAL A[FLEXID_MAX_STATES][FLEXID_MAX_STATES];
    FLEXID_REAL A_minus_I[FLEXID_MAX_STATES][FLEXID_MAX_STATES]; /* A - I, taken in double: what step uses */
    FLEXID_REAL B[FLEXID_MAX_STATES][2];     /* columns: r, y */
    FLEXID_REAL C[FLEXID_MAX_STATES];
    FLEXID_REAL D[2];
    FLEXID_REAL rest[FLEXID_MAX_STATES];    /* x at rest at r = y = 1 (u = 0 with an integrator): init_at */
}} flexid_controller_coefficients;

typedef struct {{
    const flexid_controller_coefficients *k;
    FLEXID_REAL x[FLEXID_MAX_STATES];
    FLEXID_REAL carry[FLEXID_MAX_STATES];    /* what rounding took from x at the last step (compensated sum) */
{shaper_state}}} flexid_controller_state;

/* The coefficients of each controller (FLEXID_CONTROLLER_GA, ...). */
extern const flexid_controller_coefficients flexid_controllers[FLEXID_CONTROLLER_COUNT];

/* Start from rest at r = y = 0 (x = 0) with controller id, as flexid evaluate's simulations start. */
void flexid_controller_init(flexid_controller_state *s, flexid_controller_id id);
/* Start at rest at the reference r0 with y = r0 (normalised): x = r0 rest, the state that stays there (u = 0 for a PID
 * with an integrator: a bumpless start where the arm is; init at r0 != 0 would kick it by a 2-DOF or notch controller's r0 terms){shaper_note}. */
void flexid_controller_init_at(flexid_controller_state *s, flexid_controller_id id, FLEXID_REAL r0);
/* The same with r0 in the output's unit. */
void flexid_controller_init_at_si(flexid_controller_state *s, flexid_controller_id id, FLEXID_REAL r0);
/* One sample: u[k] from r[k], y[k] (normalised), then the state advances. */
FLEXID_REAL flexid_controller_step(flexid_controller_state *s, FLEXID_REAL r, FLEXID_REAL y);
/* The same in physical units: {si_units}. */
FLEXID_REAL flexid_controller_step_si(flexid_controller_state *s, FLEXID_REAL r, FLEXID_REAL y);

#ifdef __cplusplus
}}
#endif
#endif
"""

#: the clamp of u: ±1e30 (none; a float holds it: ±1e300 made the float build's conversion undefined) unless
#: ``export.torque_limits`` is configured (then after LIMITS_NOTE)
LIMITS = """#ifndef FLEXID_U_MIN
#define FLEXID_U_MIN ({u_min})
#endif
#ifndef FLEXID_U_MAX
#define FLEXID_U_MAX ({u_max})
#endif
"""

LIMITS_NOTE = """/* The actuator's limits (export.torque_limits: [{lo}, {hi}]{unit}), normalised by FLEXID_U_SCALE:
 * flexid_controller_step clamps u to them (a -DFLEXID_U_MIN=... / -DFLEXID_U_MAX=... when compiling wins). */
"""

SOURCE = """/* flexid_controller.c -- generated by flexid {version} (flexid export); see flexid_controller.h. */
#include "flexid_controller.h"

{limits}
const flexid_controller_coefficients flexid_controllers[FLEXID_CONTROLLER_COUNT] = {{
{blocks}
}};

void flexid_controller_init(flexid_controller_state *s, flexid_controller_id id)
{{
    int i;
    s->k = &flexid_controllers[id];
    for (i = 0; i < FLEXID_MAX_STATES; ++i) s->x[i] = s->carry[i] = 0;
{shaper_init}}}

void flexid_controller_init_at(flexid_controller_state *s, flexid_controller_id id, FLEXID_REAL r0)
{{
    int i;
    flexid_controller_init(s, id);
    for (i = 0; i < FLEXID_MAX_STATES; ++i) s->x[i] = r0 * s->k->rest[i];
{shaper_init_at}}}

void flexid_controller_init_at_si(flexid_controller_state *s, flexid_controller_id id, FLEXID_REAL r0)
{{
    flexid_controller_init_at(s, id, r0 / (FLEXID_REAL)FLEXID_Y_SCALE);
}}
{shaper_functions}
FLEXID_REAL flexid_controller_step(flexid_controller_state *s, FLEXID_REAL r, FLEXID_REAL y)
{{
    const flexid_controller_coefficients *k = s->k;
    FLEXID_REAL step[FLEXID_MAX_STATES];
    FLEXID_REAL u;
    int i, j;
{shaper_step}    u = k->D[0] * r + k->D[1] * y;
    for (i = 0; i < k->n; ++i) u += k->C[i] * s->x[i];
    for (i = 0; i < k->n; ++i) {{           /* x[k+1] - x[k] = (A - I) x[k] + B [r y]' */
        FLEXID_REAL v = k->B[i][0] * r + k->B[i][1] * y;
        for (j = 0; j < k->n; ++j) v += k->A_minus_I[i][j] * s->x[j];
        step[i] = v;
    }}
    for (i = 0; i < k->n; ++i) {{           /* x += step, compensated (Kahan): the rounding is carried, not lost */
        FLEXID_REAL d = step[i] - s->carry[i];
        volatile FLEXID_REAL t = s->x[i] + d;  /* stored, so rounded to FLEXID_REAL even where the FPU
                                                  keeps more bits (x87 in GNU C mode): else the carry is 0 */
        s->carry[i] = (t - s->x[i]) - d;
        s->x[i] = t;
    }}
    if (u < (FLEXID_REAL)FLEXID_U_MIN) u = (FLEXID_REAL)FLEXID_U_MIN;
    if (u > (FLEXID_REAL)FLEXID_U_MAX) u = (FLEXID_REAL)FLEXID_U_MAX;
    return u;
}}

FLEXID_REAL flexid_controller_step_si(flexid_controller_state *s, FLEXID_REAL r, FLEXID_REAL y)
{{
    return (FLEXID_REAL)FLEXID_U_SCALE * flexid_controller_step(s, r / (FLEXID_REAL)FLEXID_Y_SCALE,
                                                                y / (FLEXID_REAL)FLEXID_Y_SCALE);
}}
"""


def comment_text(text: str) -> str:
    """``text`` (a unit from the config: any printable line) safe inside a C comment: a ``*/`` would end the comment
    and the rest compile as code, a ``/*`` draw -Wcomment's warning."""
    return text.replace("*/", "* /").replace("/*", "/ *")


def _signal_words(signals: dict | None) -> dict:
    """The header's names of u and of the physical units: the beam's torque, or a recording's channels."""
    if signals is None:
        return {"control": "torque", "si_units": "r, y in the output's unit, returns the torque (N m)"}

    def named(name: str, unit: str) -> str:
        return f"{name} ({comment_text(unit)})" if unit else name

    return {"control": signals["input"], "si_units": f"r, y: {named(signals['output'], signals['output_unit'])}; "
                                                    f"returns {named(signals['input'], signals['input_unit'])}"}


def c_sources(doc: dict, version: str) -> tuple[str, str]:
    """``(flexid_controller.h, flexid_controller.c)`` for the controllers of :func:`controller_document`."""
    names = sorted(doc["c_ids"], key=doc["c_ids"].get)
    ids = "\n".join(f"    FLEXID_CONTROLLER_{n.upper()} = {i}," for i, n in enumerate(names))
    blocks = []
    for n in names:
        m = doc["controllers"][n]["state_space"]
        k = len(m["C"])
        rest = doc["controllers"][n].get("rest_state") or rest_state(m)
        blocks.append("\n".join([f"  {{ /* {n} */", f"    .n = {k},", _matrix("A", np.array(m["A"]), MAX_STATES, MAX_STATES),
                                 _matrix("A_minus_I", np.array(m["A"]) - np.eye(k), MAX_STATES, MAX_STATES),
                                 _matrix("B", np.array(m["B"]), MAX_STATES, 2),
                                 f"    .C = {{{', '.join(_coef(v) for v in list(m['C']) + [0.0] * (MAX_STATES - k))}}},",
                                 f"    .D = {{{_coef(m['D'][0])}, {_coef(m['D'][1])}}},",
                                 f"    .rest = {{{', '.join(_coef(v) for v in list(rest) + [0.0] * (MAX_STATES - k))}}},",
                                 "  },"]))
    ts = doc["controllers"][names[0]]["Ts"] if names else 0.0
    parts = _shaper_parts(doc.get("shaper"))
    header = HEADER.format(version=version, max_states=MAX_STATES, ts=_lit(ts), u_scale=_lit(doc["u_scale"]),
                           y_scale=_lit(doc["y_scale"]), ids=ids, **_signal_words(doc.get("signals")), **parts)
    sat = doc.get("saturation")
    unit = comment_text((sat or {}).get("unit", "N m"))
    limits = LIMITS.format(u_min="-1e30", u_max="1e30") if not sat else (
        LIMITS_NOTE.format(lo=_lit(sat["torque_min"]), hi=_lit(sat["torque_max"]), unit=f" {unit}" if unit else "")
        + LIMITS.format(u_min=_lit(sat["u_min"]), u_max=_lit(sat["u_max"])))
    source = SOURCE.format(version=version, blocks="\n".join(blocks), limits=limits, **parts)
    return header, source


SHAPER_DEFINES = """
/* Input shaper on the reference (tune.shaper, docs/shaping.md): flexid_controller_step feeds the
 * controller r_shaped[k] = sum_i A_i r[k - n_i], the last FLEXID_SHAPER_LENGTH references in a ring buffer. */
#define FLEXID_SHAPER_IMPULSES {impulses}
#define FLEXID_SHAPER_LENGTH {length}            /* n_last + 1 samples */
extern const int flexid_shaper_delay[FLEXID_SHAPER_IMPULSES];         /* n_i, samples */
extern const FLEXID_REAL flexid_shaper_amplitude[FLEXID_SHAPER_IMPULSES]; /* A_i, sum 1 */
"""

SHAPER_STATE = """    FLEXID_REAL r_past[FLEXID_SHAPER_LENGTH]; /* ring buffer of past references (normalised) */
    int head;                                /* where r[k] goes */
"""

#: init_at's words on the shaper's buffer
SHAPER_NOTE = ",\n * and the shaper's buffer filled with r0: a reference held at r0 passes it unchanged (init: the buffer 0)"

SHAPER_INIT = """    for (i = 0; i < FLEXID_SHAPER_LENGTH; ++i) s->r_past[i] = 0;
    s->head = 0;
"""

SHAPER_INIT_AT = "    for (i = 0; i < FLEXID_SHAPER_LENGTH; ++i) s->r_past[i] = r0;\n"

SHAPER_FUNCTIONS = """
const int flexid_shaper_delay[FLEXID_SHAPER_IMPULSES] = {{{delays}}};
const FLEXID_REAL flexid_shaper_amplitude[FLEXID_SHAPER_IMPULSES] = {{{amplitudes}}};

/* r[k] into the ring buffer; returns sum_i A_i r[k - n_i]. */
static FLEXID_REAL flexid_shape(flexid_controller_state *s, FLEXID_REAL r)
{{
    FLEXID_REAL acc = 0;
    int i, j;
    s->r_past[s->head] = r;
    for (i = 0; i < FLEXID_SHAPER_IMPULSES; ++i) {{
        j = s->head - flexid_shaper_delay[i];
        if (j < 0) j += FLEXID_SHAPER_LENGTH;
        acc += flexid_shaper_amplitude[i] * s->r_past[j];
    }}
    s->head = s->head + 1 == FLEXID_SHAPER_LENGTH ? 0 : s->head + 1;
    return acc;
}}
"""

SHAPER_STEP = "    r = flexid_shape(s, r);                  /* the shaped reference */\n"


def _shaper_parts(shaper) -> dict:
    """The C fragments of the input shaper (empty strings without one: the code is then unchanged);
    the header's and the source's templates each take theirs (str.format ignores the others)."""
    if not shaper:
        return dict.fromkeys(("shaper_defines", "shaper_state", "shaper_note", "shaper_init", "shaper_init_at",
                              "shaper_functions", "shaper_step"), "")
    delays, amps = shaper["samples"], shaper["amplitudes"]
    return {
        "shaper_defines": SHAPER_DEFINES.format(impulses=len(delays), length=int(delays[-1]) + 1),
        "shaper_state": SHAPER_STATE, "shaper_note": SHAPER_NOTE, "shaper_init": SHAPER_INIT,
        "shaper_init_at": SHAPER_INIT_AT,
        "shaper_functions": SHAPER_FUNCTIONS.format(delays=", ".join(str(int(n)) for n in delays),
                                                    amplitudes=", ".join(_coef(a) for a in amps)),
        "shaper_step": SHAPER_STEP,
    }

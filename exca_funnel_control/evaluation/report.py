# SPDX-License-Identifier: Apache-2.0
r"""Tables and figures of ``exca_eval compare`` (the paper's Table 2 and Figs. 4-11).

Inputs are plain data, so the same functions serve a live comparison and a unit test on a
hand-built trace:

* a *metrics object* (:func:`exca_funnel_control.evaluation.metrics.metrics_record`) per
  controller;
* a *trace dict* per controller, :func:`trace_arrays`: ``t`` (N,) s, ``q``, ``q_ref`` and
  ``err`` (N, 3) rad, ``u`` (N, 3) V, and every recorded signal that has one row per
  control step (``F1_C1`` rad, ``nn2`` rad/s^2, ``nn3`` kN/s, ...).

The tracking error is the true joint angle minus the reference,

.. math:: e_j(t) = q_j(t) - q_{d,j}(t),

drawn in degrees against C1's first funnel :math:`\pm F_1(t)` (the bound the breach count
uses, whichever controller runs).

Figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas, never
through ``pyplot``: no global state, no display, nothing to close. matplotlib is imported
inside the drawing functions only, so the core stays importable without it.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence, TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.evaluation.metrics import table_markdown
from exca_funnel_control.model.params import JOINT_LABELS

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from exca_funnel_control.evaluation.closed_loop import Trace

FloatArray = NDArray[np.float64]
TraceDict = Mapping[str, FloatArray]

#: one colour per controller in every figure (C1, the proposed design, in red as in the paper)
CONTROLLER_COLOURS: dict[str, str] = {'C1': 'tab:red', 'C2': 'tab:blue', 'C3': 'tab:green',
                                      'PID': 'tab:purple'}
_SPARE_COLOURS = ('tab:orange', 'tab:brown', 'tab:olive', 'tab:cyan')
FUNNEL_COLOUR = '0.45'
REFERENCE_COLOUR = 'black'

#: PNG files and what they show; ``compare`` writes the step-scenario ones only for ``step``
FIGURES: dict[str, str] = {
    'fig4_tracking.png': 'joint angles of C1 and the reference',
    'fig5_boom_error.png': "boom tracking error per controller, C1's funnel",
    'fig6_arm_error.png': "arm tracking error per controller, C1's funnel",
    'fig7_metrics.png': 'max / mean / std of the error per controller, boom and arm',
    'fig8_nn.png': "C1's network estimates nn2, nn3 per joint",
}
STEP_FIGURES: dict[str, str] = {
    'fig10_boom_error_step.png': 'C1 boom error under the step disturbance, funnel, onset',
    'fig11_arm_error_step.png': 'C1 arm error under the step disturbance, funnel, onset',
}

_TRACE_FIELDS = ('t', 'q', 'q_ref', 'u')
_DPI = 120


def colour(controller: str, order: Sequence[str] = ()) -> str:
    """Return the colour of ``controller``.

    Fixed for C1/C2/C3/PID, else by position in ``order``.
    """
    if controller in CONTROLLER_COLOURS:
        return CONTROLLER_COLOURS[controller]
    i = list(order).index(controller) if controller in order else 0
    return _SPARE_COLOURS[i % len(_SPARE_COLOURS)]


# --------------------------------------------------------------------------- data

def trace_arrays(trace: "Trace") -> dict[str, FloatArray]:
    """Return the arrays of a closed-loop trace the tables and figures need (picklable).

    Returns ``t`` (N,) s, ``q``, ``q_ref``, ``err = q - q_ref`` (N, 3) rad, ``u`` (N, 3) V
    and every signal of ``trace.signals`` recorded at all N steps (N, 3); a signal the
    controller does not give (PID: ``nn2``) or gives only sometimes is left out.
    """
    out = {name: np.asarray(trace.array(name), dtype=float) for name in _TRACE_FIELDS}
    n = len(out['t'])
    for name, rows in trace.signals.items():
        if len(rows) == n and n > 0:
            arr = np.asarray(rows, dtype=float)
            if arr.ndim == 2 and arr.shape[1] == 3:
                out[name] = arr
    out['err'] = out['q'] - out['q_ref'] if n else np.zeros((0, 3))
    return out


def nonfinite_fields(record: Mapping[str, Any], prefix: str = '') -> list[str]:
    """Dotted names of the numbers in a metrics object that are NaN or infinite."""
    bad = []
    for key, value in record.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            bad += nonfinite_fields(value, name + '.')
        elif isinstance(value, float) and not math.isfinite(value):
            bad.append(name)
    return bad


def json_safe(value: Any) -> Any:
    """``value`` with every NaN / infinite float replaced by None (JSON null).

    ``json.dump`` would otherwise write ``NaN`` / ``Infinity``, which is not JSON.
    """
    if isinstance(value, Mapping):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# --------------------------------------------------------------------------- tables

def summary_line(record: Mapping[str, Any]) -> str:
    """One line: controller, scenario, max |e| and RMS per joint (deg), breaches, speed."""
    j = record['joints']
    maxes = ' '.join(f"{k} {j[k]['max_abs_deg']:.3f}" for k in JOINT_LABELS if k in j)
    rms = ' '.join(f"{k} {j[k]['rms_deg']:.3f}" for k in JOINT_LABELS if k in j)
    return (f"{record['controller']} on {record['scenario']} (seed {record['seed']}, "
            f"{record['duration_s']:g} s): max |e| [deg] {maxes}; RMS [deg] {rms}; "
            f"breaches {record['funnel_breaches']}; max |u| {record['max_abs_voltage_V']:.2f} V; "
            f"realtime factor {record['realtime_factor']:.2f} (wall {record['wall_s']:.2f} s)")


def run_summary_markdown(records: Sequence[Mapping[str, Any]]) -> str:
    """Per controller: breaches, valve travel (V/s), max |u| (V), wall time (s), speed."""
    lines = ['| controller | breaches (steps) | valve travel (V/s) | max abs voltage (V) | '
             'wall time (s) | realtime factor |',
             '|---|---|---|---|---|---|']
    for r in records:
        lines.append(f"| {r['controller']} | {r['funnel_breaches']} | "
                     f"{r['valve_travel_V_per_s']:.3f} | {r['max_abs_voltage_V']:.3f} | "
                     f"{r['wall_s']:.2f} | {r['realtime_factor']:.2f} |")
    return '\n'.join(lines) + '\n'


def commissioning_note(records: Sequence[Mapping[str, Any]]) -> str:
    """Return a sentence on the deadband the controllers compensate (``--commissioned`` or not)."""
    measured = sorted({float(r['commissioned_deadband_V']) for r in records
                       if r.get('commissioned_deadband_V') is not None})
    if not measured:
        return ('Not commissioned: the controllers compensate the configured valve deadband '
                '(config/excavator.yaml).')
    values = ', '.join(f'{v:.3f}' for v in measured)
    return (f'Commissioned: the controllers compensate the deadband the ramp test measured '
            f'on the plant ({values} V), with the gains of control.factory.COMMISSIONED_GAINS.')


def comparison_markdown(records: Sequence[Mapping[str, Any]], noise: bool | None = None) -> str:
    """``table.md`` of ``exca_eval compare``: Table 2 (boom, arm), all joints, run summary.

    ``records`` are metrics objects of one scenario, seed and duration (taken from the
    first); ``noise`` only goes into the heading (None: not stated).
    """
    if not records:
        raise ValueError('comparison_markdown: no metrics objects')
    r0 = records[0]
    noise_txt = '' if noise is None else (', sensor noise on' if noise else ', no sensor noise')
    recs = [dict(r) for r in records]
    return '\n'.join([
        f"# Tracking errors: scenario {r0['scenario']}, seed {r0['seed']}, "
        f"{r0['duration_s']:g} s{noise_txt}",
        '',
        "Error = true joint angle minus reference, in degrees, over the whole run. "
        "Breaches: control steps in which any joint's |e| >= F1 of C1's funnel. "
        + commissioning_note(recs),
        '',
        "## Boom and arm (the paper's Table 2 layout)",
        '',
        table_markdown(recs, ('boom', 'arm')),
        '## All joints',
        '',
        table_markdown(recs, JOINT_LABELS),
        '## Runs',
        '',
        run_summary_markdown(recs),
    ])


def worst_if_diverged(value: Any) -> float:
    """Return a metric as float for ranking; None, NaN or inf (a run that diverged) as +inf."""
    v = _number(value)
    return math.inf if math.isnan(v) else v


def seed_summary_markdown(records: Sequence[Mapping[str, Any]], noise: bool | None = None,
                          reference: str = 'C1') -> str:
    """``table.md`` of ``exca_eval seeds``: each controller's errors over the noise seeds.

    ``records`` are metrics objects of one scenario and duration, several seeds per
    controller. Per joint and controller: the max abs error's best, median and worst seed,
    the mean abs error's median and worst, and the breaches (all seeds). Then, if
    ``reference`` ran, per other controller and boom/arm: in how many of the seeds both ran
    the reference's max (and mean) abs error is the lower. A run whose error is not finite
    counts as the worst (inf).
    """
    if not records:
        raise ValueError('seed_summary_markdown: no metrics objects')
    r0 = records[0]
    names = list(dict.fromkeys(r['controller'] for r in records))
    seeds = sorted({int(r['seed']) for r in records})
    by = {(r['controller'], int(r['seed'])): r for r in records}
    noise_txt = '' if noise is None else (', sensor noise on' if noise else ', no sensor noise')
    lines = [f"# Tracking errors over {len(seeds)} noise seeds: scenario {r0['scenario']}, "
             f"{r0['duration_s']:g} s{noise_txt}", '',
             f"Seeds: {', '.join(map(str, seeds))}. Error = true joint angle minus reference, "
             "in degrees, over the whole run; each cell is over the seeds of one controller. "
             "Breaches: control steps in which any joint's |e| >= F1 of C1's funnel, summed "
             "over the seeds. " + commissioning_note(records), '',
             '## Per controller', '',
             '| joint | controller | runs | max abs error: best seed | median | worst seed '
             '(seed) | mean abs error: median | worst | breaches (runs with any) |',
             '|---|---|---|---|---|---|---|---|---|']
    for joint in JOINT_LABELS:
        for name in names:
            runs = [r for r in records if r['controller'] == name]
            mx = np.array([worst_if_diverged(r['joints'][joint]['max_abs_deg']) for r in runs])
            mn = np.array([worst_if_diverged(r['joints'][joint]['mean_abs_deg']) for r in runs])
            worst = runs[int(np.argmax(mx))]['seed']
            breaches = [int(r['funnel_breaches']) for r in runs]
            lines.append(f'| {joint} | {name} | {len(runs)} | {mx.min():.4f} | '
                         f'{np.median(mx):.4f} | {mx.max():.4f} ({worst}) | '
                         f'{np.median(mn):.4f} | {mn.max():.4f} | '
                         f'{sum(breaches)} ({sum(b > 0 for b in breaches)}) |')
    lines.append('')
    others = [n for n in names if n != reference]
    if reference in names and others:
        lines += [f'## {reference} against the others, seed by seed', '',
                  f"Seeds in which {reference}'s error is below the other controller's "
                  "(of the seeds both ran).", '',
                  '| against | boom max | boom mean | arm max | arm mean |',
                  '|---|---|---|---|---|']
        for other in others:
            both = [sd for sd in seeds if (reference, sd) in by and (other, sd) in by]
            cells = []
            for joint in ('boom', 'arm'):
                for key in ('max_abs_deg', 'mean_abs_deg'):
                    below = sum(worst_if_diverged(by[(reference, sd)]['joints'][joint][key])
                                < worst_if_diverged(by[(other, sd)]['joints'][joint][key])
                                for sd in both)
                    cells.append(f'{below} of {len(both)}')
            lines.append(f'| {other} | ' + ' | '.join(cells) + ' |')
        lines.append('')
    return '\n'.join(lines)


# --------------------------------------------------------------------------- figures

def _figure(nrows: int, ncols: int = 1, height_per_row: float = 2.3, width: float = 10.0,
            sharex: bool = True) -> tuple['Figure', NDArray[Any]]:
    from matplotlib.figure import Figure  # lazy: the core does not need matplotlib

    fig = Figure(figsize=(width, 1.0 + height_per_row * nrows), dpi=_DPI, layout='constrained')
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    return fig, axes


def _save(fig: "Figure", path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI)
    return path


def _finite_max(*arrays: FloatArray) -> float:
    vals = [float(np.max(np.abs(a[np.isfinite(a)]))) for a in arrays
            if a.size and np.any(np.isfinite(a))]
    return max(vals) if vals else 0.0


def _funnel_band(ax: "Axes", t: FloatArray, F1_deg: FloatArray | None, label: str) -> None:
    """Draw the funnel as a shaded band between -F1 and +F1 with dashed edges."""
    if F1_deg is None:
        return
    ax.fill_between(t, -F1_deg, F1_deg, color=FUNNEL_COLOUR, alpha=0.15, linewidth=0,
                    label=label)
    ax.plot(t, F1_deg, color=FUNNEL_COLOUR, linestyle='--', linewidth=1.0)
    ax.plot(t, -F1_deg, color=FUNNEL_COLOUR, linestyle='--', linewidth=1.0)


def _error_ylim(ax: "Axes", e_deg: FloatArray, F1_deg: FloatArray | None) -> None:
    """Show the whole error and the funnel's final width.

    The funnel's wide start may be cut off (it is many times the error of a good controller).
    """
    top = _finite_max(e_deg)
    if F1_deg is not None and F1_deg.size and np.isfinite(F1_deg[-1]):
        top = max(top, float(F1_deg[-1]))
    top = top * 1.15 if top > 0.0 else 1.0
    ax.set_ylim(-top, top)


def _legend_right(ax: "Axes") -> None:
    """Legend outside the axes on the right, so it never hides a curve."""
    ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)


def _funnel_source(traces: Mapping[str, TraceDict]) -> TraceDict | None:
    """Return the trace whose ``F1_C1`` is drawn: C1's if present, else any that has it."""
    order = (['C1'] if 'C1' in traces else []) + [c for c in traces if c != 'C1']
    for c in order:
        if 'F1_C1' in traces[c]:
            return traces[c]
    return None


def _pick(traces: Mapping[str, TraceDict], want: str, needs: Sequence[str] = ()) -> str | None:
    """``want`` if it ran and has the ``needs`` signals, else the first controller that does."""
    order = ([want] if want in traces else []) + [c for c in traces if c != want]
    for c in order:
        if all(k in traces[c] for k in needs):
            return c
    return None


def fig_tracking(path: Path, traces: Mapping[str, TraceDict], scenario: str,
                 controller: str = 'C1') -> Path | None:
    """Fig. 4: joint angles (deg) of ``controller`` (or the first one run) and the reference."""
    name = _pick(traces, controller, ('t', 'q', 'q_ref'))
    if name is None:
        return None
    tr = traces[name]
    fig, axes = _figure(3)
    for j, label in enumerate(JOINT_LABELS):
        ax = axes[j, 0]
        ax.plot(tr['t'], np.degrees(tr['q_ref'][:, j]), color=REFERENCE_COLOUR, linestyle='--',
                linewidth=1.2, label='reference')
        ax.plot(tr['t'], np.degrees(tr['q'][:, j]), color=colour(name, list(traces)),
                linewidth=1.2, label=f'{name} (true angle)')
        ax.set_ylabel(f'{label} angle [deg]')
        ax.grid(True, alpha=0.3)
        _legend_right(ax)
    axes[-1, 0].set_xlabel('time [s]')
    fig.suptitle(f'Joint tracking of {name}, scenario {scenario}')
    return _save(fig, path)


def fig_joint_error(path: Path, traces: Mapping[str, TraceDict], joint: int, scenario: str,
                    onset_s: float | None = None, controllers: Sequence[str] | None = None,
                    title: str | None = None) -> Path | None:
    """Figs. 5, 6, 10, 11: error of ``joint`` (deg) per controller.

    One panel each, inside C1's funnel band; ``onset_s`` marks a disturbance onset (s).
    """
    names = [c for c in (controllers if controllers is not None else traces)
             if c in traces and 'err' in traces[c]]
    if not names:
        return None
    src = _funnel_source(traces)
    label = JOINT_LABELS[joint]
    fig, axes = _figure(len(names), height_per_row=2.0 if len(names) > 2 else 2.6)
    order = list(traces)
    for ax, name in zip(axes[:, 0], names):
        tr = traces[name]
        e_deg = np.degrees(tr['err'][:, joint])
        F1_deg = None
        if src is not None:
            F1_deg = np.degrees(src['F1_C1'][:, joint])
            _funnel_band(ax, src['t'], F1_deg, 'C1 funnel ±F1')
        ax.plot(tr['t'], e_deg, color=colour(name, order), linewidth=1.1,
                label=f'{name}\nmax |e| = {_finite_max(e_deg):.3g} deg')
        ax.axhline(0.0, color='black', linewidth=0.6)
        if onset_s is not None:
            if tr['t'].size and onset_s <= tr['t'][-1]:
                ax.axvline(onset_s, color='black', linestyle=':', linewidth=1.5,
                           label=f'disturbance onset\nt = {onset_s:g} s')
            else:   # a short run: say so rather than stretch the time axis
                ax.plot([], [], ' ', label=f'disturbance onset\nt = {onset_s:g} s is\n'
                        'after the run')
        _error_ylim(ax, e_deg, F1_deg)
        ax.set_ylabel(f'{label} error [deg]')
        ax.grid(True, alpha=0.3)
        _legend_right(ax)
    axes[-1, 0].set_xlabel('time [s]')
    fig.suptitle(title or f'{label.capitalize()} tracking error (true - reference), '
                 f'scenario {scenario}')
    return _save(fig, path)


def _number(value: Any) -> float:
    """Return a metric as float; None (a non-finite value read back from JSON) as NaN."""
    return math.nan if value is None else float(value)


def fig_metrics(path: Path, records: Sequence[Mapping[str, Any]], scenario: str,
                joints: Sequence[str] = ('boom', 'arm')) -> Path | None:
    """Fig. 7: grouped bars of max |e|, mean |e| and std (deg) per controller, per joint.

    The axis turns logarithmic when the bars span more than two decades, so a small error
    stays visible next to a large one; every bar carries its value.
    """
    if not records:
        return None
    stats = (('max_abs_deg', 'max |e|'), ('mean_abs_deg', 'mean |e|'), ('std_deg', 'std of e'))
    names = [r['controller'] for r in records]
    fig, axes = _figure(1, len(joints), height_per_row=3.6, width=5.0 * len(joints),
                        sharex=False)
    width = 0.8 / len(records)
    x = np.arange(len(stats))
    table = {joint: np.array([[_number(r['joints'][joint][k]) for k, _ in stats]
                              for r in records]) for joint in joints}
    every = np.concatenate([v.ravel() for v in table.values()])
    every = every[np.isfinite(every) & (every > 0.0)]
    # one scale for all panels, so bars of the boom and the arm compare by eye
    log = every.size > 0 and every.max() / every.min() > 100.0
    for ax, joint in zip(axes[0, :], joints):
        vals = table[joint]
        pos = vals[np.isfinite(vals) & (vals > 0.0)]
        for i, (name, row) in enumerate(zip(names, vals)):
            bars = ax.bar(x + (i - (len(records) - 1) / 2) * width, np.nan_to_num(row),
                          width, color=colour(name, names), label=name)
            ax.bar_label(bars, labels=[f'{v:.3g}' for v in row], fontsize=7, padding=1,
                         rotation=90 if len(records) > 2 else 0)
        if log and pos.size:
            ax.set_yscale('log')
            ax.set_ylim(pos.min() / 3.0, pos.max() * 6.0)
        elif pos.size:
            ax.set_ylim(0.0, pos.max() * 1.3)
        ax.set_xticks(x, [s for _, s in stats])
        ax.set_ylabel('error [deg]' + (' (log scale)' if log else ''))
        ax.set_title(joint)
        ax.grid(True, axis='y', alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f'Tracking error statistics, scenario {scenario}')
    return _save(fig, path)


def fig_seeds(path: Path, records: Sequence[Mapping[str, Any]], scenario: str,
              joints: Sequence[str] = ('boom', 'arm')) -> Path | None:
    """Max |e| (filled) and mean |e| (open) of every seed, per controller, boom and arm.

    A bar marks each controller's median over the seeds. The axis turns logarithmic when
    the values span more than two decades; a run that diverged is left out of its panel.
    """
    if not records:
        return None
    names = list(dict.fromkeys(r['controller'] for r in records))
    fig, axes = _figure(1, len(joints), height_per_row=3.6, width=5.0 * len(joints),
                        sharex=False)
    values = {(j, k): {n: np.array([_number(r['joints'][j][k]) for r in records
                                    if r['controller'] == n]) for n in names}
              for j in joints for k in ('max_abs_deg', 'mean_abs_deg')}
    every = np.concatenate([v for d in values.values() for v in d.values()])
    every = every[np.isfinite(every) & (every > 0.0)]
    log = every.size > 0 and every.max() / every.min() > 100.0
    for ax, joint in zip(axes[0, :], joints):
        for i, name in enumerate(names):
            for key, offset, face in (('max_abs_deg', -0.12, None),
                                      ('mean_abs_deg', 0.12, 'none')):
                v = values[(joint, key)][name]
                v = v[np.isfinite(v)]
                if not v.size:
                    continue
                # spread the seeds sideways a little, in a fixed order (no randomness)
                x = i + offset + np.linspace(-0.05, 0.05, v.size)
                ax.scatter(x, v, s=14, color=colour(name, names),
                           facecolors=face if face else colour(name, names))
                ax.hlines(np.median(v), i + offset - 0.09, i + offset + 0.09, color='black',
                          linewidth=1.2)
        # legend entries in black: the colour says the controller, the fill the statistic
        ax.scatter([], [], s=14, color='black', label='max |e| of a seed')
        ax.scatter([], [], s=14, color='black', facecolors='none', label='mean |e| of a seed')
        if log:
            ax.set_yscale('log')
        elif every.size:
            ax.set_ylim(0.0, every.max() * 1.15)
        ax.set_xticks(np.arange(len(names)), names)
        ax.set_ylabel('error [deg]' + (' (log scale)' if log else ''))
        ax.set_title(joint)
        ax.grid(True, axis='y', alpha=0.3)
        ax.legend(fontsize=8)
    n_seeds = len({int(r['seed']) for r in records})
    commissioned = any(r.get('commissioned_deadband_V') is not None for r in records)
    fig.suptitle(f'Tracking error over {n_seeds} noise seeds (bar: median), scenario {scenario}'
                 + (', commissioned (deadband measured)' if commissioned else ''))
    return _save(fig, path)


def fig_nn(path: Path, traces: Mapping[str, TraceDict], scenario: str,
           controller: str = 'C1') -> Path | None:
    """Fig. 8: network estimates nn2 (rad/s^2) and nn3 (kN/s) per joint over time."""
    name = _pick(traces, controller, ('nn2',)) or _pick(traces, controller, ('nn3',))
    if name is None:
        return None
    tr = traces[name]
    cols = [(k, unit) for k, unit in (('nn2', 'rad/s²'), ('nn3', 'kN/s')) if k in tr]
    fig, axes = _figure(3, len(cols), height_per_row=2.2, width=5.0 * len(cols))
    for c, (key, unit) in enumerate(cols):
        for j, label in enumerate(JOINT_LABELS):
            ax = axes[j, c]
            # one curve per panel: the title names the controller, the label the signal
            ax.plot(tr['t'], tr[key][:, j], color=colour(name, list(traces)), linewidth=1.1)
            ax.set_ylabel(f'{label} {key} [{unit}]')
            ax.grid(True, alpha=0.3)
        axes[0, c].set_title({'nn2': 'N̂2 (step 2, acceleration)',
                              'nn3': 'N̂3 (step 3, force rate)'}[key])
        axes[-1, c].set_xlabel('time [s]')
    fig.suptitle(f'Neural-network estimates of {name}, scenario {scenario}')
    return _save(fig, path)


def write_figures(out_dir: Path | str, traces: Mapping[str, TraceDict],
                  records: Sequence[Mapping[str, Any]], scenario: str,
                  step_onset_s: float | None = None) -> list[Path]:
    """Every figure of ``compare`` into ``out_dir``; returns the files written.

    A figure whose data is missing is skipped (no controller ran, or none records the
    signal); C1-only figures fall back to the first controller run (its name is in the
    title). ``step_onset_s`` (s) adds the step-disturbance figures 10 and 11.
    """
    out = Path(out_dir)
    written = [
        fig_tracking(out / 'fig4_tracking.png', traces, scenario),
        fig_joint_error(out / 'fig5_boom_error.png', traces, 0, scenario),
        fig_joint_error(out / 'fig6_arm_error.png', traces, 1, scenario),
        fig_metrics(out / 'fig7_metrics.png', records, scenario),
        fig_nn(out / 'fig8_nn.png', traces, scenario),
    ]
    if step_onset_s is not None:
        name = _pick(traces, 'C1', ('err',))
        if name is not None:
            for fname, joint in (('fig10_boom_error_step.png', 0),
                                 ('fig11_arm_error_step.png', 1)):
                written.append(fig_joint_error(
                    out / fname, traces, joint, scenario, onset_s=step_onset_s,
                    controllers=[name],
                    title=f'{JOINT_LABELS[joint].capitalize()} error of {name} under the step '
                          f'disturbance, scenario {scenario}'))
    return [p for p in written if p is not None]

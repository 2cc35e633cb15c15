"""Campaign figures as PNG files: timing histograms, incidence bars, parameter sweeps.

The adapter to matplotlib.  It draws on :class:`matplotlib.figure.Figure` with the Agg
canvas directly and never imports :mod:`matplotlib.pyplot`, so it selects no GUI
backend, opens no window and touches no global figure registry (safe in threads and
headless processes alike).  Every figure is drawn under matplotlib's default style
(a user's matplotlibrc does not leak in), at a fixed size and 100 dpi, and saved
without the ``Software`` PNG metadata, so the same inputs give the same bytes.

Sizes in pixels: :func:`incidence_bars` and :func:`sweep_plot` are
``BAR_SIZE`` / ``SWEEP_SIZE`` x 100; :func:`timing_histograms` draws one panel of
``HIST_PANEL`` x 100 per (transition row, substrate column).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib import style
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator
from matplotlib.transforms import offset_copy

from swarmrt.lab.stats import ANY, IncidenceRow, TrialResult, substrate_rank

__all__ = [
    "BAR_SIZE",
    "DPI",
    "HIST_PANEL",
    "SWEEP_SIZE",
    "histogram_grid",
    "incidence_bars",
    "sweep_plot",
    "timing_histograms",
]

DPI = 100
BAR_SIZE = (8.0, 4.5)
SWEEP_SIZE = (8.0, 4.5)
HIST_PANEL = (4.8, 2.8)
_MAX_BINS = 50
_RC: dict[Any, Any] = {
    "svg.hashsalt": "swarmrt",
    "figure.dpi": DPI,
    "savefig.dpi": DPI,
    "font.family": "DejaVu Sans",
    "axes.grid": True,
    "grid.alpha": 0.3,
}
_OTHER_COLOURS = ("tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
_SUBSTRATE_STYLE = {"simulation": ("-", "o"), "physical": ("--", "s")}
_OTHER_STYLES = ((":", "^"), ("-.", "D"), ("-", "v"), ("--", "P"))

Paper = Mapping[str, Mapping[str, tuple[float, float]]]


# --------------------------------------------------------------------------- helpers


def _substrates(names: Iterable[str]) -> list[str]:
    """Known substrates first, in the paper's order, then the rest sorted."""
    return sorted(set(names), key=substrate_rank)


def _colours(designs: Iterable[str]) -> dict[str, str]:
    """Flawed designs red, corrected ones green, others from a fixed cycle."""
    out: dict[str, str] = {}
    others = iter(_OTHER_COLOURS * 8)
    for d in sorted(set(designs)):
        low = d.lower()
        out[d] = "tab:red" if "flawed" in low else "tab:green" if "corrected" in low else next(others)
    return out


def _line_styles(substrates: Iterable[str]) -> dict[str, tuple[str, str]]:
    out: dict[str, tuple[str, str]] = {}
    others = iter(_OTHER_STYLES * 8)
    for s in _substrates(substrates):
        out[s] = _SUBSTRATE_STYLE.get(s) or next(others)
    return out


def _params_text(params: Mapping[str, float]) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in sorted(params.items()))


def _new_figure(size: tuple[float, float]) -> Figure:
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, out_png: str | Path) -> Path:
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png", dpi=DPI, metadata={"Software": None})
    return out


def _empty(ax: Axes, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="grey")
    ax.set_xticks([])
    ax.set_yticks([])


# --------------------------------------------------------------------------- timing histograms


def histogram_grid(results: Iterable[TrialResult]) -> tuple[list[str], list[str]]:
    """The (transitions, substrates) that :func:`timing_histograms` lays out as rows x columns.

    Only transitions with at least one raw sample count.
    """
    transitions: set[str] = set()
    substrates: set[str] = set()
    for r in results:
        for key, xs in r.samples.items():
            if xs:
                transitions.add(key)
                substrates.add(r.substrate)
    return sorted(transitions), _substrates(substrates)


def timing_histograms(results: Iterable[TrialResult], out_png: str | Path, paper: Paper | None = None) -> Path:
    """Histograms of the raw transition times, one panel per (transition, substrate).

    Designs overlay in one panel (shared bins); with ``paper`` the paper's mean is a
    dashed line and its ``mean ± delta`` a shaded band.  Without any samples the figure
    is a single panel saying so.
    """
    results = list(results)
    transitions, substrates = histogram_grid(results)
    colours = _colours(r.design for r in results)
    rows, cols = max(len(transitions), 1), max(len(substrates), 1)
    with style.context("default"), matplotlib.rc_context(_RC):
        fig = _new_figure((HIST_PANEL[0] * cols, HIST_PANEL[1] * rows))
        axes = fig.subplots(rows, cols, squeeze=False)
        if not transitions:
            _empty(axes[0][0], "no timing samples")
            return _save(fig, out_png)
        for i, transition in enumerate(transitions):
            for j, substrate in enumerate(substrates):
                ax = axes[i][j]
                ax.set_title(f"{substrate}: {transition}", fontsize=9)
                by_design: dict[str, list[float]] = {}
                for r in results:
                    if r.substrate == substrate and r.samples.get(transition):
                        by_design.setdefault(r.design, []).extend(r.samples[transition])
                if not by_design:
                    _empty(ax, "no samples")
                    continue
                pooled = np.asarray([x for d in sorted(by_design) for x in by_design[d]], dtype=float)
                auto = len(np.histogram_bin_edges(pooled, bins="auto")) - 1
                edges = np.histogram_bin_edges(pooled, bins=max(1, min(auto, _MAX_BINS)))
                for design in sorted(by_design):
                    xs = np.asarray(by_design[design], dtype=float)
                    ax.hist(
                        xs,
                        bins=edges,
                        histtype="stepfilled",
                        alpha=0.35,
                        color=colours[design],
                        edgecolor=colours[design],
                        label=f"{design}: {xs.mean():.2f} ± {xs.std(ddof=1) if xs.size > 1 else 0.0:.2f} (n={xs.size})",
                    )
                ref = paper.get(substrate, {}).get(transition) if paper is not None else None
                if ref is not None:
                    mean, delta = float(ref[0]), float(ref[1])
                    ax.axvspan(mean - delta, mean + delta, color="black", alpha=0.08, lw=0)
                    ax.axvline(mean, color="black", ls="--", lw=1, label=f"paper: {mean:.2f} ± {delta:.2f}")
                ax.set_xlabel("ms", fontsize=8)
                ax.set_ylabel("count", fontsize=8)
                ax.tick_params(labelsize=7)
                ax.legend(fontsize=6, loc="upper right")
        return _save(fig, out_png)


# --------------------------------------------------------------------------- incidence bars


def _group_label(row: IncidenceRow) -> str:
    parts = [row.substrate]
    if row.engine != ANY:
        parts.append(row.engine)
    if row.params:
        parts.append(_params_text(row.params))
    return "\n".join(parts)


def incidence_bars(rows: Sequence[IncidenceRow], out_png: str | Path) -> Path:
    """Incidence of illegal meta-states per design x substrate, with Wilson error bars.

    One group of bars per substrate (and engine / parameters, when the rows carry them),
    one bar per design, ``illegal/trials`` written above each bar.
    """
    if not rows:
        raise ValueError("incidence_bars needs at least one incidence row")
    substrate_rank = {s: i for i, s in enumerate(_substrates(r.substrate for r in rows))}

    def group_key(r: IncidenceRow) -> tuple[int, str, tuple[tuple[str, float], ...]]:
        return (substrate_rank[r.substrate], r.engine, tuple(sorted(r.params.items())))

    groups = sorted({group_key(r) for r in rows})
    designs = sorted({r.design for r in rows})
    colours = _colours(designs)
    width = 0.8 / len(designs)
    labels: dict[tuple[int, str, tuple[tuple[str, float], ...]], str] = {}
    with style.context("default"), matplotlib.rc_context(_RC):
        fig = _new_figure(BAR_SIZE)
        ax = fig.add_subplot()
        for k, design in enumerate(designs):
            xs, ys, lo, hi, notes = [], [], [], [], []
            for r in sorted((r for r in rows if r.design == design), key=group_key):
                labels[group_key(r)] = _group_label(r)
                xs.append(groups.index(group_key(r)) - 0.4 + width * (k + 0.5))
                ys.append(r.estimate)
                lo.append(max(r.estimate - r.low, 0.0))
                hi.append(max(r.high - r.estimate, 0.0))
                notes.append((r.high, f"{r.illegal_trials}/{r.trials}"))
            ax.bar(xs, ys, width=width * 0.9, color=colours[design], alpha=0.8, label=design)
            # a marker at the estimate keeps a zero-height bar visible in its design's colour
            ax.plot(xs, ys, ls="none", marker="D", markersize=5, color=colours[design], zorder=3, clip_on=False)
            ax.errorbar(xs, ys, yerr=[lo, hi], fmt="none", ecolor="black", elinewidth=1, capsize=4)
            for x, (top, text) in zip(xs, notes, strict=True):
                ax.text(x, min(top, 1.0) + 0.02, text, ha="center", va="bottom", fontsize=8)
        ax.set_xticks(range(len(groups)), [labels[g] for g in groups])
        ax.set_xlim(-0.6, len(groups) - 0.4)
        ax.set_ylim(0.0, 1.12)
        ax.set_ylabel("trials with an illegal meta-state")
        ax.set_title("Incidence of illegal meta-states (95% Wilson intervals)")
        ax.legend(loc="upper left", fontsize=8)
        return _save(fig, out_png)


# --------------------------------------------------------------------------- sweeps


def sweep_plot(rows: Sequence[IncidenceRow], param: str, out_png: str | Path, xlabel: str, log_x: bool = False) -> Path:
    """Incidence vs a swept parameter: one line per design (and substrate, engine, other
    parameters), Wilson error bars, series dodged a few points sideways so bars stay apart.

    Rows without ``param`` are left out; none with it, or a value <= 0 with ``log_x``,
    raises ValueError.
    """
    chosen = [r for r in rows if param in r.params]
    if not chosen:
        raise ValueError(f"no incidence row has the parameter {param!r}")
    values = sorted({float(r.params[param]) for r in chosen})
    if log_x and values[0] <= 0:
        raise ValueError(f"log_x needs {param} > 0, got {values[0]:g}")
    SeriesKey = tuple[str, str, str, tuple[tuple[str, float], ...]]

    def series_key(r: IncidenceRow) -> SeriesKey:
        rest = tuple(sorted((k, v) for k, v in r.params.items() if k != param))
        return (r.design, r.substrate, r.engine, rest)

    series: dict[SeriesKey, list[IncidenceRow]] = {}
    for r in chosen:
        series.setdefault(series_key(r), []).append(r)
    keys = sorted(series)
    colours = _colours(k[0] for k in keys)
    line_styles = _line_styles(k[1] for k in keys)
    with style.context("default"), matplotlib.rc_context(_RC):
        fig = _new_figure(SWEEP_SIZE)
        ax = fig.add_subplot()
        if log_x:
            ax.set_xscale("log")
        ax.axhline(0.0, color="grey", lw=0.8)
        for i, key in enumerate(keys):
            design, substrate, engine, rest = key
            members = sorted(series[key], key=lambda r: float(r.params[param]))
            xs = [float(r.params[param]) for r in members]
            ys = [r.estimate for r in members]
            lo = [max(r.estimate - r.low, 0.0) for r in members]
            hi = [max(r.high - r.estimate, 0.0) for r in members]
            label = ", ".join(
                [design, substrate, *([engine] if engine != ANY else []), *([_params_text(dict(rest))] if rest else [])]
            )
            ls, marker = line_styles[substrate]
            dodge = offset_copy(ax.transData, fig=fig, x=(i - (len(keys) - 1) / 2) * 3.0, y=0.0, units="points")
            ax.errorbar(
                xs,
                ys,
                yerr=[lo, hi],
                color=colours[design],
                ls=ls,
                marker=marker,
                markersize=5,
                capsize=3,
                elinewidth=1,
                label=label,
                transform=dodge,
            )
        if log_x:
            ax.set_xlim(values[0] / 1.5, values[-1] * 1.5)
        else:
            span = values[-1] - values[0] or max(abs(values[0]), 1.0)
            ax.set_xlim(values[0] - 0.06 * span, values[-1] + 0.06 * span)
        if len(values) <= 12:
            ax.set_xticks(values, [f"{v:g}" for v in values])
            ax.xaxis.set_minor_locator(NullLocator())
        ax.set_ylim(-0.04, 1.04)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("trials with an illegal meta-state")
        ax.set_title(f"Incidence of illegal meta-states vs {xlabel} (95% Wilson intervals)")
        ax.legend(fontsize=8, loc="best")
        return _save(fig, out_png)

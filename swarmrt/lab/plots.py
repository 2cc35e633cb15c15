"""Campaign figures for papers: timing histograms, incidence bars, parameter sweeps, as PNG and SVG.

The adapter to matplotlib.  It draws on :class:`matplotlib.figure.Figure` with the Agg
canvas directly and never imports :mod:`matplotlib.pyplot`, so it selects no GUI
backend, opens no window and touches no global figure registry (safe in threads and
headless processes alike).  Every figure is drawn under matplotlib's default style
(a user's matplotlibrc does not leak in), at a fixed size, and saved twice: a PNG of
``DPI`` (300) dots per inch without the ``Software`` metadata, and an SVG beside it
(same name, ``.svg``) without a date, so the same inputs give the same bytes.

The sizes are a journal column's width (``COLUMN_IN``, 3.5 in) with fonts of 7-8 pt, so
that a figure is read at the size it is printed; legends sit below the axes, where they
hide no data, and each legend entry shows the marks the plot draws.  In pixels:
:func:`incidence_bars` and :func:`sweep_plot` are ``BAR_SIZE`` / ``SWEEP_SIZE`` x ``DPI``;
:func:`timing_histograms` draws one panel of ``HIST_PANEL`` x ``DPI`` per (transition,
substrate) that has samples, ``HIST_COLUMNS`` panels a row.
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
    "COLUMN_IN",
    "DPI",
    "HIST_COLUMNS",
    "HIST_PANEL",
    "SWEEP_SIZE",
    "histogram_grid",
    "incidence_bars",
    "sweep_plot",
    "timing_histograms",
]

DPI = 300
COLUMN_IN = 3.5
BAR_SIZE = (COLUMN_IN, 3.0)
SWEEP_SIZE = (COLUMN_IN, 3.2)
HIST_PANEL = (COLUMN_IN / 2, 1.6)
HIST_COLUMNS = 2
_MAX_BINS = 50
_RC: dict[Any, Any] = {
    "svg.hashsalt": "swarmrt",
    "figure.dpi": DPI,
    "savefig.dpi": DPI,
    "font.family": "DejaVu Sans",
    "axes.grid": True,
    "grid.alpha": 0.3,
    "font.size": 7,
    "axes.titlesize": 7.5,
    "axes.labelsize": 7,
    "xtick.labelsize": 6.5,
    "ytick.labelsize": 6.5,
    "legend.fontsize": 6.5,
    "lines.linewidth": 1.0,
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
    """Write ``fig`` as the PNG ``out_png`` and as an SVG beside it; return the PNG's path."""
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png", dpi=DPI, metadata={"Software": None})
    fig.savefig(out.with_suffix(".svg"), format="svg", metadata={"Date": None, "Creator": None})
    return out


def _legend_below(fig: Figure, ax: Axes, handles: Sequence[Any], labels: Sequence[str]) -> None:
    """The legend under the axes, in as many columns as fit a column's width."""
    if handles:
        ncol = 1 if max((len(lb) for lb in labels), default=0) > 28 else 2
        fig.legend(handles, labels, loc="outside lower center", ncol=ncol, frameon=False, handletextpad=0.5)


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
    panels = [
        (transition, substrate)
        for transition in transitions
        for substrate in substrates
        if any(r.substrate == substrate and r.samples.get(transition) for r in results)
    ]
    cols = max(min(len(panels), HIST_COLUMNS), 1)
    rows = max(-(-len(panels) // cols), 1)
    with style.context("default"), matplotlib.rc_context(_RC):
        fig = _new_figure((HIST_PANEL[0] * cols, HIST_PANEL[1] * rows))
        axes = fig.subplots(rows, cols, squeeze=False)
        if not panels:
            _empty(axes[0][0], "no timing samples")
            return _save(fig, out_png)
        for n in range(len(panels), rows * cols):
            axes[n // cols][n % cols].set_axis_off()  # the last row's spare panel, if any
        for n, (transition, substrate) in enumerate(panels):
            ax = axes[n // cols][n % cols]
            ax.set_title(f"{substrate}: {transition}", fontsize=6.5)
            by_design: dict[str, list[float]] = {}
            for r in results:
                if r.substrate == substrate and r.samples.get(transition):
                    by_design.setdefault(r.design, []).extend(r.samples[transition])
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
                    label=f"{design}: {xs.mean():.1f} ± {xs.std(ddof=1) if xs.size > 1 else 0.0:.1f} (n={xs.size})",
                )
            ref = paper.get(substrate, {}).get(transition) if paper is not None else None
            if ref is not None:
                mean, delta = float(ref[0]), float(ref[1])
                ax.axvspan(mean - delta, mean + delta, color="black", alpha=0.08, lw=0)
                ax.axvline(mean, color="black", ls="--", lw=1, label=f"paper: {mean:.1f} ± {delta:.1f}")
            ax.set_xlabel("ms", fontsize=6)
            ax.set_ylabel("count", fontsize=6)
            ax.tick_params(labelsize=5.5)
            ax.legend(fontsize=5, loc="upper right", frameon=False)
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
    handles: list[Any] = []
    names: list[str] = []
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
            bars = ax.bar(xs, ys, width=width * 0.9, color=colours[design], alpha=0.8)
            # a marker at the estimate keeps a zero-height bar visible in its design's colour
            (dots,) = ax.plot(xs, ys, ls="none", marker="D", markersize=3.5, color=colours[design], zorder=3)
            dots.set_clip_on(False)
            ax.errorbar(xs, ys, yerr=[lo, hi], fmt="none", ecolor="black", elinewidth=0.8, capsize=2.5)
            for x, (top, text) in zip(xs, notes, strict=True):
                ax.text(x, min(top, 1.0) + 0.02, text, ha="center", va="bottom", fontsize=5.5)
            handles.append((bars, dots))  # the legend shows the bar and its marker, as the plot does
            names.append(design)
        ax.set_xticks(range(len(groups)), [labels[g] for g in groups])
        ax.set_xlim(-0.6, len(groups) - 0.4)
        ax.set_ylim(0.0, 1.12)
        ax.set_ylabel("trials with an illegal meta-state")
        ax.set_title("Incidence of illegal meta-states\n(95% Wilson intervals)")
        _legend_below(fig, ax, handles, names)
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
    order = _substrates(k[1] for k in keys)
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
            # series that coincide (two designs never illegal: both at 0) stay apart: dodged sideways and
            # up by a fraction of a point each, and told apart by line style and filled or hollow markers
            shift = i - (len(keys) - 1) / 2
            dodge = offset_copy(ax.transData, fig=fig, x=shift * 4.0, y=shift * 1.2, units="points")
            hollow = order.index(substrate) % 2 == 1
            ax.errorbar(
                xs,
                ys,
                yerr=[lo, hi],
                color=colours[design],
                ls=ls,
                marker=marker,
                markersize=3.5,
                markerfacecolor="white" if hollow else colours[design],
                capsize=2,
                elinewidth=0.8,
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
        ax.set_title(f"Incidence of illegal meta-states vs {xlabel}\n(95% Wilson intervals)")
        handles, texts = ax.get_legend_handles_labels()
        _legend_below(fig, ax, handles, texts)
        return _save(fig, out_png)

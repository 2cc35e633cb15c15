"""Campaign figures: each writes a PNG of the documented size, byte-identical when drawn twice."""

from __future__ import annotations

import ast
import sys
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarmrt.lab.plots import (
    BAR_SIZE,
    COLUMN_IN,
    DPI,
    HIST_COLUMNS,
    HIST_PANEL,
    SWEEP_SIZE,
    histogram_grid,
    incidence_bars,
    sweep_plot,
)
from swarmrt.lab.plots import timing_histograms as histograms
from swarmrt.lab.stats import IncidenceRow, TrialResult, incidence, summarize

ROOT = Path(__file__).resolve().parent.parent
PAPER = {"simulation": {"a->b": (31.16, 1.66)}, "physical": {"a->b": (116.1, 56.5)}}


def trial(design: str, substrate: str, seed: int, illegal: int = 0, **params: float) -> TrialResult:
    rng = np.random.default_rng(seed)
    mean, delta = PAPER[substrate]["a->b"]
    samples = {"a->b": [float(x) for x in rng.normal(mean, delta, 8)]}
    if design == "flawed":
        samples["c->d"] = [float(x) for x in rng.normal(10.0, 1.0, 4)]
    return TrialResult(design, substrate, seed, illegal, 0, 5, summarize(samples), samples, dict(params))


def results() -> list[TrialResult]:
    return [
        trial(
            design, substrate, seed, illegal=int(design == "flawed" and seed < (2 if substrate == "simulation" else 4))
        )
        for design in ("flawed", "corrected")
        for substrate in ("simulation", "physical")
        for seed in range(5)
    ]


def sweep_rows(param: str, values: tuple[float, ...], slope: float = 1.0) -> list[IncidenceRow]:
    trials = [
        trial(
            design, "simulation", seed, illegal=int(design == "flawed" and seed < min(5, slope * (k + 1))), **{param: v}
        )
        for design in ("flawed", "corrected")
        for k, v in enumerate(values)
        for seed in range(5)
    ]
    return incidence(trials, by=("design", "substrate", "params"))


def read_png(path: Path) -> np.ndarray:
    assert path.is_file()
    assert path.stat().st_size > 0
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, f"cv2 cannot read {path}"
    return image


def pixels(size: tuple[float, float]) -> tuple[int, int]:
    """(height, width) in pixels of a figure of ``size`` inches."""
    return round(size[1] * DPI), round(size[0] * DPI)


def drawn_twice(tmp_path: Path, draw: Callable[[Path], Path]) -> np.ndarray:
    first, second = draw(tmp_path / "a" / "fig.png"), draw(tmp_path / "b" / "fig.png")
    assert first == tmp_path / "a" / "fig.png"
    assert first.read_bytes() == second.read_bytes()  # deterministic down to the byte
    svg = first.with_suffix(".svg")
    assert svg.read_bytes() == second.with_suffix(".svg").read_bytes()  # the SVG beside it, likewise
    assert svg.read_text(encoding="utf-8").lstrip().startswith("<?xml")
    image = read_png(first)
    assert np.array_equal(image, read_png(second))
    assert (image < 250).any(axis=2).mean() > 0.02  # something is drawn, not a blank canvas
    return image


def test_timing_histograms(tmp_path: Path) -> None:
    rs = results()
    transitions, substrates = histogram_grid(rs)
    assert (transitions, substrates) == (["a->b", "c->d"], ["simulation", "physical"])
    image = drawn_twice(tmp_path, lambda p: histograms(rs, p, paper=PAPER))
    assert image.shape == (*pixels((HIST_PANEL[0] * 2, HIST_PANEL[1] * 2)), 3)
    # the paper overlay changes the picture (one panel, to stay quick)
    one = [r for r in rs if r.design == "corrected" and r.substrate == "simulation"]
    with_paper = read_png(histograms(one, tmp_path / "paper.png", paper=PAPER))
    plain = read_png(histograms(one, tmp_path / "plain.png"))
    assert with_paper.shape == plain.shape == (*pixels(HIST_PANEL), 3)
    assert not np.array_equal(with_paper, plain)


def test_timing_histograms_draw_only_the_panels_with_samples(tmp_path: Path) -> None:
    rs = [r for r in results() if not (r.design == "flawed" and r.substrate == "physical")]
    # c->d has samples on simulation only: three panels, two a row, and no panel saying "no samples"
    image = read_png(histograms(rs, tmp_path / "three.png"))
    assert image.shape == (*pixels((HIST_PANEL[0] * HIST_COLUMNS, HIST_PANEL[1] * 2)), 3)
    assert "no samples" not in (tmp_path / "three.svg").read_text(encoding="utf-8")


def test_figures_are_a_columns_width_at_300_dpi() -> None:
    assert DPI == 300
    assert BAR_SIZE[0] == SWEEP_SIZE[0] == COLUMN_IN == 3.5


def test_timing_histograms_without_samples(tmp_path: Path) -> None:
    rs = [TrialResult("flawed", "physical", 0, 1, 0, 3)]
    image = read_png(histograms(rs, tmp_path / "empty.png"))
    assert image.shape == (*pixels(HIST_PANEL), 3)


def test_incidence_bars(tmp_path: Path) -> None:
    rows = incidence(results())
    image = drawn_twice(tmp_path, lambda p: incidence_bars(rows, p))
    assert image.shape == (*pixels(BAR_SIZE), 3)
    red = (image[:, :, 2] > 180) & (image[:, :, 1] < 110) & (image[:, :, 0] < 110)  # BGR: flawed bars
    assert red.sum() > 500
    with pytest.raises(ValueError, match="at least one incidence row"):
        incidence_bars([], tmp_path / "none.png")


def test_sweep_plot_log_scale(tmp_path: Path) -> None:
    rows = sweep_rows("dt_scale", (0.1, 0.3, 1.0, 3.0, 10.0))
    assert {r.estimate for r in rows if r.design == "corrected"} == {0.0}
    assert len({r.estimate for r in rows if r.design == "flawed"}) > 1
    image = drawn_twice(tmp_path, lambda p: sweep_plot(rows, "dt_scale", p, xlabel="Δt scale", log_x=True))
    assert image.shape == (*pixels(SWEEP_SIZE), 3)
    steeper = read_png(
        sweep_plot(
            sweep_rows("dt_scale", (0.1, 0.3, 1.0, 3.0, 10.0), slope=2.0), "dt_scale", tmp_path / "s.png", "Δt", True
        )
    )
    assert not np.array_equal(read_png(tmp_path / "a" / "fig.png"), steeper)


def test_sweep_plot_latency(tmp_path: Path) -> None:
    rows = sweep_rows("latency_ms", (0.0, 25.0, 50.0, 100.0))
    other = incidence([trial("flawed", "simulation", 0, dt_scale=2.0)], by=("design", "params"))
    image = drawn_twice(
        tmp_path, lambda p: sweep_plot([*rows, *other], "latency_ms", p, xlabel="latency (ms)", log_x=False)
    )
    assert image.shape == (*pixels(SWEEP_SIZE), 3)
    with pytest.raises(ValueError, match="log_x needs latency_ms > 0, got 0"):
        sweep_plot(rows, "latency_ms", tmp_path / "log.png", xlabel="latency (ms)", log_x=True)
    with pytest.raises(ValueError, match="no incidence row has the parameter 'loss'"):
        sweep_plot(rows, "loss", tmp_path / "loss.png", xlabel="loss", log_x=False)


def test_plots_never_import_pyplot(tmp_path: Path) -> None:
    """No GUI backend, no window: the module draws on Figure + the Agg canvas only."""
    tree = ast.parse((ROOT / "swarmrt" / "lab" / "plots.py").read_text(encoding="utf-8"))
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {f"{n.module}.{a.name}" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
    assert not any("pyplot" in name for name in imported)
    loaded_before = "matplotlib.pyplot" in sys.modules  # another test may have imported it; then we cannot tell
    incidence_bars(incidence(results()), tmp_path / "x.png")
    assert loaded_before or "matplotlib.pyplot" not in sys.modules

"""Report plots as PNG bytes (matplotlib Agg, imported on use): histograms, scatters, Pareto fronts."""

from __future__ import annotations

import io
from typing import Sequence

import numpy as np

__all__ = ["SD_PLOT_FLOOR_CM", "grouped_bars_png", "histogram_png", "pareto_front", "pareto_png", "scatter_png", "sd_agreement_png"]

_BLUE, _RED, _GREY = "#3b6ea8", "#c0392b", "#8c959f"
SD_PLOT_FLOOR_CM = 0.01  # SDs are drawn on log axes; smaller values (a held object) are drawn at this floor


def _figure(width_in: float, height_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def histogram_png(values: Sequence[float], xlabel: str, title: str, bins: int = 30) -> bytes:
    """Histogram of per-sample values (any unit, named in ``xlabel``) with the mean marked."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"values: expected shape (N,) with N >= 1, got {v.shape}")
    fig = _figure(4.2, 3.0)
    ax = fig.add_subplot()
    span = (float(v.min()), float(v.max())) if v.max() > v.min() else (float(v.min()) - 0.5, float(v.max()) + 0.5)
    ax.hist(v, bins=min(int(bins), max(5, v.size)), range=span, color=_BLUE, edgecolor="white", linewidth=0.5)
    ax.axvline(float(v.mean()), color=_RED, linewidth=1.2, label=f"mean {v.mean():.3g}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("samples")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, frameon=False)
    return _png(fig)


def grouped_bars_png(groups: Sequence[str], series: Sequence[Sequence[float | None]], labels: Sequence[str],
                     ylabel: str, xlabel: str, title: str, ylim: tuple[float, float] | None = (0.0, 1.0)) -> bytes:
    """Grouped bars: one group per entry of ``groups`` (x axis), one bar per series (None: no bar)."""
    if any(len(v) != len(groups) for v in series) or len(series) != len(labels) or not series:
        raise ValueError(f"series: expected one or more series of {len(groups)} values, one label each, got "
                         f"{[len(v) for v in series]} and {len(labels)} labels")
    fig = _figure(4.8, 3.0)
    ax = fig.add_subplot()
    x = np.arange(len(groups))
    width = 0.8 / len(series)
    for k, (values, label) in enumerate(zip(series, labels)):
        v = np.array([np.nan if r is None else r for r in values], dtype=float)
        ax.bar(x + (k - (len(series) - 1) / 2) * width, v, width, label=label, color=(_BLUE, _RED, _GREY)[k % 3])
    ax.set_xticks(x, list(groups))
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.set_ylabel(ylabel)
    ax.set_xlabel(xlabel)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, frameon=False)
    return _png(fig)


def scatter_png(x: Sequence[float], y: Sequence[float], xlabel: str, ylabel: str, title: str) -> bytes:
    """One point per sample: e.g. x = PD (mm) against y = MPJPE (cm)."""
    xs, ys = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if xs.shape != ys.shape or xs.ndim != 1:
        raise ValueError(f"x, y: expected equal shapes (N,), got {xs.shape} and {ys.shape}")
    fig = _figure(4.6, 3.4)
    ax = fig.add_subplot()
    ax.scatter(xs, ys, s=14, color=_BLUE, alpha=0.75, edgecolors="none")
    ax.ticklabel_format(useOffset=False)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, color="#e5e8eb", linewidth=0.6)
    return _png(fig)


def pareto_front(x: Sequence[float], y: Sequence[float], y_higher_is_better: bool) -> np.ndarray:
    """(N,) bool: points that no other point beats on both axes (x: lower is better).

    A point is dominated when another is at least as good on both axes and strictly better on one.
    """
    xs = np.asarray(x, dtype=np.float64)
    ys = np.asarray(y, dtype=np.float64) * (-1.0 if y_higher_is_better else 1.0)
    if xs.shape != ys.shape or xs.ndim != 1:
        raise ValueError(f"x, y: expected equal shapes (N,), got {xs.shape} and {ys.shape}")
    le = (xs[None, :] <= xs[:, None]) & (ys[None, :] <= ys[:, None])
    lt = (xs[None, :] < xs[:, None]) | (ys[None, :] < ys[:, None])
    return ~(le & lt).any(axis=1)


def _pareto_panel(ax, names, xs, ys, xlabel, ylabel, higher):
    ok = [i for i in range(len(names)) if xs[i] is not None and ys[i] is not None]
    if not ok:
        ax.text(0.5, 0.5, f"no {xlabel.split(' ')[0]} values\n(not simulated)" if "SD" in xlabel else "no values",
                ha="center", va="center", transform=ax.transAxes, color=_GREY)
        ax.set_xlabel(xlabel)
        ax.set_xticks([])
        ax.set_yticks([])
        return
    x = np.array([xs[i] for i in ok], float)
    y = np.array([ys[i] for i in ok], float)
    front = pareto_front(x, y, higher)
    order = np.argsort(x[front])
    ax.plot(x[front][order], y[front][order], color=_RED, linewidth=1, zorder=1, label="Pareto front")
    ax.scatter(x[~front], y[~front], s=36, color=_GREY, zorder=2)
    ax.scatter(x[front], y[front], s=36, color=_RED, zorder=3)
    for j, i in enumerate(ok):
        ax.annotate(names[i], (x[j], y[j]), textcoords="offset points", xytext=(5, 4), fontsize=8)
    ax.margins(0.15)
    ax.set_xlabel(xlabel + " (lower is better)")
    ax.set_ylabel(ylabel + (" (higher is better)" if higher else " (lower is better)"))
    ax.grid(True, color="#e5e8eb", linewidth=0.6)
    ax.legend(fontsize=8, frameon=False)


def pareto_png(names: Sequence[str], accuracy: Sequence[float | None], pd_mm: Sequence[float | None],
               sd_cm: Sequence[float | None], accuracy_label: str, accuracy_higher_is_better: bool) -> bytes:
    """Two panels, one point per run: accuracy against PD (mm) and against SD (cm), fronts marked."""
    if not len(names) == len(accuracy) == len(pd_mm) == len(sd_cm):
        raise ValueError(f"names, accuracy, pd_mm, sd_cm: expected equal lengths, got "
                         f"{len(names)}, {len(accuracy)}, {len(pd_mm)}, {len(sd_cm)}")
    fig = _figure(9.0, 3.6)
    left, right = fig.subplots(1, 2)
    _pareto_panel(left, names, pd_mm, accuracy, "PD mm", accuracy_label, accuracy_higher_is_better)
    _pareto_panel(right, names, sd_cm, accuracy, "SD cm", accuracy_label, accuracy_higher_is_better)
    return _png(fig)


def _agreement_panel(ax, x, y, xlabel, ylabel, threshold_cm, hi):
    xs = np.maximum(np.asarray(x, np.float64), SD_PLOT_FLOOR_CM)
    ys = np.maximum(np.asarray(y, np.float64), SD_PLOT_FLOOR_CM)
    agree = (np.asarray(x) < threshold_cm) == (np.asarray(y) < threshold_cm)
    lo = SD_PLOT_FLOOR_CM * 0.7
    ax.plot([lo, hi], [lo, hi], color=_GREY, linewidth=0.8, linestyle=":", label="equal SD")
    ax.axvline(threshold_cm, color=_GREY, linewidth=1.0, linestyle="--")
    ax.axhline(threshold_cm, color=_GREY, linewidth=1.0, linestyle="--",
               label=f"stable / unstable ({threshold_cm:g} cm)")
    ax.scatter(xs[agree], ys[agree], s=14, color=_BLUE, alpha=0.75, edgecolors="none",
               label=f"agree ({int(agree.sum())})")
    ax.scatter(xs[~agree], ys[~agree], s=22, color=_RED, alpha=0.9, edgecolors="none",
               label=f"disagree ({int((~agree).sum())})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_aspect("equal")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, color="#e5e8eb", linewidth=0.6)
    ax.legend(fontsize=7, frameon=False, loc="best")


def sd_agreement_png(x: Sequence[float], panels: Sequence[tuple[Sequence[float], str]], xlabel: str,
                     threshold_cm: float) -> bytes:
    """One panel per compared SD: x = reference SD (cm) against y = compared SD (cm), one point per sample.

    Log axes (values below ``SD_PLOT_FLOOR_CM`` drawn at it), the threshold as dashed lines on both
    axes, the diagonal dotted; points on different sides of the threshold in red.
    Args: x: (N,) cm. panels: [(y (N,) cm, y label)], one or more.
    """
    xs = np.asarray(x, dtype=np.float64)
    if xs.ndim != 1 or xs.size == 0 or not panels:
        raise ValueError(f"x, panels: expected x of shape (N,) with N >= 1 and at least one panel, "
                         f"got {xs.shape} and {len(panels)} panels")
    for y, label in panels:
        if np.asarray(y).shape != xs.shape:
            raise ValueError(f"panel {label!r}: expected shape {xs.shape} like x, got {np.asarray(y).shape}")
    # the same limits on every axis of every panel, so the panels compare at a glance
    hi = 1.4 * max([float(xs.max()), 2.5 * float(threshold_cm)] + [float(np.max(y)) for y, _ in panels])
    fig = _figure(4.2 * len(panels), 4.0)
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    for ax, (y, label) in zip(axes, panels):
        _agreement_panel(ax, xs, np.asarray(y, np.float64), xlabel, label, float(threshold_cm), hi)
    return _png(fig)

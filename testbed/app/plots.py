"""Figures of one run: ``plot_run(result)`` for a quadrotor or wing RunResult.

Quadrotor: position against the reference, position error, body rates and rotor speeds (and the
cable tension with a slung load). Wing: plunge, pitch and flap deflection against time.
``annotated_heatmaps``: panels of annotated heat maps (a study's controller x condition grids).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from testbed.core.quadrotor_model import POS, RATE, ROTOR


def reference_positions(result, reference=None) -> np.ndarray:
    """The reference position at each logged time (n, 3) [m]; the scenario's own reference
    unless ``reference`` is given."""
    if reference is None:
        from testbed.harness.scenarios import get_scenario

        reference = get_scenario(result.scenario).reference()
    return np.array([reference.sample(float(t)).position for t in result.series["time"]])


def position_error(result, reference=None) -> tuple[np.ndarray, np.ndarray]:
    """(time (n,) [s], |p - p_ref| (n,) [m]) of a quadrotor run."""
    ref = reference_positions(result, reference)
    return result.series["time"], np.linalg.norm(result.series["state"][:, POS] - ref, axis=1)


def pyplot():
    """matplotlib.pyplot with the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_run(result, path: str | Path | None = None, *, reference=None):
    """A figure of ``result`` (quadrotor or wing); saved as PNG when ``path`` is given.
    Returns the matplotlib Figure."""
    plt = pyplot()
    t, x = result.series["time"], result.series["state"]
    wing = x.shape[1] == 5
    fig, axes = plt.subplots(3 if wing else 4, 1, figsize=(9, 8), sharex=True, layout="constrained")
    if wing:
        axes[0].plot(t, 1e3 * x[:, 0])
        axes[0].set_ylabel("plunge h [mm]")
        axes[1].plot(t, np.degrees(x[:, 1]))
        axes[1].set_ylabel("pitch α [deg]")
        axes[2].plot(t, np.degrees(x[:, 4]))
        axes[2].set_ylabel("flap β [deg]")
    else:
        ref = reference_positions(result, reference)
        for i, (axis, color) in enumerate(zip("xyz", ("C0", "C1", "C2"))):
            axes[0].plot(t, x[:, i], color=color, label=axis)
            axes[0].plot(t, ref[:, i], color=color, linestyle="--", linewidth=0.8)
        axes[0].set_ylabel("position [m]\n(dashed: reference)")
        axes[0].legend(fontsize=8, ncol=3)
        err = np.linalg.norm(x[:, POS] - ref, axis=1)
        axes[1].plot(t, err, label=f"mean {err.mean():.3f} m")
        axes[1].set_ylabel("position error [m]")
        axes[1].legend(fontsize=8)
        axes[2].plot(t, x[:, RATE], linewidth=0.8, label=["p", "q", "r"])
        axes[2].set_ylabel("body rates [rad/s]")
        axes[2].legend(fontsize=8, ncol=3)
        axes[3].plot(t, x[:, ROTOR], linewidth=0.8, label=[f"rotor {i}" for i in range(1, 5)])
        axes[3].set_ylabel("rotor speeds [rad/s]")
        axes[3].legend(fontsize=7, ncol=4, loc="lower left")
        if "cable_tension" in result.series:
            twin = axes[3].twinx()
            twin.plot(t, result.series["cable_tension"], color="k", linewidth=0.6, alpha=0.6)
            twin.set_ylabel("cable tension [N]")
    axes[-1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"{result.scenario} / {result.controller} / {result.plant}: {result.status.value}", fontsize=10)
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


@dataclass(frozen=True)
class HeatmapPanel:
    """One annotated heat map: ``values`` (rows, cols) coloured, ``texts`` (rows, cols) written in the
    cells; NaN values are drawn blank (with their text). ``colorbar`` labels the panel's own scale
    (``log``: a logarithmic one, for values > 0), from ``vmin`` to ``vmax`` (None: the values' range;
    values beyond them take the end colours)."""

    title: str
    values: np.ndarray
    texts: tuple[tuple[str, ...], ...]
    rows: tuple[str, ...]
    cols: tuple[str, ...]
    colorbar: str
    log: bool = True
    vmin: float | None = None
    vmax: float | None = None


def annotated_heatmaps(
    panels: Sequence[HeatmapPanel], path: str | Path, *, title: str, ncols: int = 2, cmap: str = "RdYlGn_r"
) -> Path:
    """``panels`` on a grid of ``ncols`` columns, each with its own colour bar, saved as a PNG at ``path``.

    Cell text is black on light colours and white on dark ones (by the colour's luminance)."""
    from matplotlib.colors import LogNorm, Normalize

    plt = pyplot()
    if not panels:
        raise ValueError("annotated_heatmaps: no panels to draw")
    nrows = -(-len(panels) // ncols)
    width = max(len(p.cols) for p in panels)
    height = max(len(p.rows) for p in panels)
    fig, axes = plt.subplots(
        nrows,
        ncols,
        squeeze=False,
        layout="constrained",
        figsize=(ncols * (2.2 + 1.05 * width), nrows * (1.1 + 0.55 * height)),
    )
    colormap = plt.get_cmap(cmap)
    for ax, panel in zip(axes.flat, panels):
        values = np.asarray(panel.values, dtype=float)
        if values.shape != (len(panel.rows), len(panel.cols)):
            raise ValueError(f"panel '{panel.title}': values {values.shape} do not match the rows and columns")
        finite = values[np.isfinite(values) & ((values > 0) if panel.log else True)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (1.0, 2.0)
        lo, hi = panel.vmin if panel.vmin is not None else lo, panel.vmax if panel.vmax is not None else hi
        hi = hi if hi > lo else lo * 1.01 + 1e-12
        norm = LogNorm(vmin=lo, vmax=hi, clip=True) if panel.log else Normalize(vmin=lo, vmax=hi, clip=True)
        shown = np.where(np.isfinite(values) & ((values > 0) if panel.log else True), values, np.nan)
        im = ax.imshow(np.ma.masked_invalid(shown), cmap=colormap, norm=norm, aspect="auto")
        for i in range(values.shape[0]):
            for j in range(values.shape[1]):
                v = shown[i, j]
                r, g, b, _ = colormap(norm(v)) if np.isfinite(v) else (1.0, 1.0, 1.0, 1.0)
                color = "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"
                ax.text(j, i, panel.texts[i][j], ha="center", va="center", fontsize=7, color=color)
        ax.set_xticks(range(len(panel.cols)), panel.cols, fontsize=7, rotation=30, ha="right")
        ax.set_yticks(range(len(panel.rows)), panel.rows, fontsize=7)
        ax.set_title(panel.title, fontsize=9)
        bar = fig.colorbar(im, ax=ax, shrink=0.9, label=panel.colorbar)
        if panel.log:  # a few plain labels, not matplotlib's powers of ten on a narrow range
            bar.ax.minorticks_off()
            ticks = np.geomspace(lo, hi, 4)
            bar.set_ticks(ticks, labels=[f"{v:.3g}" for v in ticks])
        bar.ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)

"""The paper's figures (docs/report.md, "The paper's figures"), each a matplotlib Figure built from
plain arrays and rows.

Figures use matplotlib's object API with the Agg canvas, never pyplot, so nothing global is
touched and reports can be built from any thread or test. `render` turns a figure into PNG
bytes and SVG text whose bytes are the same for the same data (no dates, fixed SVG id salt),
so a rebuilt report only differs where its numbers do.
"""

from __future__ import annotations

import functools
import io
import textwrap
from dataclasses import dataclass, field

import numpy as np

from rlhab.geometry.voronoi import lloyd_relaxation
from rlhab.regions import CircleRegion, Region, as_region
from rlhab.report.labels import METRICS, TEAM_MARKERS, controller_color, controller_label, controller_name

_RC = {
    "svg.hashsalt": "rlhab-report",
    "svg.fonttype": "path",
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
}


@dataclass(frozen=True)
class RenderedFigure:
    """One figure ready to write: its file stem, a heading and caption for the report, both formats."""

    name: str
    title: str
    caption: str
    png: bytes
    svg: str
    dpi: int  # pixels per figure inch of the PNG


def new_figure(width_in: float, height_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def render(fig, name: str, title: str, caption: str, dpi: int = 150) -> RenderedFigure:
    import matplotlib

    with matplotlib.rc_context(_RC):
        png, svg = io.BytesIO(), io.BytesIO()
        fig.savefig(png, format="png", dpi=dpi, metadata={"Software": None})
        fig.savefig(svg, format="svg", metadata={"Date": None, "Creator": None})
    return RenderedFigure(name=name, title=title, caption=caption, png=png.getvalue(), svg=svg.getvalue().decode("utf-8"), dpi=dpi)


def _styled(build):
    """Build a figure under the report's style, so fonts are set when artists are made."""

    @functools.wraps(build)
    def wrapper(*args, **kwargs):
        import matplotlib

        with matplotlib.rc_context(_RC):
            return build(*args, **kwargs)

    return wrapper


def draw_region(ax, region: Region, color="k", lw: float = 1.0) -> list:
    """The region's outline (a circle, or a polygon's rings) and its no-fly zones, hatched red; the artists."""
    artists = [ax.plot(ring[:, 0], ring[:, 1], color=color, lw=lw)[0] for ring in region.outlines_km()]
    for k, ring in enumerate(region.no_fly_outlines_km()):
        artists += ax.fill(ring[:, 0], ring[:, 1], facecolor="none", edgecolor="tab:red", hatch="////", lw=0.9, label="no-fly zone" if k == 0 else None)
    return artists


def map_extent(region: Region, factor: float) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1): a square around the region's bounding box, `factor` times its half-size
    (a circle: +-factor R)."""
    minx, miny, maxx, maxy = region.bounds_km
    half = factor * max(maxx - minx, maxy - miny) / 2.0
    cx, cy = (minx + maxx) / 2.0, (miny + maxy) / 2.0
    return cx - half, cx + half, cy - half, cy + half


def balloon_colors(n: int) -> list:
    import matplotlib

    cmap = matplotlib.colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(n)]


def _map_axes(ax, extent_km: tuple[float, float, float, float]) -> None:
    ax.set_xlim(extent_km[0], extent_km[1])
    ax.set_ylim(extent_km[2], extent_km[3])
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")


# ---- scatter plots ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Series:
    """Episodes of one controller for one team: what a scatter plot draws with one colour and marker."""

    controller: str
    agents: int
    rows: list[dict]


def team_markers(series: list[Series]) -> dict[int, str]:
    sizes = sorted({s.agents for s in series})
    return {n: TEAM_MARKERS[k % len(TEAM_MARKERS)] for k, n in enumerate(sizes)}


@_styled
def scatter_twr(series: list[Series], y_metric: str, x_metric: str = "group_twr"):
    """Per-episode x_metric against y_metric: colour = controller, marker = team size."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig = new_figure(5.2, 4.0)
    ax = fig.add_subplot()
    xi, yi = METRICS[x_metric], METRICS[y_metric]
    controllers = list(dict.fromkeys(s.controller for s in series))
    markers = team_markers(series)
    for s in series:
        x = np.array([r[x_metric] for r in s.rows], dtype=float) * xi.scale
        y = np.array([r[y_metric] for r in s.rows], dtype=float) * yi.scale
        ax.scatter(
            x, y, s=18, marker=markers[s.agents], facecolor=controller_color(s.controller, controllers),
            edgecolor="none", alpha=0.6,
        )
    if x_metric == "group_twr":
        ax.set_xlim(-3, 103)  # the whole 0-100 % range, so figures of different runs compare
    ax.set_xlabel(xi.label)
    ax.set_ylabel(yi.label)
    ax.grid(True, lw=0.4, alpha=0.5)
    handles = [Patch(facecolor=controller_color(c, controllers), label=controller_name(c)) for c in controllers]
    handles += [Line2D([], [], ls="", marker=m, ms=6, color="0.35", label=f"{n} agents") for n, m in markers.items()]
    ax.legend(handles=handles, loc="best", frameon=True, framealpha=0.85)
    return fig


# ---- learning curves ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Curve:
    """A training run's metrics.csv as columns (NaN where a row did not log the value)."""

    label: str
    columns: dict[str, np.ndarray] = field(default_factory=dict)


def moving_average(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last `window` finite values (NaNs skipped, not propagated)."""
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(y)
    c = np.concatenate([[0.0], np.cumsum(np.where(ok, y, 0.0))])
    k = np.concatenate([[0], np.cumsum(ok)])
    idx = np.arange(1, len(y) + 1)
    lo = np.maximum(idx - window, 0)
    n = k[idx] - k[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (c[idx] - c[lo]) / n, np.nan)


LEARNING_PANELS = (
    ("episode_reward", "episode reward", 1.0),
    ("group_twr", METRICS["group_twr"].label, 100.0),
    ("separation_ratio", "separation ratio (reward form)", 1.0),
)


def _learning_panels():
    """The learning-curve figure, its panels (LEARNING_PANELS) and the colour map of its lines."""
    import matplotlib

    fig = new_figure(6.0, 7.0)
    return fig, fig.subplots(len(LEARNING_PANELS), 1, sharex=True), matplotlib.colormaps["tab10"]


@dataclass(frozen=True)
class Level:
    """A reference controller's mean over its evaluation episodes (metric -> value), drawn across
    the learning curves so a curve shows where it stands against greedy and the planner."""

    label: str
    controller: str
    values: dict[str, float] = field(default_factory=dict)


LEGEND_WIDTH = 44  # characters a learning-curve legend line holds before it wraps
LEVEL_STYLES = {"baseline": ":", "lookahead": "-."}  # greedy dotted, the planner dash-dotted


def _draw_levels(axes, levels: list[Level]) -> None:
    for level in levels:
        for ax, (metric, _, scale) in zip(axes, LEARNING_PANELS):
            v = level.values.get(metric, float("nan"))
            if np.isfinite(v):
                ax.axhline(v * scale, color="0.25", lw=1.1, ls=LEVEL_STYLES.get(level.controller, "--"), label=level.label)


def _label_learning_panels(axes, legend: bool) -> None:
    for ax, (_, label, _) in zip(axes, LEARNING_PANELS):
        ax.set_ylabel(label)
        ax.grid(True, lw=0.4, alpha=0.5)
    axes[-1].set_xlabel("environment steps (millions)")
    if legend:  # long labels (a team, a controller named by its settings, what the line is) wrapped, so the panels keep their width
        handles, labels = axes[0].get_legend_handles_labels()
        axes[0].legend(handles, [textwrap.fill(text, LEGEND_WIDTH, break_long_words=False) for text in labels], loc="best")


@_styled
def learning_curves(curves: list[Curve], levels: list[Level] = ()):
    """Episode reward, group TWR and separation ratio against environment steps, one colour per
    team; the references' `levels` as horizontal lines."""
    fig, axes, colors = _learning_panels()
    _draw_levels(axes, list(levels))
    for k, curve in enumerate(curves):
        steps_m = curve.columns["env_steps"] / 1e6
        color = colors(k % 10)
        for ax, (metric, _, scale) in zip(axes, LEARNING_PANELS):
            train = curve.columns.get(f"charts/{metric}")
            if train is not None and np.isfinite(train).any():
                ok = np.isfinite(train)
                ax.plot(steps_m[ok], train[ok] * scale, color=color, lw=0.6, alpha=0.3)
                window = max(1, int(ok.sum()) // 25)
                ax.plot(steps_m[ok], moving_average(train[ok], window) * scale, color=color, lw=1.4, label=f"{curve.label} (training, smoothed)")
            ev = curve.columns.get(f"eval/{metric}")
            if ev is not None and np.isfinite(ev).any():
                ok = np.isfinite(ev)
                ax.plot(steps_m[ok], ev[ok] * scale, color=color, lw=1.0, ls="--", marker="o", ms=3, label=f"{curve.label} (greedy evaluation)")
    _label_learning_panels(axes, bool(curves) or bool(levels))
    return fig


@dataclass(frozen=True)
class CurveBand:
    """One controller's learning curves over seeds: column -> (env steps, mean, lowest, highest seed)."""

    label: str
    seeds: int
    lines: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)


@_styled
def learning_curves_banded(bands: list[CurveBand], levels: list[Level] = ()):
    """The panels of `learning_curves`, each line the mean over seeds in a band from the lowest to the highest seed."""
    fig, axes, colors = _learning_panels()
    _draw_levels(axes, list(levels))
    for k, band in enumerate(bands):
        color = colors(k % 10)
        for ax, (metric, _, scale) in zip(axes, LEARNING_PANELS):
            for column, style, what in ((f"charts/{metric}", {"lw": 1.4}, "training, smoothed"),
                                        (f"eval/{metric}", {"lw": 1.0, "ls": "--", "marker": "o", "ms": 3}, "greedy evaluation")):  # fmt: skip
                if column not in band.lines:
                    continue
                steps, mean, lo, hi = band.lines[column]
                ax.fill_between(steps / 1e6, lo * scale, hi * scale, color=color, alpha=0.18 if column.startswith("charts/") else 0.1, lw=0)
                ax.plot(steps / 1e6, mean * scale, color=color, label=f"{band.label} ({what}, mean of {band.seeds} seeds)", **style)
    _label_learning_panels(axes, bool(bands) or bool(levels))
    return fig


# ---- trajectories and coverage heatmaps ---------------------------------------------------------
@dataclass(frozen=True)
class EpisodeView:
    """One episode of one controller: its track and final coverage heatmap."""

    title: str
    x_km: np.ndarray  # [T + 1, A]
    y_km: np.ndarray  # [T + 1, A]
    heat: np.ndarray  # [ny, nx] balloon-steps per cell, capped at T
    grid_x_km: np.ndarray  # [nx] cell centres
    grid_y_km: np.ndarray  # [ny]
    in_circle: np.ndarray  # [ny, nx] cells in the region


def _heat_extent(gx: np.ndarray, gy: np.ndarray) -> list[float]:
    dx = float(gx[1] - gx[0]) if len(gx) > 1 else 1.0
    dy = float(gy[1] - gy[0]) if len(gy) > 1 else 1.0
    return [gx[0] - dx / 2, gx[-1] + dx / 2, gy[0] - dy / 2, gy[-1] + dy / 2]


def draw_episode(ax, view: EpisodeView, region: Region, cap: float, extent_km):
    """Heatmap inside the region, each balloon's track (start o, end ●); returns the image."""
    heat = np.ma.masked_where(~view.in_circle, view.heat)
    img = ax.imshow(heat, origin="lower", extent=_heat_extent(view.grid_x_km, view.grid_y_km), cmap="viridis", vmin=0, vmax=cap, interpolation="nearest")
    draw_region(ax, region)
    colors = balloon_colors(view.x_km.shape[1])
    for i, c in enumerate(colors):
        ax.plot(view.x_km[:, i], view.y_km[:, i], color=c, lw=0.8)
        ax.plot(view.x_km[0, i], view.y_km[0, i], "o", mfc="none", mec=c, ms=4)
        ax.plot(view.x_km[-1, i], view.y_km[-1, i], "o", color=c, mec="k", mew=0.5, ms=4)
    _map_axes(ax, extent_km)
    ax.set_title(view.title)
    return img


@_styled
def trajectories_heatmaps(rows: list[tuple[str, list[EpisodeView]]], region: Region | float, cap: float):
    """Rows of (controller, views): the same episodes side by side, one row per controller."""
    region = as_region(region)
    ncol = max(len(v) for _, v in rows)
    fig = new_figure(2.6 * ncol + 0.8, 2.6 * len(rows) + 0.3)
    axes = np.atleast_2d(fig.subplots(len(rows), ncol, squeeze=False))
    lim = map_extent(region, 1.5)
    img = None
    for r, (controller, views) in enumerate(rows):
        for c in range(ncol):
            ax = axes[r, c]
            if c >= len(views):
                ax.set_axis_off()
                continue
            img = draw_episode(ax, views[c], region, cap, lim)
            if c:
                ax.set_ylabel("")
            else:
                ax.set_ylabel(f"{controller_label(controller)}\nnorth (km)")
            if r < len(rows) - 1:
                ax.set_xlabel("")
    if img is not None:
        fig.colorbar(img, ax=axes, shrink=0.8, label=f"balloon-steps per cell (cap {cap:g})")
    return fig


# ---- Voronoi partitions -------------------------------------------------------------------------
def random_region_points(n: int, region: Region, seed: int) -> np.ndarray:
    """n points uniform over the region (outside its no-fly zones), from a generator of (seed, n) alone."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), int(n)])))
    return np.stack(region.sample(rng, n), axis=-1)


def random_disc_points(n: int, radius_km: float, seed: int) -> np.ndarray:
    """n points uniform over the disc's area, from a generator of (seed, n) alone."""
    return random_region_points(n, CircleRegion(radius_km), seed)


def _draw_cells(ax, generators_km: np.ndarray, region: Region, colors) -> None:
    for parts, c in zip(region.cell_outlines(generators_km), colors):
        for poly in parts:
            if len(poly) >= 3:
                ax.fill(poly[:, 0], poly[:, 1], facecolor=c, alpha=0.22, edgecolor="0.25", lw=0.8)


@_styled
def voronoi_partitions(team_sizes: list[int], region: Region | float, iterations: int, seed: int = 0):
    """Cells of random starts after `iterations` Lloyd steps, clipped to the region (one panel per size)."""
    region = as_region(region)
    ncol = min(len(team_sizes), 2) if len(team_sizes) == 4 else len(team_sizes)
    nrow = int(np.ceil(len(team_sizes) / ncol))
    fig = new_figure(3.0 * ncol, 3.0 * nrow)
    axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()
    for ax, n in zip(axes, team_sizes):
        start = random_region_points(n, region, seed)
        relaxed = lloyd_relaxation(start, region, iterations)
        colors = balloon_colors(n)
        _draw_cells(ax, relaxed, region, colors)
        draw_region(ax, region, lw=1.2)
        for p0, p1 in zip(start, relaxed):
            ax.annotate("", xy=p1, xytext=p0, arrowprops={"arrowstyle": "->", "color": "0.5", "lw": 0.6})
        ax.plot(start[:, 0], start[:, 1], "x", color="0.45", ms=4, label="random start")
        ax.plot(relaxed[:, 0], relaxed[:, 1], "o", color="k", ms=3.5, label=f"after {iterations} Lloyd iterations")
        _map_axes(ax, map_extent(region, 1.08))
        ax.set_title(f"{n} agents")
    for ax in axes[len(team_sizes):]:
        ax.set_axis_off()
    axes[0].legend(loc="lower left", fontsize=7)
    return fig


@_styled
def partitions_over_time(x_km: np.ndarray, y_km: np.ndarray, waypoint_x_km: np.ndarray, waypoint_y_km: np.ndarray, region: Region | float, steps: list[int], dt_s: float):
    """One baseline episode at several steps: the Voronoi cells of the current waypoints, trails, waypoints."""
    region = as_region(region)
    fig = new_figure(2.7 * len(steps), 3.0)
    axes = np.atleast_1d(fig.subplots(1, len(steps), squeeze=False)).ravel()
    colors = balloon_colors(x_km.shape[1])
    lim = map_extent(region, 1.3)
    for k, (ax, t) in enumerate(zip(axes, steps)):
        wp = np.stack([waypoint_x_km[t], waypoint_y_km[t]], axis=-1)
        if np.all(np.isfinite(wp)):
            _draw_cells(ax, wp, region, colors)
        draw_region(ax, region)
        for i, c in enumerate(colors):
            ax.plot(x_km[: t + 1, i], y_km[: t + 1, i], color=c, lw=0.8)
            ax.plot(x_km[t, i], y_km[t, i], "o", color=c, mec="k", mew=0.5, ms=4.5)
            if np.all(np.isfinite(wp[i])):
                ax.plot([x_km[t, i], wp[i, 0]], [y_km[t, i], wp[i, 1]], color=c, lw=0.6, ls=":")
                ax.plot(wp[i, 0], wp[i, 1], "*", color=c, mec="k", mew=0.4, ms=8)
        _map_axes(ax, lim)
        if k:
            ax.set_ylabel("")
        ax.set_title(f"t = {t * dt_s / 3600.0:.1f} h (step {t})")
    return fig

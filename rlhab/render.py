"""One frame of an episode as an RGB array: the region, balloons, trails and an altitude strip."""

from __future__ import annotations

import numpy as np

from rlhab.regions import build_region


def render_frame(trail: np.ndarray, profile, step: int, size_px: tuple[int, int] = (720, 480)) -> np.ndarray:
    """trail [T, N, 3] of (x_km, y_km, alt_km) up to now -> uint8 image [H, W, 3]."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    region = build_region(profile.region)
    lo, hi = profile.episode.altitude_km
    dpi = 100
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes([0.06, 0.1, 0.55, 0.82])
    alt_ax = fig.add_axes([0.7, 0.1, 0.27, 0.82])
    colors = matplotlib.colormaps["tab10"].colors
    for ring in region.outlines_km():
        ax.plot(ring[:, 0], ring[:, 1], color="k", lw=1.2)
        ax.fill(ring[:, 0], ring[:, 1], color="0.93", zorder=0)
    for ring in region.no_fly_outlines_km():
        ax.fill(ring[:, 0], ring[:, 1], facecolor="none", edgecolor="tab:red", hatch="////", lw=0.9)
    n = trail.shape[1]
    t_h = np.arange(trail.shape[0]) * profile.episode.dt_s / 3600.0
    for i in range(n):
        c = colors[i % len(colors)]
        ax.plot(trail[:, i, 0], trail[:, i, 1], color=c, lw=0.8, alpha=0.8)
        ax.plot(trail[-1, i, 0], trail[-1, i, 1], "o", color=c, ms=6, mec="k")
        alt_ax.plot(t_h, trail[:, i, 2], color=c, lw=0.8)
    lim = max(1.3 * max(np.abs(region.bounds_km)), float(np.abs(trail[-1, :, :2]).max()) * 1.05)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    inside = region.inside(trail[-1, :, 0], trail[-1, :, 1])
    ax.set_title(f"step {step}: {int(inside.sum())}/{n} inside", fontsize=9)
    alt_ax.set_ylim(lo, hi)
    alt_ax.set_xlim(0, max(t_h[-1], profile.episode.steps * profile.episode.dt_s / 3600.0))
    alt_ax.set_xlabel("hours")
    alt_ax.set_ylabel("altitude (km)")
    canvas.draw()
    img = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return img

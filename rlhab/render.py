"""One frame of an episode as an RGB array: the circle, balloons, trails and an altitude strip."""

from __future__ import annotations

import numpy as np


def render_frame(trail: np.ndarray, profile, step: int, size_px: tuple[int, int] = (720, 480)) -> np.ndarray:
    """trail [T, N, 3] of (x_km, y_km, alt_km) up to now -> uint8 image [H, W, 3]."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    R = profile.region.coverage_radius_km
    lo, hi = profile.episode.altitude_km
    dpi = 100
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes([0.06, 0.1, 0.55, 0.82])
    alt_ax = fig.add_axes([0.7, 0.1, 0.27, 0.82])
    colors = matplotlib.colormaps["tab10"].colors
    theta = np.linspace(0, 2 * np.pi, 200)
    ax.plot(R * np.cos(theta), R * np.sin(theta), color="k", lw=1.2)
    ax.fill(R * np.cos(theta), R * np.sin(theta), color="0.93", zorder=0)
    n = trail.shape[1]
    t_h = np.arange(trail.shape[0]) * profile.episode.dt_s / 3600.0
    for i in range(n):
        c = colors[i % len(colors)]
        ax.plot(trail[:, i, 0], trail[:, i, 1], color=c, lw=0.8, alpha=0.8)
        ax.plot(trail[-1, i, 0], trail[-1, i, 1], "o", color=c, ms=6, mec="k")
        alt_ax.plot(t_h, trail[:, i, 2], color=c, lw=0.8)
    lim = max(1.3 * R, float(np.abs(trail[-1, :, :2]).max()) * 1.05)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    inside = np.hypot(trail[-1, :, 0], trail[-1, :, 1]) <= R
    ax.set_title(f"step {step}: {int(inside.sum())}/{n} inside", fontsize=9)
    alt_ax.set_ylim(lo, hi)
    alt_ax.set_xlim(0, max(t_h[-1], profile.episode.steps * profile.episode.dt_s / 3600.0))
    alt_ax.set_xlabel("hours")
    alt_ax.set_ylabel("altitude (km)")
    canvas.draw()
    img = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return img

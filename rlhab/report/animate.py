"""One episode as an animated GIF: balloons, trails, altitudes, coverage building up, waypoints.

    animate_episode(run.trajectories(), run.profile, "out.gif", episode=0)

The figure is built once and its artists are updated frame by frame (far cheaper than a new
figure per frame); the coverage heatmap grows by adding each frame's new steps, so the whole
animation costs one heatmap. Baseline runs (trajectories with ``waypoint_x_km``/``waypoint_y_km``)
also show the Voronoi cells of the current waypoints and the waypoints themselves. The region
is drawn as its outline (circle or polygon) with its no-fly zones hatched red. The GIF is
written to a temporary file and renamed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rlhab.errors import RlhabError
from rlhab.metrics import coverage_heatmap
from rlhab.regions import build_region
from rlhab.report.figures import balloon_colors, draw_region, map_extent
from rlhab.store import atomic_path


def _episode_arrays(ds, episode: int) -> dict[str, np.ndarray]:
    episodes = [int(e) for e in ds["episode"].values]
    if int(episode) not in episodes:
        span = ", ".join(map(str, episodes)) if len(episodes) <= 10 else f"{min(episodes)}-{max(episodes)}"
        raise RlhabError(f"episode {episode} is not in these trajectories (episodes {span})", param="episode")
    one = ds.sel(episode=int(episode))
    out = {n: np.asarray(one[n].values) for n in ("x_km", "y_km", "altitude_km", "inside")}
    for n in ("waypoint_x_km", "waypoint_y_km"):
        if n in one:
            out[n] = np.asarray(one[n].values)
    return out


def frame_steps(n_steps: int, max_frames: int) -> np.ndarray:
    """Evenly spaced steps 0..T, at most `max_frames` of them, always including both ends."""
    return np.unique(np.round(np.linspace(0, n_steps, max(2, min(max_frames, n_steps + 1)))).astype(int))


def animate_episode(
    traj_dataset,
    profile,
    out_path,
    episode: int = 0,
    *,
    fps: float = 10.0,
    max_frames: int = 120,
    size_px: tuple[int, int] = (900, 500),
    grid_km: float = 5.0,
) -> Path:
    """Render episode `episode` of a trajectories Dataset (dims episode, step, agent) to a GIF."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure
    from PIL import Image

    out_path = Path(out_path)
    if out_path.suffix.lower() != ".gif":
        raise RlhabError(f"out_path {out_path}: the file name must end in .gif", param="out_path")
    if not (fps > 0 and max_frames >= 2):
        raise RlhabError("animation: fps must be > 0 and max_frames at least 2")
    a = _episode_arrays(traj_dataset, episode)
    x, y, alt, inside = a["x_km"], a["y_km"], a["altitude_km"], a["inside"].astype(bool)
    T, N = x.shape[0] - 1, x.shape[1]
    R, sensor = build_region(profile.region), profile.region.sensor_radius_km
    lo_km, hi_km = profile.episode.altitude_km
    t_h = np.arange(T + 1) * profile.episode.dt_s / 3600.0
    waypoints = "waypoint_x_km" in a
    colors = balloon_colors(N)

    with matplotlib.rc_context({"font.size": 8}):
        fig = Figure(figsize=(size_px[0] / 100, size_px[1] / 100), dpi=100)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0.08, 0.1, 0.46, 0.82))
        alt_ax = fig.add_axes((0.63, 0.57, 0.35, 0.35))
        cov_ax = fig.add_axes((0.63, 0.1, 0.35, 0.33))

        heat0, gx, gy, in_circle = coverage_heatmap(x[:0], y[:0], R, sensor, grid_km)
        g = float(gx[1] - gx[0]) if len(gx) > 1 else grid_km
        extent = (gx[0] - g / 2, gx[-1] + g / 2, gy[0] - g / 2, gy[-1] + g / 2)
        cum = np.zeros_like(heat0, dtype=np.float64)
        img = ax.imshow(np.ma.masked_where(~in_circle, cum), origin="lower", extent=extent, cmap="viridis", vmin=0, vmax=T, interpolation="nearest")
        fig.colorbar(img, ax=ax, shrink=0.7, label="balloon-steps over the cell")
        outline = draw_region(ax, R)  # the region's outline and no-fly zones, drawn over the heatmap
        cells = PolyCollection([], facecolors="none", edgecolors="w", linewidths=0.8) if waypoints else None
        if cells is not None:
            ax.add_collection(cells)
        trails = [ax.plot([], [], color=c, lw=0.9)[0] for c in colors]
        dots = ax.scatter(x[0], y[0], s=28, c=colors, edgecolors="k", linewidths=0.5, zorder=5)
        stars = ax.scatter(x[0], y[0], s=70, marker="*", c=colors, edgecolors="w", linewidths=0.6, zorder=6) if waypoints else None
        x0, x1, y0, y1 = map_extent(R, 1.5)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xlabel("east (km)")
        ax.set_ylabel("north (km)")
        title = ax.set_title("")

        alt_lines = [alt_ax.plot([], [], color=c, lw=0.8)[0] for c in colors]
        alt_ax.set_xlim(0, max(t_h[-1], 1e-9))
        alt_ax.set_ylim(lo_km, hi_km)
        alt_ax.set_ylabel("altitude (km)")
        alt_ax.set_xticklabels([])
        alt_ax.grid(True, lw=0.3, alpha=0.5)

        inside_share = inside[:, :].mean(axis=1) * 100.0
        area_pct = np.full(T + 1, np.nan)
        in_line = cov_ax.plot([], [], color="k", lw=1.0, label="balloons inside (%)")[0]
        area_line = cov_ax.plot([], [], color="tab:green", lw=1.0, label="area covered so far (%)")[0]
        cov_ax.set_xlim(0, max(t_h[-1], 1e-9))
        cov_ax.set_ylim(0, 105)
        cov_ax.set_xlabel("hours")
        cov_ax.legend(loc="lower right", fontsize=7)
        cov_ax.grid(True, lw=0.3, alpha=0.5)

        animated = [img] + ([cells] if waypoints else []) + [*outline, *trails, dots] + ([stars] if waypoints else [])
        animated += [*alt_lines, in_line, area_line, title]  # drawn in this order over the static background
        for artist in animated:
            artist.set_animated(True)
        canvas.draw()  # everything static (axes, ticks, labels, colour bar) once
        background = canvas.copy_from_bbox(fig.bbox)

        frames = []
        prev = 0
        n_cells = max(int(in_circle.sum()), 1)
        for t in frame_steps(T, max_frames):
            if t > prev:  # steps prev+1..t join the heatmap (step 0 is the start, as in the metrics)
                cum += coverage_heatmap(x[prev + 1 : t + 1], y[prev + 1 : t + 1], R, sensor, grid_km)[0]
                prev = t
            area_pct[t] = 100.0 * float(((cum > 0) & in_circle).sum()) / n_cells
            img.set_data(np.ma.masked_where(~in_circle, np.minimum(cum, T)))
            for i in range(N):
                trails[i].set_data(x[: t + 1, i], y[: t + 1, i])
                alt_lines[i].set_data(t_h[: t + 1], alt[: t + 1, i])
            dots.set_offsets(np.stack([x[t], y[t]], axis=-1))
            if waypoints:
                k = min(t, T - 1)  # no waypoint is assigned after the last step
                wp = np.stack([a["waypoint_x_km"][k], a["waypoint_y_km"][k]], axis=-1)
                if np.all(np.isfinite(wp)):
                    cells.set_verts([ring for parts in R.cell_outlines(wp) for ring in parts])
                    stars.set_offsets(wp)
            in_line.set_data(t_h[: t + 1], inside_share[: t + 1])
            ok = np.isfinite(area_pct[: t + 1])
            area_line.set_data(t_h[: t + 1][ok], area_pct[: t + 1][ok])
            title.set_text(f"episode {int(episode)}  t = {t_h[t]:.1f} h (step {t}/{T})  {int(inside[t].sum())}/{N} inside")
            canvas.restore_region(background)
            for artist in animated:
                artist.axes.draw_artist(artist)
            rgb = np.asarray(canvas.buffer_rgba())[..., :3]
            frames.append(Image.fromarray(rgb).quantize(colors=255, method=Image.Quantize.FASTOCTREE))

    with atomic_path(out_path, suffix=".gif") as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], duration=int(round(1000 / fps)), loop=0)
    return out_path

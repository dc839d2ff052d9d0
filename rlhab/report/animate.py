"""One episode as an animated GIF: balloons, trails, altitudes, coverage building up, waypoints.

    animate_episode(run.trajectories(), run.profile, "out.gif", episode=0)

What each frame shows is computed first (`episode_frames`, an `EpisodeFrames`), then drawn
(`draw_frames`). The figure is built once and its artists are updated frame by frame (far
cheaper than a new figure per frame); the coverage heatmap grows by adding each frame's new
steps (`EpisodeFrames.heatmaps`), so a pass over the animation costs one heatmap and holds one
grid, however many frames. Baseline runs (trajectories with ``waypoint_x_km``/``waypoint_y_km``)
also show the Voronoi cells of the current waypoints and the waypoints themselves. The region
is drawn as its outline (circle or polygon) with its no-fly zones hatched red. The GIF is
written to a temporary file and renamed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from rlhab.errors import RlhabError
from rlhab.metrics import coverage_heatmap
from rlhab.profile import DEFAULT_GRID_KM
from rlhab.regions import Region, build_region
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


@dataclass(frozen=True)
class EpisodeFrames:
    """Everything the frames of one episode's animation show, computed before anything is drawn.

    Per step ([T + 1] or [T + 1, N]): positions, altitudes, who is inside; per frame ([F], in
    `steps` order): the share of the region covered so far, the waypoints and their cells (None
    where none is assigned: the frame keeps the previous ones) and the title."""

    episode: int
    region: Region
    sensor_radius_km: float
    grid_km: float
    x_km: np.ndarray
    y_km: np.ndarray
    altitude_km: np.ndarray
    altitude_band_km: tuple[float, float]
    t_h: np.ndarray  # [T + 1] hours since the start
    inside_pct: np.ndarray  # [T + 1] share of balloons inside (%)
    steps: np.ndarray  # [F] the step each frame shows
    area_pct: np.ndarray  # [F] share of the region's cells covered so far (%)
    in_region: np.ndarray  # [ny, nx] the heatmap grid's cells inside the region
    heat_extent_km: tuple[float, float, float, float]  # (left, right, bottom, top) of the heatmap grid
    waypoints: list[np.ndarray | None] | None  # None: the trajectories hold no waypoints
    cells: list[list | None] | None  # the waypoints' Voronoi cells, as rings
    titles: list[str]

    @property
    def n_steps(self) -> int:
        return self.x_km.shape[0] - 1

    @property
    def n_agents(self) -> int:
        return self.x_km.shape[1]

    def heatmaps(self) -> Iterator[np.ndarray]:
        """Per frame, the balloon-steps over each cell so far (`cumulative_heat`)."""
        return cumulative_heat(self.x_km, self.y_km, self.steps, self.region, self.sensor_radius_km, self.grid_km, self.in_region.shape)


def cumulative_heat(x_km, y_km, steps, region: Region, sensor_radius_km: float, grid_km: float, shape) -> Iterator[np.ndarray]:
    """At each of `steps`, the balloon-steps over each cell so far (step 0 is the start, as in the
    metrics, and is not counted): the steps since the last one are added to one grid, yielded each time."""
    cum = np.zeros(shape, dtype=np.float64)
    prev = 0
    for t in steps:
        if t > prev:
            cum += coverage_heatmap(x_km[prev + 1 : t + 1], y_km[prev + 1 : t + 1], region, sensor_radius_km, grid_km)[0]
            prev = t
        yield cum


def episode_frames(traj_dataset, profile, episode: int = 0, *, max_frames: int = 120, grid_km: float = DEFAULT_GRID_KM) -> EpisodeFrames:
    """What each frame of episode `episode` of a trajectories Dataset (dims episode, step, agent) shows."""
    a = _episode_arrays(traj_dataset, episode)
    x, y, inside = a["x_km"], a["y_km"], a["inside"].astype(bool)
    T, N = x.shape[0] - 1, x.shape[1]
    region = build_region(profile.region)
    t_h = np.arange(T + 1) * profile.episode.dt_s / 3600.0
    _, gx, gy, in_region = coverage_heatmap(x[:0], y[:0], region, profile.region.sensor_radius_km, grid_km)
    g = float(gx[1] - gx[0]) if len(gx) > 1 else grid_km
    steps = frame_steps(T, max_frames)
    waypoints = cells = None
    if "waypoint_x_km" in a:
        waypoints, cells = [], []
        for t in steps:
            k = min(t, T - 1)  # no waypoint is assigned after the last step
            wp = np.stack([a["waypoint_x_km"][k], a["waypoint_y_km"][k]], axis=-1)
            finite = bool(np.all(np.isfinite(wp)))
            waypoints.append(wp if finite else None)
            cells.append([ring for parts in region.cell_outlines(wp) for ring in parts] if finite else None)
    n_cells = max(int(in_region.sum()), 1)
    heat = cumulative_heat(x, y, steps, region, profile.region.sensor_radius_km, grid_km, in_region.shape)
    area_pct = np.array([100.0 * float(((cum > 0) & in_region).sum()) / n_cells for cum in heat])
    return EpisodeFrames(
        episode=int(episode), region=region, sensor_radius_km=profile.region.sensor_radius_km, grid_km=grid_km,
        x_km=x, y_km=y, altitude_km=a["altitude_km"], altitude_band_km=tuple(profile.episode.altitude_km), t_h=t_h,
        inside_pct=inside[:, :].mean(axis=1) * 100.0, steps=steps, area_pct=area_pct, in_region=in_region,
        heat_extent_km=(gx[0] - g / 2, gx[-1] + g / 2, gy[0] - g / 2, gy[-1] + g / 2), waypoints=waypoints, cells=cells,
        titles=[f"episode {int(episode)}  t = {t_h[t]:.1f} h (step {t}/{T})  {int(inside[t].sum())}/{N} inside" for t in steps],
    )  # fmt: skip


def animate_episode(
    traj_dataset,
    profile,
    out_path,
    episode: int = 0,
    *,
    fps: float = 10.0,
    max_frames: int = 120,
    size_px: tuple[int, int] = (900, 500),
    grid_km: float = DEFAULT_GRID_KM,
) -> Path:
    """Render episode `episode` of a trajectories Dataset (dims episode, step, agent) to a GIF."""
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".gif":
        raise RlhabError(f"out_path {out_path}: the file name must end in .gif", param="out_path")
    if not (fps > 0 and max_frames >= 2):
        raise RlhabError("animation: fps must be > 0 and max_frames at least 2")
    return draw_frames(episode_frames(traj_dataset, profile, episode, max_frames=max_frames, grid_km=grid_km), out_path, fps=fps, size_px=size_px)


def draw_frames(frames: EpisodeFrames, out_path, *, fps: float = 10.0, size_px: tuple[int, int] = (900, 500)) -> Path:
    """Draw computed frames and write them as a GIF (through a temporary file)."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from PIL import Image

    with matplotlib.rc_context({"font.size": 8}):
        fig = Figure(figsize=(size_px[0] / 100, size_px[1] / 100), dpi=100)
        canvas = FigureCanvasAgg(fig)
        art = _Artists(fig, frames)
        canvas.draw()  # everything static (axes, ticks, labels, colour bar) once
        background = canvas.copy_from_bbox(fig.bbox)
        images = []
        for i, cum in enumerate(frames.heatmaps()):
            art.show(frames, i, cum)
            canvas.restore_region(background)
            for artist in art.animated:
                artist.axes.draw_artist(artist)
            rgb = np.asarray(canvas.buffer_rgba())[..., :3]
            images.append(Image.fromarray(rgb).quantize(colors=255, method=Image.Quantize.FASTOCTREE))

    with atomic_path(Path(out_path), suffix=".gif") as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    return Path(out_path)


class _Artists:
    """The animation's figure: a map (heatmap, region, cells, trails, balloons, waypoints), the
    altitudes and the coverage over time; `animated` are redrawn on each frame, in this order."""

    def __init__(self, fig, frames: EpisodeFrames):
        from matplotlib.collections import PolyCollection

        T, colors, x, y = frames.n_steps, balloon_colors(frames.n_agents), frames.x_km, frames.y_km
        waypoints = frames.waypoints is not None
        ax = fig.add_axes((0.08, 0.1, 0.46, 0.82))
        alt_ax = fig.add_axes((0.63, 0.57, 0.35, 0.35))
        cov_ax = fig.add_axes((0.63, 0.1, 0.35, 0.33))

        empty = np.ma.masked_where(~frames.in_region, np.zeros(frames.in_region.shape))
        self.img = ax.imshow(empty, origin="lower", extent=frames.heat_extent_km, cmap="viridis", vmin=0, vmax=T, interpolation="nearest")
        fig.colorbar(self.img, ax=ax, shrink=0.7, label="balloon-steps over the cell")
        outline = draw_region(ax, frames.region)  # the region's outline and no-fly zones, drawn over the heatmap
        self.cells = PolyCollection([], facecolors="none", edgecolors="w", linewidths=0.8) if waypoints else None
        if self.cells is not None:
            ax.add_collection(self.cells)
        self.trails = [ax.plot([], [], color=c, lw=0.9)[0] for c in colors]
        self.dots = ax.scatter(x[0], y[0], s=28, c=colors, edgecolors="k", linewidths=0.5, zorder=5)
        self.stars = ax.scatter(x[0], y[0], s=70, marker="*", c=colors, edgecolors="w", linewidths=0.6, zorder=6) if waypoints else None
        x0, x1, y0, y1 = map_extent(frames.region, 1.5)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xlabel("east (km)")
        ax.set_ylabel("north (km)")
        self.title = ax.set_title("")

        self.alt_lines = [alt_ax.plot([], [], color=c, lw=0.8)[0] for c in colors]
        alt_ax.set_xlim(0, max(frames.t_h[-1], 1e-9))
        alt_ax.set_ylim(*frames.altitude_band_km)
        alt_ax.set_ylabel("altitude (km)")
        alt_ax.set_xticklabels([])
        alt_ax.grid(True, lw=0.3, alpha=0.5)

        self.in_line = cov_ax.plot([], [], color="k", lw=1.0, label="balloons inside (%)")[0]
        self.area_line = cov_ax.plot([], [], color="tab:green", lw=1.0, label="area covered so far (%)")[0]
        cov_ax.set_xlim(0, max(frames.t_h[-1], 1e-9))
        cov_ax.set_ylim(0, 105)
        cov_ax.set_xlabel("hours")
        cov_ax.legend(loc="lower right", fontsize=7)
        cov_ax.grid(True, lw=0.3, alpha=0.5)

        self.animated = [self.img] + ([self.cells] if waypoints else []) + [*outline, *self.trails, self.dots] + ([self.stars] if waypoints else [])
        self.animated += [*self.alt_lines, self.in_line, self.area_line, self.title]  # drawn in this order over the static background
        for artist in self.animated:
            artist.set_animated(True)

    def show(self, frames: EpisodeFrames, i: int, cum: np.ndarray) -> None:
        """Set every animated artist to frame i (`cum`: its heatmap)."""
        t, T = int(frames.steps[i]), frames.n_steps
        self.img.set_data(np.ma.masked_where(~frames.in_region, np.minimum(cum, T)))
        for k in range(frames.n_agents):
            self.trails[k].set_data(frames.x_km[: t + 1, k], frames.y_km[: t + 1, k])
            self.alt_lines[k].set_data(frames.t_h[: t + 1], frames.altitude_km[: t + 1, k])
        self.dots.set_offsets(np.stack([frames.x_km[t], frames.y_km[t]], axis=-1))
        if frames.waypoints is not None and frames.waypoints[i] is not None:
            self.cells.set_verts(frames.cells[i])
            self.stars.set_offsets(frames.waypoints[i])
        self.in_line.set_data(frames.t_h[: t + 1], frames.inside_pct[: t + 1])
        self.area_line.set_data(frames.t_h[frames.steps[: i + 1]], frames.area_pct[: i + 1])
        self.title.set_text(frames.titles[i])

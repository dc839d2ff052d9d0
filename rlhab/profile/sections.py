"""The typed, frozen sections of a mission profile and the whole `Profile`: every key, its unit, default and bounds."""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import shapely
import yaml
from pydantic import BaseModel, Field, ValidationInfo, field_validator, model_serializer, model_validator

from rlhab.choices import CONTROLLER_KINDS
from rlhab.errors import shown
from rlhab.profile.base import _Section
from rlhab.profile.learner import QMIXSection, named
from rlhab.profile.limits import MAX_AGENTS, MAX_ALTITUDE_KM, MAX_PLAN_STEPS, MAX_REGION_KM, Seed
from rlhab.geometry.frame import KM_PER_DEG
from rlhab.regions import build_region
from rlhab.regions import parse as region_parse
from rlhab.rewards import REWARDS


class RecordedFile(_Section):
    """A GeoJSON file's polygons as read when the profile was loaded (`rlhab.regions.parse.geojson_record`):
    what a run flies, so its folder never needs the file again and runs pair by content, not path."""

    path: str = Field(description="the path as given (relative paths: to the working directory of the load)")
    sha256: str = Field(pattern="^[0-9a-f]{64}$", description="sha256 of `geometry`")
    geometry: str = Field(description="the file's polygons as canonical GeoJSON text")


class Region(_Section):
    """The coverage region: a circle centred on the team goal, or a polygon (`rlhab.regions`).

    The centre is the frame's origin for both. A polygon comes from `polygon` ([lat, lon]
    vertices) or `geojson` (a file's Polygon or MultiPolygon, holes allowed); `no_fly` (a list
    of [lat, lon] polygons, or a GeoJSON path) are zones balloons should keep out of. A file is
    read once, into `geojson_file` / `no_fly_file` (its content and sha256), which is what is flown.
    """

    name: str = Field("sw-us", description="named region (data box for fetch-era5 / synthetic winds)")
    shape: Literal["circle", "polygon"] = "circle"
    center_lat: float = Field(35.0, ge=-89.0, le=89.0, description="degrees north")
    center_lon: float = Field(-106.6, ge=-180.0, le=360.0, description="degrees east")
    coverage_radius_km: float = Field(150.0, gt=0.0, le=MAX_REGION_KM, description="the circle's radius (shape: circle)")
    sensor_radius_km: float = Field(50.0, gt=0.0, le=MAX_REGION_KM)
    polygon: tuple[tuple[float, float], ...] | None = Field(None, description="[lat, lon] vertices (shape: polygon)")
    geojson: str | None = Field(None, min_length=1, description="GeoJSON Polygon/MultiPolygon file (shape: polygon)")
    no_fly: tuple[tuple[tuple[float, float], ...], ...] | str | None = Field(None, description="no-fly zones: a list of [lat, lon] polygons, or a GeoJSON file's path")
    geojson_file: RecordedFile | None = Field(None, description="region.geojson's content as read at load (filled in, not written by hand)")
    no_fly_file: RecordedFile | None = Field(None, description="region.no_fly's file content as read at load (filled in)")

    @model_validator(mode="before")
    @classmethod
    def _record_files(cls, data: Any) -> Any:
        """Read each GeoJSON path once into its record; a record of the same path (a run folder's
        profile.yaml) is used as it is, its sha256 checked, and the file is not read."""
        if not isinstance(data, dict):
            return data
        data = dict(data)
        for key in ("geojson", "no_fly"):
            data[f"{key}_file"] = _recorded(key, data.get(key), data.get(f"{key}_file"))
        return data

    @field_validator("polygon")
    @classmethod
    def _polygon(cls, v, info: ValidationInfo):
        if v is not None:
            region_parse.polygon_from_latlon(v, info.data.get("center_lon"))
        return v

    @field_validator("no_fly")
    @classmethod
    def _no_fly(cls, v, info: ValidationInfo):
        if not isinstance(v, str):  # a path's zones are checked with its record (Region.check)
            region_parse.no_fly_lonlat(v, info.data.get("center_lon"))
        return v

    @model_serializer(mode="wrap")
    def _plain_circle(self, handler):
        """A circle without zones writes only its 0.1.0 keys, so its profile.yaml stays byte-identical."""
        data = handler(self)
        for key in ("polygon", "geojson", "no_fly", "geojson_file", "no_fly_file"):
            if data.get(key) is None:
                data.pop(key, None)
        if data.get("shape") == "circle":
            data.pop("shape")
        else:
            data.pop("coverage_radius_km", None)  # a polygon has no radius
        return data

    def check(self) -> None:
        """Cross-key checks (the profile reports them): a polygon's source, its size, the vertices of
        all its geometry together, its free area and the start sampler's odds."""
        if self.shape == "circle" and (self.polygon is not None or self.geojson is not None):
            raise ValueError("region.polygon and region.geojson need region.shape: polygon")
        outline = None
        source = "region.coverage_radius_km"
        if self.shape == "polygon":
            if (self.polygon is None) == (self.geojson is None):
                raise ValueError("region.shape: polygon needs exactly one of region.polygon ([lat, lon] vertices) or region.geojson (a file)")
            source = "region.polygon" if self.polygon is not None else "region.geojson"
            outline = _named(source, region_parse.outline_lonlat, self)
            extent = region_parse.max_extent_km(outline, self.center_lat, self.center_lon)
            if extent > MAX_REGION_KM:
                raise ValueError(f"{source} reaches {extent:,.0f} km from the centre (region.center_lat/lon): at most {MAX_REGION_KM:,.0f} km is allowed")
        zones = _named("region.no_fly", region_parse.section_no_fly, self)
        total = region_parse.vertex_count(outline) + region_parse.vertex_count(zones)
        if total > region_parse.MAX_VERTICES:
            raise ValueError(f"the region's outline and no-fly zones have {total:,} vertices together: at most {region_parse.MAX_VERTICES:,}")
        _named("region.no_fly" if zones is not None else source, build_region, self)

    def latlon_bounds(self) -> tuple[float, float, float, float]:
        """(south, north, west, east) in degrees that the winds must cover (west/east in [-180, 180))."""
        if self.shape == "circle":
            clon = (self.center_lon + 180.0) % 360.0 - 180.0
            dlat = self.coverage_radius_km / KM_PER_DEG
            dlon = self.coverage_radius_km / (KM_PER_DEG * np.cos(np.deg2rad(self.center_lat)))
            return self.center_lat - dlat, self.center_lat + dlat, clon - dlon, clon + dlon
        west, south, east, north = region_parse.outline_lonlat(self).bounds  # within 180 degrees of the centre
        shift = -360.0 if west >= 180.0 else 360.0 if west < -180.0 else 0.0  # into [-180, 180) where the west edge allows
        return south, north, west + shift, east + shift

    def describe(self) -> str:
        if self.shape == "circle":
            return f"the coverage circle ({self.coverage_radius_km:g} km around {self.center_lat:g}, {self.center_lon:g})"
        s, n, w, e = self.latlon_bounds()
        return f"the coverage polygon (lat {s:.2f}..{n:.2f}, lon {w:.2f}..{e:.2f})"


def _recorded(key: str, path: Any, record: Any) -> dict | None:
    """The record of region.<key> when it is a path: `record` if it records that path (sha256 checked), else the file read."""
    if not isinstance(path, str) or not path:
        return None  # a record without its path is stale: dropped
    if isinstance(record, BaseModel):
        record = record.model_dump()
    if isinstance(record, dict) and record.get("path") == path:
        if not isinstance(record.get("geometry"), str) or region_parse.sha256_text(record["geometry"]) != record.get("sha256"):
            raise ValueError(f"region.{key}_file: its geometry does not match its sha256 (edited or corrupt); remove region.{key}_file to read {shown(path)} again")
        return record
    return _named(f"region.{key} = {shown(path)} is not allowed", region_parse.geojson_record, path)


def _named(what: str, fn, *args):
    """fn(*args), its ValueError (or a GEOS failure) reworded as one line naming `what`."""
    try:
        return fn(*args)
    except (ValueError, shapely.errors.GEOSException) as err:
        raise ValueError(f"{what}: {err}") from None


class Episode(_Section):
    steps: int = Field(2880, ge=1, le=1_000_000, description="steps per episode (truncation)")
    dt_s: float = Field(60.0, gt=0.0, le=3600.0, description="seconds per step")
    altitude_km: tuple[float, float] = Field((15.0, 25.0), description="[min, max] flight band")

    @field_validator("altitude_km")
    @classmethod
    def _band(cls, v: tuple[float, float]) -> tuple[float, float]:
        lo, hi = v
        if not (0.0 <= lo < hi <= MAX_ALTITUDE_KM):
            raise ValueError(f"must be [min, max] with 0 <= min < max <= {MAX_ALTITUDE_KM:g}")
        return v


class WindsSection(_Section):
    """Where winds come from: a netCDF path, ``store:<name>``, or ``embedded:<name>``."""

    forecast: str = Field("embedded:sw-us-july", min_length=1, description="what agents observe")
    truth: str = Field("embedded:sw-us-july-truth", min_length=1, description="what moves them")
    truth_grid_km: float = Field(0.25, gt=0.0, le=2.0, description="altitude spacing the truth is resampled to")


MATE_SIZE = {"paper": 5, "waypoint": 6}  # values per teammate in the flat observation of each kind


def own_size(levels: int, kind: str = "paper") -> int:
    """A balloon's own features and wind column: 6 + 3 levels (paper), 9 + 4 levels (waypoint)."""
    return 9 + 4 * levels if kind == "waypoint" else 6 + 3 * levels


class Observation(_Section):
    """What each balloon observes (`rlhab.observe`): the paper's layout, or its own Lloyd waypoint."""

    levels: int = Field(37, ge=2, le=200, description="wind-column altitudes, evenly spanning the band")
    wind_speed_scale_mps: float = Field(30.0, gt=0.0, description="speed that normalises to 1 (clipped)")
    kind: Literal["paper", "waypoint"] = Field(
        "paper", description="paper: winds relative to the centre; waypoint: each balloon's own Lloyd waypoint (as greedy's), signed wind angles to it, winds (u, v), teammates relative to it"
    )

    @model_serializer(mode="wrap")
    def _paper_kind(self, handler):
        """The paper's kind writes only the 0.1.0 keys, so its profile.yaml stays byte-identical."""
        data = handler(self)
        if data.get("kind") == "paper":
            data.pop("kind")
        return data


class Reward(_Section):
    """The team reward: which one (`rlhab.rewards.REWARDS`) and its weights."""

    kind: named(REWARDS) = Field("paper", description="name of the reward in rlhab.rewards: paper (eqs. 5-8) or coverage (in-region share + the share of the circle the footprints cover)")
    coverage_weight: float = Field(10.0, ge=0.0, description="weight of N_in / N")
    dispersion_weight: float = Field(3.0, ge=0.0, description="weight of the spreading term: R_disp (paper) or the covered share (coverage)")
    no_fly_weight: float = Field(0.0, ge=0.0, description="penalty per unit share of balloons inside a no-fly zone")

    @model_serializer(mode="wrap")
    def _no_penalty(self, handler):
        """Without a no-fly penalty the section writes only its 0.1.0 keys (byte-identical profile.yaml)."""
        data = handler(self)
        if data.get("no_fly_weight") == 0.0:
            data.pop("no_fly_weight")
        return data


class Dynamics(_Section):
    """SHAB-V vertical-rate distributions per action: [mean, std] in m/s (docs/simulator.md, 'The task')."""

    descend_mps: tuple[float, float] = (-2.80, 0.30)
    maintain_mps: tuple[float, float] = (0.00, 1.25)
    ascend_mps: tuple[float, float] = (1.80, 0.14)

    @field_validator("descend_mps", "maintain_mps", "ascend_mps")
    @classmethod
    def _std(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[1] < 0 or abs(v[0]) > 50:
            raise ValueError("must be [mean, std] with |mean| <= 50 m/s and std >= 0")
        return v


class LookaheadSection(_Section):
    """The receding-horizon planner (`rlhab.controllers.lookahead`); defaults chosen by measurement (CHANGELOG)."""

    horizon_h: float = Field(4.0, gt=0.0, le=48.0, description="hours each plan looks ahead")
    replan_interval_steps: int = Field(120, ge=1, le=10_000, description="steps between plans")
    segments: int = Field(3, ge=1, le=4, description="target altitudes a plan holds in turn, each for horizon / segments")
    altitudes: int = Field(6, ge=2, le=64, description="target altitudes per segment, evenly spaced over the band (plans: altitudes ** segments + 3)")
    plan_step_s: float = Field(600.0, gt=0.0, le=3600.0, description="time step of the planning model")
    objective: Literal["waypoint", "team"] = "waypoint"
    # the hybrid (`rlhab.controllers.value`); at their defaults they are not written, so profile.yaml stays as it was
    value: str = Field("none", min_length=1, description="none, or a `rlhab train` run folder (QMIX or VDN) whose learned team value at each plan's end is added to its score")
    value_weight: float = Field(1.0, ge=0.0, le=1e6, description="weight of the learned value (per-step reward units, as the score's per-step average)")

    @field_validator("value_weight")
    @classmethod
    def _weighted(cls, v: float, info: ValidationInfo) -> float:
        if v != cls.model_fields["value_weight"].default and info.data.get("value", "none") == "none":
            raise ValueError("needs baseline.lookahead.value (a `rlhab train` run folder): with value none there is no value to weigh")
        return v

    @model_serializer(mode="wrap")
    def _no_value(self, handler):
        """The value keys are written only where they differ from their defaults (byte-identical profile.yaml)."""
        data = handler(self)
        for key in ("value", "value_weight"):
            if key in data and data[key] == type(self).model_fields[key].default:
                data.pop(key)
        return data

    def valued(self) -> bool:
        """Whether plans are scored with a learned value (`value` names a run folder)."""
        return self.value != "none"

    @model_validator(mode="after")
    def _size(self) -> "LookaheadSection":
        if self.altitudes**self.segments > 4096:
            raise ValueError(
                f"altitudes ** segments = {self.altitudes**self.segments} plans per balloon is too many (at most 4096)"
            )
        steps = self.horizon_h * 3600.0 / self.plan_step_s  # a float: 1e-300 s gives inf, not an overflow
        if not steps < MAX_PLAN_STEPS + 0.5:
            count = f"{steps:,.0f}" if steps < 1e12 else f"{steps:.3g}"
            raise ValueError(
                f"baseline.lookahead.plan_step_s = {self.plan_step_s:g} is not allowed: horizon_h / plan_step_s = {count} "
                f"planning steps per plan, at most {MAX_PLAN_STEPS:,} (for horizon_h {self.horizon_h:g}: plan_step_s of at least "
                f"{self.horizon_h * 3600.0 / MAX_PLAN_STEPS:.3g} s)"
            )
        return self

    def plan_steps(self) -> int:
        """Planning steps of one plan: horizon / plan step, at least 1 (at most MAX_PLAN_STEPS)."""
        return max(1, round(self.horizon_h * 3600.0 / self.plan_step_s))


class BaselineSection(_Section):
    """Voronoi/Lloyd waypoints + greedy forecast-only altitude control."""

    controller: named(CONTROLLER_KINDS, lambda c: c.from_profile) = Field("greedy", description="what flies the waypoints: greedy heading or the lookahead planner")
    lookahead: LookaheadSection = LookaheadSection()
    lloyd_iterations: int = Field(20, ge=0, le=1000)
    reassign_interval_steps: int = Field(10, ge=1, le=1_000_000, description="steps between waypoint re-assignments")
    hysteresis_deg: float = Field(15.0, ge=0.0, le=180.0, description="a new target altitude must head this much better")
    altitude_tolerance_km: float = Field(0.15, ge=0.0, le=MAX_ALTITUDE_KM, description="maintain when this close to the target altitude")

    @model_validator(mode="after")
    def _value_plans(self) -> "BaselineSection":
        if self.lookahead.valued() and self.controller != "lookahead":
            raise ValueError(f"baseline.lookahead.value needs baseline.controller lookahead (controller {self.controller} makes no plans to score)")
        return self


class Profile(_Section):
    """A whole mission: team, region, episode, winds, observation, reward, controllers."""

    agents: int = Field(6, ge=1, le=MAX_AGENTS)
    seed: Seed = 0
    region: Region = Region()
    episode: Episode = Episode()
    winds: WindsSection = WindsSection()
    observation: Observation = Observation()
    reward: Reward = Reward()
    dynamics: Dynamics = Dynamics()
    baseline: BaselineSection = BaselineSection()
    qmix: QMIXSection = QMIXSection()
    name: str = Field("custom", description="where the profile came from (filled in by the loader)")

    @model_validator(mode="after")
    def _sensor(self) -> "Profile":
        r = self.region
        if r.sensor_radius_km > 2 * r.coverage_radius_km:
            raise ValueError(
                f"region.sensor_radius_km = {r.sensor_radius_km:g} is not allowed: must be at most twice "
                f"region.coverage_radius_km ({2 * r.coverage_radius_km:g} km)"
            )
        return self

    @model_validator(mode="after")
    def _demonstrations(self) -> "Profile":
        q, rows = self.qmix, self.qmix.demonstration_rows(self.episode.steps)
        if rows and rows >= q.buffer_size:
            raise ValueError(
                f"qmix.demonstration_episodes = {q.demonstration_episodes} is not allowed: its {rows:,} transitions "
                f"({self.episode.steps // q.decision_interval_steps} decisions an episode) must leave room in qmix.buffer_size "
                f"({q.buffer_size:,}): at most {(q.buffer_size - 1) // max(self.episode.steps // q.decision_interval_steps, 1):,} episodes"
            )
        if q.dagger_rounds and q.clone_rows(self.episode.steps) > q.buffer_size:
            raise ValueError(
                f"qmix.dagger_rounds = {q.dagger_rounds} is not allowed: with the demonstrations, its rounds label "
                f"{q.clone_rows(self.episode.steps):,} decisions, and the cloning set holds at most qmix.buffer_size ({q.buffer_size:,}): "
                f"at most {q.buffer_size // max(rows, 1) - 1} rounds of {q.demonstration_episodes} episodes"
            )
        key = CONTROLLER_KINDS[q.demonstrations].replan_key if q.demonstrates() else None
        interval = (key, self.value(key)) if key else None
        if interval and interval[1] % q.decision_interval_steps:
            raise ValueError(
                f"qmix.demonstrations {q.demonstrations} is not allowed with {interval[0]} = {interval[1]}: the controller is asked at "
                f"each decision's first step, so {interval[0]} must be a multiple of qmix.decision_interval_steps ({q.decision_interval_steps})"
            )
        return self

    @model_validator(mode="after")
    def _region(self) -> "Profile":
        self.region.check()
        if REWARDS[self.reward.kind].circle_only and (self.region.shape != "circle" or self.region.no_fly):
            # e.g. coverage: its footprint share is measured on the circle (rlhab.rewards.footprint_share)
            others = REWARDS.either(lambda r: not r.circle_only)
            raise ValueError(f"reward.kind {self.reward.kind} measures the footprints' share of a circle: use region.shape circle without no_fly zones, or reward.kind {others}")
        return self

    def value(self, key: str) -> Any:
        """The setting a dotted key names (``baseline.lookahead.replan_interval_steps``)."""
        node: Any = self
        for part in key.split("."):
            node = getattr(node, part)
        return node

    # ---- derived sizes (methods, never stored) --------------------------------------------
    def obs_size(self) -> int:
        """paper: 6 own + 3 per wind level + 5 per teammate (Table I; the constant goal is dropped);
        waypoint: 9 own + 4 per wind level + 6 per teammate (`rlhab.observe`)."""
        obs = self.observation
        return own_size(obs.levels, obs.kind) + MATE_SIZE[obs.kind] * (self.agents - 1)

    def state_size(self) -> int:
        """N * (own + wind column, as the observation's) + goal (2) + coverage ratio + separation score."""
        return self.agents * own_size(self.observation.levels, self.observation.kind) + 4

    def target_separation_km(self) -> float:
        """d_target = R / sqrt(N) (a polygon: sqrt(area / (pi N))), the reward's separation scale."""
        return build_region(self.region).dispersion_target_km(self.agents)

    def episode_duration_s(self) -> float:
        return self.episode.steps * self.episode.dt_s

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


# ---------------------------------------------------------------------------------------------

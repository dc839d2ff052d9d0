"""Mission profiles: typed, frozen, validated; one source of defaults.

A profile is YAML whose keys mirror the models below. `load_profile` is the only way in: it
finds bundled profiles by name (``six_agents.yaml``) or takes a path, applies dotted overrides
(``--set episode.steps=100`` on the CLI, ``overrides={"episode.steps": 100}`` in Python) and
validates everything, so a bad profile fails with one line naming the key, the value and what
is allowed. Derived sizes (observation length, target separation) are methods, never written
back into the profile.
"""

from __future__ import annotations

import copy
import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping, get_args

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator

from rlhab.errors import ProfileError
from rlhab.rewards import REWARDS


DEFAULT_PROFILE = "six_agents.yaml"
Seed = Annotated[int, Field(ge=0, le=2**63 - 1, description="seeds episodes (and a run's networks and draws)")]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_numbers(cls, v: Any, info: ValidationInfo) -> Any:
        """YAML reads yes/no/true as booleans, which pydantic would quietly take as 1 and 0."""
        ann = cls.model_fields[info.field_name].annotation
        if ann is not bool and bool not in get_args(ann):
            items = v if isinstance(v, (list, tuple)) else [v]
            if any(isinstance(x, bool) for x in items):
                raise ValueError("true/false (YAML also reads yes/no/on/off so) is not allowed here")
        return v


class Region(_Section):
    """The coverage circle, centred on the team goal."""

    name: str = Field("sw-us", description="named region (data box for fetch-era5 / synthetic winds)")
    center_lat: float = Field(35.0, ge=-89.0, le=89.0, description="degrees north")
    center_lon: float = Field(-106.6, ge=-180.0, le=360.0, description="degrees east")
    coverage_radius_km: float = Field(150.0, gt=0.0, le=2000.0)
    sensor_radius_km: float = Field(50.0, gt=0.0, le=2000.0)


class Episode(_Section):
    steps: int = Field(2880, ge=1, le=1_000_000, description="steps per episode (truncation)")
    dt_s: float = Field(60.0, gt=0.0, le=3600.0, description="seconds per step")
    altitude_km: tuple[float, float] = Field((15.0, 25.0), description="[min, max] flight band")

    @field_validator("altitude_km")
    @classmethod
    def _band(cls, v: tuple[float, float]) -> tuple[float, float]:
        lo, hi = v
        if not (0.0 <= lo < hi <= 60.0):
            raise ValueError("must be [min, max] with 0 <= min < max <= 60")
        return v


class WindsSection(_Section):
    """Where winds come from: a netCDF path, ``store:<name>``, or ``embedded:<name>``."""

    forecast: str = Field("embedded:sw-us-july", min_length=1, description="what agents observe")
    truth: str = Field("embedded:sw-us-july-truth", min_length=1, description="what moves them")
    truth_grid_km: float = Field(0.25, gt=0.0, le=2.0, description="altitude spacing the truth is resampled to")


class Observation(_Section):
    levels: int = Field(37, ge=2, le=200, description="wind-column altitudes, evenly spanning the band")
    wind_speed_scale_mps: float = Field(30.0, gt=0.0, description="speed that normalises to 1 (clipped)")


class Reward(_Section):
    """The team reward: which one (`rlhab.rewards.REWARDS`) and its weights."""

    kind: str = Field("paper", description="name of the reward in rlhab.rewards: paper (eqs. 5-8) or coverage (in-region share + the share of the circle the footprints cover)")
    coverage_weight: float = Field(10.0, ge=0.0, description="weight of N_in / N")
    dispersion_weight: float = Field(3.0, ge=0.0, description="weight of the spreading term: R_disp (paper) or the covered share (coverage)")

    @field_validator("kind")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in REWARDS:
            raise ValueError(f"unknown reward (allowed: {', '.join(REWARDS)})")
        return v


class Dynamics(_Section):
    """SHAB-V vertical-rate distributions per action: [mean, std] in m/s (paper, NOTES §1)."""

    descend_mps: tuple[float, float] = (-2.80, 0.30)
    maintain_mps: tuple[float, float] = (0.00, 1.25)
    ascend_mps: tuple[float, float] = (1.80, 0.14)

    @field_validator("descend_mps", "maintain_mps", "ascend_mps")
    @classmethod
    def _std(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[1] < 0 or abs(v[0]) > 50:
            raise ValueError("must be [mean, std] with |mean| <= 50 m/s and std >= 0")
        return v


class BaselineSection(_Section):
    """Voronoi/Lloyd waypoints + greedy forecast-only altitude control."""

    lloyd_iterations: int = Field(20, ge=0, le=1000)
    reassign_interval_steps: int = Field(10, ge=1, description="steps between waypoint re-assignments")
    hysteresis_deg: float = Field(15.0, ge=0.0, le=180.0, description="a new target altitude must head this much better")
    altitude_tolerance_km: float = Field(0.15, ge=0.0, description="maintain when this close to the target altitude")


class QMIXSection(_Section):
    """The learner's settings: the one place of their defaults and bounds. A profile's `qmix:`
    section is this; `rlhab.marl.QMIXConfig` is this plus a run's seed and device.

    The defaults are settings that learn within a practical CPU budget; the paper's values are
    noted where they differ (4 x 256 agent layers, lr 1e-6, raw rewards, epsilon decay over 2 M
    steps). decision_interval_steps defaults to 1, every step a decision, as on any PettingZoo
    env; the bundled profiles hold actions 10 steps.
    """

    mixer: Literal["qmix", "vdn", "none"] = "qmix"
    agent_net: Literal["mlp", "set"] = Field("mlp", description="mlp: the paper's network, one team size; set: teammates as a set, any team size (rlhab.marl.set_networks)")
    train_agents: tuple[int, int] | None = Field(None, description="[min, max] team size drawn per training episode (agent_net set only); None: the profile's agents")
    total_steps: int = Field(2_000_000, ge=1, description="environment steps (one step of one episode)")
    lr: float = Field(5e-4, gt=0.0, le=1.0, description="paper: 1e-6")
    batch_size: int = Field(128, ge=1)
    buffer_size: int = Field(1_000_000, ge=1)
    gamma: float = Field(0.99, ge=0.0, le=1.0, description="discount per decision")
    decision_interval_steps: int = Field(1, ge=1, le=1000, description="steps an action is held (the bundled profiles: 10, like the baseline's reassign interval)")
    epsilon_start: float = Field(1.0, ge=0.0, le=1.0)
    epsilon_end: float = Field(0.05, ge=0.0, le=1.0)
    epsilon_decay_steps: int = Field(500_000, ge=1, description="paper: 2 M")
    target_update_interval: int = Field(200, ge=1, description="updates between hard target copies")
    tau: float = Field(0.0, ge=0.0, le=1.0, description="soft target update rate per update; 0 = hard copies")
    hidden_sizes: tuple[int, ...] = Field((128, 128), min_length=1, description="paper: [256, 256, 256, 256]")
    mixer_embed_dim: int = Field(64, ge=1)
    num_envs: int = Field(64, ge=1, description="episodes simulated in parallel")
    updates_per_env_step: float = Field(0.025, gt=0.0, le=64.0, description="gradient updates per environment step (one step of one episode), whatever num_envs is")
    grad_clip: float = Field(10.0, gt=0.0)
    learning_starts: int = Field(10_000, ge=0)
    reward_scale: float = Field(0.01, gt=0.0, description="rewards are multiplied by this in the TD target (paper: 1)")
    eval_interval_steps: int = Field(100_000, ge=1)
    eval_episodes: int = Field(16, ge=1)
    checkpoint_interval_steps: int = Field(100_000, ge=1)
    log_interval_steps: int = Field(10_000, ge=1, description="environment steps between metrics.csv rows")

    @field_validator("hidden_sizes")
    @classmethod
    def _hidden(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if any(h < 1 for h in v):
            raise ValueError("must be a list of positive layer widths")
        return v

    @field_validator("train_agents")
    @classmethod
    def _team_range(cls, v: tuple[int, int] | None, info: ValidationInfo) -> tuple[int, int] | None:
        if v is not None and not (1 <= v[0] <= v[1] <= 64):
            raise ValueError("must be [min, max] team sizes with 1 <= min <= max <= 64")
        if v is not None and info.data.get("agent_net") != "set":
            raise ValueError("needs qmix.agent_net set (an mlp network flies one team size)")
        return v


class Profile(_Section):
    """A whole mission: team, region, episode, winds, observation, reward, controllers."""

    agents: int = Field(6, ge=1, le=64)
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

    # ---- derived sizes (methods, never stored) --------------------------------------------
    def obs_size(self) -> int:
        """6 own + 3 per wind level + 5 per teammate (paper, Table I; the constant goal is dropped)."""
        return 6 + 3 * self.observation.levels + 5 * (self.agents - 1)

    def state_size(self) -> int:
        """N * (6 + 3 * levels) + goal (2) + coverage ratio + separation score."""
        return self.agents * (6 + 3 * self.observation.levels) + 4

    def target_separation_km(self) -> float:
        """d_target = R / sqrt(N), the reward's separation scale."""
        return self.region.coverage_radius_km / math.sqrt(self.agents)

    def episode_duration_s(self) -> float:
        return self.episode.steps * self.episode.dt_s

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


# ---------------------------------------------------------------------------------------------
def bundled_profiles() -> list[str]:
    """Names of the profiles shipped with rlhab."""
    return sorted(p.name for p in resources.files("rlhab").joinpath("profiles").iterdir() if p.name.endswith(".yaml"))


def _resolve(name_or_path: str | Path) -> tuple[str, str]:
    """(display name, YAML text) of a bundled profile or a file."""
    text_name = str(name_or_path)
    path = Path(text_name).expanduser()
    if path.is_file():
        try:
            return text_name, path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise ProfileError(f"profile {text_name}: cannot be read ({err})") from None
    candidates = [text_name] if text_name.endswith((".yaml", ".yml")) else [text_name + ".yaml"]
    if "/" not in text_name and "\\" not in text_name:
        for cand in candidates:
            res = resources.files("rlhab").joinpath("profiles").joinpath(cand)
            if res.is_file():
                return cand, res.read_text(encoding="utf-8")
    raise ProfileError(
        f"profile {text_name}: no such file and no bundled profile of that name "
        f"(bundled: {', '.join(bundled_profiles())})"
    )


def parse_override(item: str) -> tuple[str, Any]:
    """'key.sub=value' -> ('key.sub', value), the value read as a YAML scalar or list."""
    if "=" not in item:
        raise ProfileError(f"override {item}: expected key=value (e.g. episode.steps=100)", param="override")
    key, _, raw = item.partition("=")
    key = key.strip()
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return key, value


def _apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any], source: str) -> dict[str, Any]:
    data = copy.deepcopy(data)
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        if not all(parts):
            raise ProfileError(f"profile {source}: override key {dotted!r} is empty or has an empty part (e.g. episode.steps)")
        node = data
        for depth, part in enumerate(parts[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                where = ".".join(parts[: depth + 1])
                raise ProfileError(f"profile {source}: override {dotted}: {where} is not a section")
            node = child
        node[parts[-1]] = value
    return data


def _field(keys: list[str]):
    """(section model holding keys[-1], its FieldInfo or None), or (None, None) off the schema."""
    model: type[BaseModel] = Profile
    for k in keys[:-1]:
        info = model.model_fields.get(k)
        if info is None or not (isinstance(info.annotation, type) and issubclass(info.annotation, BaseModel)):
            return None, None
        model = info.annotation
    return model, model.model_fields.get(keys[-1]) if keys else None


def _describe(err: ValidationError, data: Mapping[str, Any], source: str) -> str:
    first = err.errors()[0]
    keys = [str(p) for p in first["loc"] if not isinstance(p, int)]
    loc = ".".join(keys)
    msg = first["msg"].removeprefix("Value error, ")
    if not keys:  # a whole-profile check: its message names the keys itself
        return f"profile {source}: {msg}"
    section, info = _field(keys)
    if first["type"] == "extra_forbidden":
        allowed = [k for k in section.model_fields if k != "name"] if section else []
        where = ".".join(keys[:-1]) or "the top level"
        hint = f"allowed in {where}: {', '.join(allowed)}" if allowed else "see rlhab/profile.py for the allowed keys"
        return f"profile {source}: unknown key {loc} ({hint})"
    # the whole value the user wrote (pydantic reports only the bad item of a list)
    value: Any = data
    for k in keys:
        value = value.get(k) if isinstance(value, Mapping) else None
    if first["type"] == "missing":
        if value is None:
            return f"profile {source}: {loc} is required"
        msg = "too few items"
    if len(first["loc"]) > len(keys) and info is not None and info.description:
        msg += f" (expected {info.description})"
    return f"profile {source}: {loc} = {value!r} is not allowed: {msg}"


def profile_from_dict(data: Mapping[str, Any], source: str = "custom") -> Profile:
    """Validate a dict (as read from YAML) into a Profile, or raise ProfileError."""
    if not isinstance(data, Mapping):
        raise ProfileError(f"profile {source}: expected a mapping of keys at the top level, got {type(data).__name__}")
    data = dict(data)
    data.setdefault("name", source)
    try:
        return Profile.model_validate(data)
    except ValidationError as err:
        raise ProfileError(_describe(err, data, source)) from None


def load_profile(name_or_path: str | Path | Profile | None = None, overrides: Mapping[str, Any] | None = None) -> Profile:
    """Find, parse, override and validate a profile (None: `DEFAULT_PROFILE`)."""
    if name_or_path is None:
        name_or_path = DEFAULT_PROFILE
    if isinstance(name_or_path, Profile):
        if not overrides:
            return name_or_path
        return profile_from_dict(_apply_overrides(name_or_path.to_dict(), overrides, name_or_path.name), name_or_path.name)
    source, text = _resolve(name_or_path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ProfileError(f"profile {source}: not valid YAML{where}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ProfileError(f"profile {source}: expected a mapping of keys at the top level, got {type(data).__name__}")
    data.pop("name", None)
    if overrides:
        data = _apply_overrides(data, overrides, source)
    return profile_from_dict(data, source)

"""Mission profiles: typed, frozen, validated; one source of defaults (the commands' too: limits.py).

A profile is YAML whose keys mirror the models below. `load_profile` is the only way in: it
finds bundled profiles by name (``six_agents.yaml``) or takes a path, applies dotted overrides
(``--set episode.steps=100`` on the CLI, ``overrides={"episode.steps": 100}`` in Python) and
validates everything, so a bad profile fails with one line naming the key, the value and what
is allowed. Derived sizes (observation length, target separation) are methods, never written
back into the profile.
"""

from rlhab.profile.limits import (
    DEFAULT_BATCH, DEFAULT_EPISODES, DEFAULT_GRID_KM, DEFAULT_PROFILE, MAX_AGENTS, MAX_ALTITUDE_KM, MAX_BATCH, MAX_EPISODES,
    MAX_LAYER_WIDTH, MAX_PROFILE_BYTES, MAX_REGION_KM, MAX_YAML_DEPTH, MAX_YAML_NODES, SEED_MAX, STEPS_MAX, Seed, check_int,
    check_seed,
)
from rlhab.profile.loader import bundled_profiles, load_profile, parse_override, profile_from_dict, read_yaml
from rlhab.profile.sections import (
    BaselineSection, Dynamics, Episode, LookaheadSection, Observation, Profile, QMIXSection, Region, Reward, WindsSection,
)

__all__ = [
    "DEFAULT_BATCH", "DEFAULT_EPISODES", "DEFAULT_GRID_KM", "DEFAULT_PROFILE", "MAX_AGENTS", "MAX_ALTITUDE_KM", "MAX_REGION_KM",
    "MAX_BATCH", "MAX_EPISODES", "MAX_LAYER_WIDTH", "MAX_PROFILE_BYTES", "MAX_YAML_DEPTH", "MAX_YAML_NODES",
    "SEED_MAX", "STEPS_MAX", "BaselineSection", "Dynamics", "Episode", "LookaheadSection", "Observation", "Profile",
    "QMIXSection", "Region", "Reward", "Seed", "WindsSection", "bundled_profiles", "check_int", "check_seed", "load_profile",
    "parse_override", "profile_from_dict", "read_yaml",
]

"""rlhab as a BenchMARL task: the native batched env (`rlhab.integrations.torchrl`) handed to
BenchMARL's `Experiment`, so MAPPO, IPPO, MASAC, QMIX, VDN, IQL ... run on it unchanged.

    task = RlhabTask.SIX_AGENTS.get_task()           # a bundled profile
    task = RlhabTask.from_profile("my_mission.yaml") # any profile by path (or a Profile)
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), ...).run()

The task returns the env's specs unbatched (BenchMARL adds its own batch), ``max_steps`` (the
decisions in an episode), ``group_map`` ({"agents": balloon_0 ..}) and ``state_spec`` (the global
state, for QMIX's mixer and MAPPO's critic). Its config: ``profile`` (name or path), ``overrides``
(dotted profile keys), ``decision_interval_steps`` (default: the profile's
``qmix.decision_interval_steps``) and ``reward_scale`` (default: ``qmix.reward_scale``).

Episodes: BenchMARL hands its evaluation env and its training env the same seed S. The task gives
the first env BenchMARL builds (BenchMARL 1.5's `_setup_task` builds the evaluation env first)
episodes of EVAL_SEED_OFFSET + S and every later one TRAIN_SEED_OFFSET + S, the seeds
`rlhab train`'s QMIX uses; `rlhab baseline --seed S` flies seed S itself. The three sets are apart.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Callable

try:
    from benchmarl.environments.common import Task, TaskClass
    from torchrl.data import Composite
except ImportError as err:  # one line naming the extra
    raise ImportError(f"rlhab.integrations.benchmarl needs benchmarl: pip install 'rlhab[benchmarl]' ({err})") from None

from rlhab.integrations.torchrl import GROUP, RlhabTorchEnv, make_env
from rlhab.marl.vec import EVAL_SEED_OFFSET, TRAIN_SEED_OFFSET
from rlhab.profile import Profile, load_profile
from rlhab.winds import load_winds

BUNDLED = {"SIX_AGENTS": "six_agents.yaml", "FOUR_AGENTS": "four_agents.yaml", "ELEVEN_AGENTS": "eleven_agents.yaml",
           "NEW_MEXICO": "new_mexico.yaml"}  # fmt: skip


class RlhabTaskClass(TaskClass):
    """One rlhab mission profile as a BenchMARL task (discrete actions only)."""

    def __init__(self, name: str, config: dict | None):
        super().__init__(name, task_config(config or {}))
        self._profile: Profile | None = None
        self._winds = None
        self.env_seeds: list[int] = []  # the episode seed of every env built, in order (evaluation first)
        self.train_first_round = 0  # a resumed training's: rounds of E episodes its training envs already flew

    def __getstate__(self) -> dict:
        """What BenchMARL pickles into its config.pkl: the config, not the loaded winds."""
        return {**self.__dict__, "_winds": None, "_profile": None}

    @property
    def profile(self) -> Profile:
        if self._profile is None:
            self._profile = load_profile(self.config["profile"], self.config["overrides"] or None)
        return self._profile

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device) -> Callable[[], RlhabTorchEnv]:
        if continuous_actions:
            raise ValueError("rlhab's balloons have discrete actions (descend, maintain, ascend): pick an algorithm for discrete actions")
        offset = EVAL_SEED_OFFSET if not self.env_seeds else TRAIN_SEED_OFFSET
        first = 0 if not self.env_seeds else self.train_first_round  # evaluation: the same held-out episodes always
        self.env_seeds.append(offset + int(seed or 0))
        if self._winds is None:
            self._winds = load_winds(self.profile)
        profile, winds, cfg = self.profile, self._winds, copy.deepcopy(self.config)
        return lambda: make_env(profile, num_envs, int(seed or 0), device=device, winds=winds, reward_scale=cfg["reward_scale"],
                                seed_offset=offset, decision_steps=cfg["decision_interval_steps"], first_round=first)  # fmt: skip

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:
        return self.profile.episode.steps // self.config["decision_interval_steps"]

    def group_map(self, env) -> dict[str, list[str]]:
        return {GROUP: [f"balloon_{i}" for i in range(self.profile.agents)]}

    def observation_spec(self, env) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        del spec[(GROUP, "info")]
        del spec["state"]
        return spec

    def info_spec(self, env) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        del spec[(GROUP, "observation")]
        del spec["state"]
        return spec

    def state_spec(self, env) -> Composite:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env):
        return None

    @staticmethod
    def env_name() -> str:
        return "rlhab"


def task_config(config: dict) -> dict:
    """The task's config with its defaults filled in from the profile (unknown keys refused)."""
    allowed = ("profile", "overrides", "decision_interval_steps", "reward_scale")
    unknown = sorted(set(config) - set(allowed))
    if unknown:
        raise ValueError(f"rlhab task config: unknown key {unknown[0]!r} (allowed: {', '.join(allowed)})")
    profile = config.get("profile", "six_agents.yaml")
    prof = load_profile(profile, config.get("overrides") or None)
    return {
        "profile": profile if isinstance(profile, (str, Profile)) else str(profile),
        "overrides": dict(config.get("overrides") or {}),
        "decision_interval_steps": int(config.get("decision_interval_steps", prof.qmix.decision_interval_steps)),
        "reward_scale": float(config.get("reward_scale", prof.qmix.reward_scale)),
    }


class RlhabTask(Task):
    """The bundled profiles as BenchMARL tasks; `RlhabTask.from_profile(path)` for any other."""

    SIX_AGENTS = None
    FOUR_AGENTS = None
    ELEVEN_AGENTS = None
    NEW_MEXICO = None

    @staticmethod
    def associated_class():
        return RlhabTaskClass

    def get_from_yaml(self, path: str | None = None) -> RlhabTaskClass:
        """The member's profile with its own defaults (BenchMARL keeps no yaml for rlhab)."""
        return self.get_task({"profile": BUNDLED[self.name]})

    def get_task(self, config: dict | None = None) -> RlhabTaskClass:
        return RlhabTaskClass(self.name, {"profile": BUNDLED[self.name], **(config or {})})

    @staticmethod
    def from_profile(profile: str | Path | Profile, **config) -> RlhabTaskClass:
        """Any profile (bundled name, path or Profile) as a task; `config` as the task's."""
        prof = profile if isinstance(profile, Profile) else load_profile(str(profile))
        return RlhabTaskClass(Path(prof.name).stem.upper(), {"profile": prof, **config})

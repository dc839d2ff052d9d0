"""rlhab: multi-agent area coverage with altitude-controlled high-altitude balloons."""

from rlhab.env import CoverageEnv
from rlhab.profile import DEFAULT_PROFILE
from rlhab.version import __version__

__all__ = ["CoverageEnv", "__version__", "parallel_env"]


def parallel_env(profile=DEFAULT_PROFILE, render_mode=None, overrides=None, **kwargs):
    """The PettingZoo ParallelEnv for a mission profile (see `rlhab.env`)."""
    return CoverageEnv(profile=profile, render_mode=render_mode, overrides=overrides, **kwargs)

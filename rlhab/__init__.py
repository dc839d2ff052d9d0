"""rlhab: multi-agent area coverage with altitude-controlled high-altitude balloons."""

__version__ = "0.1.0"


def parallel_env(profile="six_agents.yaml", render_mode=None, overrides=None, **kwargs):
    """The PettingZoo ParallelEnv for a mission profile (see `rlhab.env`)."""
    from rlhab.env import CoverageEnv

    return CoverageEnv(profile=profile, render_mode=render_mode, overrides=overrides, **kwargs)

"""Shared fixtures: one session-wide store holding the embedded default winds.

Generating the embedded pair takes ~2 s and loading it ~3 s, so tests share one store
(`embedded_home`) and one loaded six-agent wind pair (`winds6`), which every job takes as
``winds=`` and `shared_winds` hands to the jobs the CLI and sweeps run. Tests that write into a
store use their own tmp_path instead.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def embedded_store_root(tmp_path_factory):
    from rlhab.winds.build.embedded import ensure_embedded
    from rlhab.store import Store

    root = tmp_path_factory.mktemp("rlhab_home")
    store = Store(root)
    ensure_embedded("sw-us-july", store)
    return root


@pytest.fixture()
def embedded_home(embedded_store_root, monkeypatch):
    """RLHAB_HOME pointing at the session store that already holds the embedded winds."""
    monkeypatch.setenv("RLHAB_HOME", str(embedded_store_root))
    return embedded_store_root


@pytest.fixture(scope="session")
def winds6(embedded_store_root):
    """The embedded forecast/truth pair loaded for six_agents.yaml (observation levels: 37)."""
    from rlhab.profile import load_profile
    from rlhab.store import Store
    from rlhab.winds import load_winds

    return load_winds(load_profile("six_agents.yaml"), Store(embedded_store_root))


# every module that loads a job's winds (the BenchMARL ones only where a test imported them)
WIND_LOADERS = ("rlhab.jobs.baseline", "rlhab.jobs.evaluate", "rlhab.jobs.qmix_run")
EXTRA_WIND_LOADERS = ("rlhab.integrations.benchmarl", "rlhab.integrations.benchmarl_run")


@pytest.fixture()
def job_winds(winds6, monkeypatch):
    """Every job, called by the CLI or a sweep, flies the session's loaded six-agent winds instead
    of loading its profile's (a test calling a job itself passes ``winds=winds6``)."""
    import importlib
    import sys

    mods = [importlib.import_module(m) for m in WIND_LOADERS] + [sys.modules[m] for m in EXTRA_WIND_LOADERS if m in sys.modules]
    for mod in mods:
        monkeypatch.setattr(mod, "load_winds", lambda profile, store=None: winds6)
    return winds6


@pytest.fixture()
def shared_winds(embedded_home, job_winds):
    """`job_winds` with RLHAB_HOME at the session's store of embedded winds."""
    return job_winds

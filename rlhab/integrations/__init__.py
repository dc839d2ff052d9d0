"""Adaptors to other RL frameworks; each needs its own extra (``pip install 'rlhab[benchmarl]'``)
and is imported by name, never by ``import rlhab``, so rlhab runs without them."""

from rlhab.choices import ALGORITHMS

# `rlhab train --algorithm`: BenchMARL's algorithms for discrete actions (`rlhab.integrations.benchmarl_run`),
# the registry's names other than rlhab's own
BENCHMARL_ALGORITHMS = tuple(ALGORITHMS.names(lambda a: not a.native))

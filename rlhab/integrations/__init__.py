"""Adaptors to other RL frameworks; each needs its own extra (``pip install 'rlhab[benchmarl]'``)
and is imported by name, never by ``import rlhab``, so rlhab runs without them."""

# `rlhab train --algorithm`: BenchMARL's algorithms for discrete actions (`rlhab.integrations.benchmarl_run`);
# named here so the CLI refuses an unknown one without importing benchmarl
BENCHMARL_ALGORITHMS = ("mappo", "ippo", "masac", "isac", "qmix-benchmarl", "vdn-benchmarl", "iql-benchmarl")

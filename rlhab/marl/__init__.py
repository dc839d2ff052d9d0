"""Multi-agent RL: QMIX, VDN and independent Q-learning with a shared agent network.

    from rlhab.marl import QMIXConfig, train_qmix
    policy = train_qmix(env_fn, QMIXConfig(total_steps=50_000))
    actions = policy.act(observations)        # one dict in, one dict out, greedy

`rlhab.marl.qmix` is the algorithm in one file, `rlhab.marl.generic` its entry point for any
PettingZoo env; the jobs (`rlhab.jobs`, what `rlhab train` and `rlhab evaluate` call) train and
evaluate on rlhab's own batched simulator.
"""

from rlhab.marl.generic import train_qmix
from rlhab.marl.policy import QMIXPolicy, load_policy
from rlhab.marl.qmix import QMIXConfig, train

__all__ = ["QMIXConfig", "QMIXPolicy", "load_policy", "train", "train_qmix"]

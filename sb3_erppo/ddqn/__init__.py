"""Double DQN (van Hasselt et al. 2016), the paper's discrete baseline, as a subclass of SB3's DQN."""

from sb3_erppo.ddqn.ddqn import DoubleDQN

__all__ = ["DoubleDQN"]

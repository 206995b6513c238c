"""Baselines the method is compared with (the paper's Table I): batch RL on images and
on true positions. The inverse-only baseline is a method of :mod:`vpa.act`.

    vpa.baselines.batch_rl   DQN-style batch RL over recorded transitions
"""

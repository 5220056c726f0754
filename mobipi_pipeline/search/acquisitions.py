"""The names of BO's batch acquisitions (``bayes_opt_search(acquisition=...)``), importable without torch (the
profiles check theirs when they are built):

- ``qucb``: BoTorch's MC batch UCB (q = the batch) from a cache of the GP (``search/cached_qucb.py``), optimised
  by L-BFGS-B from 4 restarts chosen among 256 raw samples.
- ``greedy_ucb``: UCB ranked over sampled candidates, the batch built one pose at a time with the kriging
  believer (``search/greedy_ucb.py``), as the official code's optimiser builds its batches.
"""

ACQUISITIONS = ("qucb", "greedy_ucb")

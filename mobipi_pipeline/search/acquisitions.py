"""The names of BO's batch acquisitions (``bayes_opt_search(acquisition=...)``) and of its refinements,
importable without torch (the profiles check theirs when they are built):

- ``qucb``: BoTorch's MC batch UCB (q = the batch) from a cache of the GP (``search/cached_qucb.py``), optimised
  by L-BFGS-B from 4 restarts chosen among 256 raw samples.
- ``greedy_ucb``: UCB ranked over sampled candidates, the batch built one pose at a time with the kriging
  believer (``search/greedy_ucb.py``), as the official code's optimiser builds its batches.
"""

ACQUISITIONS = ("qucb", "greedy_ucb")

# the local refinement after BO (``bayes_opt_search(refine_method=...)``):
# - ``compass``: compass search with pattern moves from the best distinct modes (``bayes_opt._Compass``);
# - ``trust_region``: a trust region around the incumbent with its own GP, refitted each round on the nearby
#   observations, its poses picked by greedy UCB (``search/trust_region.py``).
REFINEMENTS = ("compass", "trust_region")

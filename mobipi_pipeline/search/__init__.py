"""Base-pose search over K(p): Bayesian optimisation (BoTorch, qUCB) and a random-search comparison."""

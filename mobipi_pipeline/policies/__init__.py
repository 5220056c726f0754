"""Image-based manipulation policies (BeT and Diffusion Policy) behind one interface.

Interface (``base.Policy``): ``encode(frames)`` turns observation frames into per-frame features and
``predict(features, generator)`` turns an observation-history of features (B, obs_horizon, D) into an action
chunk (B, action_horizon, 7) in the env's action units. ``runner.PolicyRunner`` wraps a policy for rollouts.
"""

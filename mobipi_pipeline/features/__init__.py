"""Image features for the policy-aware score: DINOv2 weights available offline, dense patch descriptors."""

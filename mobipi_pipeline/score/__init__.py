"""The policy-aware score K(p) = K_id if K_obj and K_col else 0, vectorised over batches of base poses."""

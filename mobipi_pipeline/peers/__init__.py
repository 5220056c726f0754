"""What runs inside a peer library's own environment (robomimic's): the kitchen as that library builds
environments, and the launcher of its trainer. Nothing here is imported by the pipeline itself."""

"""Navigation from a start pose to a chosen base pose: grid planning on the occupancy map, then driving."""

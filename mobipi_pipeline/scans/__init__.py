"""Scene scans: seeded RGB-D + label captures of a kitchen (robot invisible), the nerfstudio-style format and
its reader (also for real scans a user brings), and the labelled point cloud that initialises splats."""

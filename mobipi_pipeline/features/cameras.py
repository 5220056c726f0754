"""The demo observation keys of the two base cameras that feature banks and target masks are built from."""

CAMERA_KEYS = ("agentview_left_image", "agentview_right_image")

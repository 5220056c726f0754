"""Camera names (robosuite-free, so inputs can be validated before the simulator is imported)."""

BASE_CAMERA_NAMES = ("agentview_left", "agentview_right")
EYE_IN_HAND = "robot0_eye_in_hand"
CAMERAS = BASE_CAMERA_NAMES + (EYE_IN_HAND, "topdown")

"""Simulated kitchens: procedural scene specs, MJCF generation, robosuite task environments, start poses."""

import os

# MuJoCo must pick its GL backend before it is imported anywhere; EGL works on the CPU (Mesa) and GPU machines.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"] if os.environ["MUJOCO_GL"] != "glfw" else "")
if not os.environ["PYOPENGL_PLATFORM"]:
    del os.environ["PYOPENGL_PLATFORM"]

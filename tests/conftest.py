"""Shared test helpers."""

import os

# Rendering tests draw off-screen; never open a window or an audio device.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

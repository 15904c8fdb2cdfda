"""Drawing the env with pygame: field, obstacles, the body (rectangle or disc), sensor beams, goal and trail.

pygame is imported only when rendering is asked for; "rgb_array" needs no display.
"""

from __future__ import annotations

import math
import os

import numpy as np

from ugv_gym.geometry import Circle

WINDOW_PX = 600
_COLORS = {
    "background": (250, 250, 247),
    "wall": (40, 40, 40),
    "obstacle": (120, 128, 140),
    "body": (31, 119, 180),
    "body_hit": (214, 39, 40),
    "beam": (255, 127, 14),
    "goal": (214, 39, 40),
    "start": (31, 119, 180),
    "trail": (44, 160, 44),
}


class Renderer:
    """Draws a UGVAvoidEnv; `draw(env)` returns an (H, W, 3) uint8 frame in "rgb_array" mode."""

    def __init__(self, mode: str, fps: int):
        if mode == "rgb_array":
            # Off-screen drawing needs no display server.
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        try:
            import pygame
        except ImportError as err:
            raise ImportError("rendering needs pygame: pip install pygame") from err
        self.pygame = pygame
        self.mode = mode
        self.fps = fps
        # Only the display module: pygame.init() would also open the audio device.
        pygame.display.init()
        self.window = pygame.display.set_mode((WINDOW_PX, WINDOW_PX)) if mode == "human" else None
        self.clock = pygame.time.Clock()

    def draw(self, env) -> np.ndarray | None:
        pg = self.pygame
        layout = env.layout
        scale = (WINDOW_PX - 20) / max(layout.width, layout.height)

        def px(point) -> tuple[int, int]:
            return int(10 + point[0] * scale), int(WINDOW_PX - 10 - point[1] * scale)

        canvas = pg.Surface((WINDOW_PX, WINDOW_PX))
        canvas.fill(_COLORS["background"])
        pg.draw.rect(canvas, _COLORS["wall"], pg.Rect(*px((0, layout.height)), int(layout.width * scale), int(layout.height * scale)), 2)
        for obstacle in layout.obstacles:
            if isinstance(obstacle, Circle):
                pg.draw.circle(canvas, _COLORS["obstacle"], px(obstacle.center), max(1, int(obstacle.radius * scale)))
            else:
                pg.draw.polygon(canvas, _COLORS["obstacle"], [px(v) for v in obstacle.vertices])
        if len(env.trail) > 1:
            pg.draw.lines(canvas, _COLORS["trail"], False, [px(p) for p in env.trail], 2)
        pg.draw.circle(canvas, _COLORS["start"], px((layout.start.x, layout.start.y)), 6, 2)
        goal = px(layout.goal)
        pg.draw.line(canvas, _COLORS["goal"], (goal[0] - 7, goal[1] - 7), (goal[0] + 7, goal[1] + 7), 3)
        pg.draw.line(canvas, _COLORS["goal"], (goal[0] - 7, goal[1] + 7), (goal[0] + 7, goal[1] - 7), 3)
        pose = env.world.pose
        origins, directions = env.sensors.mounts.world_rays(np.array([pose]))
        for origin, direction, distance_m in zip(origins[0], directions[0], env.measurement.distances_cm / 100.0):
            end = (origin[0] + direction[0] * min(distance_m, 1.0), origin[1] + direction[1] * min(distance_m, 1.0))
            pg.draw.line(canvas, _COLORS["beam"], px(origin), px(end), 1)
        color = _COLORS["body_hit"] if env.contacts else _COLORS["body"]
        pg.draw.polygon(canvas, color, [px(c) for c in env.body.outline(pose.x, pose.y, pose.heading)], 2)
        nose = (pose.x + math.cos(pose.heading) * env.body.length_m / 2, pose.y + math.sin(pose.heading) * env.body.length_m / 2)
        pg.draw.line(canvas, color, px((pose.x, pose.y)), px(nose), 2)
        if self.mode == "human":
            self.window.blit(canvas, (0, 0))
            pg.event.pump()
            pg.display.flip()
            self.clock.tick(self.fps)
            return None
        return np.transpose(np.array(pg.surfarray.pixels3d(canvas)), (1, 0, 2))

    def close(self) -> None:
        if self.window is not None:
            self.pygame.display.quit()
        self.pygame.quit()

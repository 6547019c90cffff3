"""Rendering of SMIRLRoundabout-v0: highway-env's viewer with the lanelet map drawn from its bounds.

highway-env draws every lane as stripes between points projected from the view's corner, which for
long curved lanelets gives straight chords across the roundabout (and nothing for lanes far from the
corner); here each lanelet is filled as the polygon between its left and right bounds and the bounds
are drawn as polylines, then highway-env draws the vehicles as usual.
"""
from __future__ import annotations

import numpy as np
import pygame
from highway_env.envs.common.graphics import EnvViewer
from highway_env.road.graphics import RoadGraphics

BACKGROUND = (90, 90, 90)
ROAD = (140, 140, 140)
BOUND = (235, 235, 235)


class MapViewer(EnvViewer):
    def display(self) -> None:
        if not self.enabled:
            return
        surface = self.sim_surface
        surface.move_display_window_to(self.window_position())
        draw_map(self.env.network, surface)
        RoadGraphics.display_road_objects(self.env.road, surface, offscreen=self.offscreen)
        RoadGraphics.display_traffic(self.env.road, surface,
                                     simulation_frequency=self.env.config["simulation_frequency"],
                                     offscreen=self.offscreen)
        if not self.offscreen:
            self.screen.blit(surface, (0, 0))
            pygame.display.flip()


def _polygons(network) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    cached = getattr(network, "_render_polygons", None)
    if cached is None:
        cached = []
        for lid in sorted(network.road_map.lanelets):
            ll = network.road_map.lanelets[lid]
            left, right = np.asarray(ll.left, float), np.asarray(ll.right, float)
            cached.append((np.r_[left, right[::-1]], left, right))
        network._render_polygons = cached
    return cached


def draw_map(network, surface) -> None:
    surface.fill(BACKGROUND)
    origin, scale = np.asarray(surface.origin, float), surface.scaling
    to_pix = lambda p: ((p - origin) * scale).astype(int).tolist()  # noqa: E731
    polys = _polygons(network)
    for poly, _, _ in polys:
        pygame.draw.polygon(surface, ROAD, to_pix(poly))
    width = max(int(0.15 * scale), 1)
    for _, left, right in polys:
        pygame.draw.lines(surface, BOUND, False, to_pix(left), width)
        pygame.draw.lines(surface, BOUND, False, to_pix(right), width)

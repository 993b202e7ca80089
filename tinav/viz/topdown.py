"""Top-down maps of a house: floors, walls, furniture, room names, and optional paths."""

from __future__ import annotations

import cv2
import numpy as np

from tinav.nav.floors import locate
from tinav.scene import Scene
from tinav.scene.levels import RAILING_COLOR, STEP_COLOR


def topdown_map(
    scene: Scene,
    pixels_per_meter: float = 40.0,
    paths: list[tuple[np.ndarray, tuple[int, int, int]]] | None = None,
    points: list[tuple[np.ndarray, tuple[int, int, int], float]] | None = None,
    agent: tuple[np.ndarray, float] | None = None,
    labels: bool = True,
    level: int | None = None,
) -> np.ndarray:
    """Draw the house seen from above, ``-z`` up and ``+x`` right.

    Args:
        scene: the house.
        pixels_per_meter: scale.
        paths: polylines ``((n, 3) positions, rgb colour)``, drawn in order; a third item ``True``
            also marks every point (a reference path's nodes).
        points: rings ``(position (3,), rgb colour, radius in metres)``, e.g. the goal radius, thin
            and clipped to the house.
        agent: ``(position (3,), heading)``, drawn as an arrow.
        labels: write the room names.
        level: in a building, the floor to draw (default: the agent's, else the ground floor): its rooms, walls
            and furniture, the stairs (darker going down), the openings of its slab, and its name in the corner.

    Returns:
        ``(H, W, 3)`` uint8 RGB image.
    """
    s = pixels_per_meter
    pad = 0.3
    w, h = int((scene.width + 2 * pad) * s), int((scene.depth + 2 * pad) * s)
    img = np.full((h, w, 3), 40, np.uint8)

    def px(x: float, z: float) -> tuple[int, int]:
        return int(round((x + pad) * s)), int(round((z + pad) * s))

    def poly(box) -> np.ndarray:
        return np.array([px(x, z) for x, z in box.corners()], np.int32)

    rooms, objects, walls, floor_y = scene.rooms, scene.objects, scene.walls, 0.0
    if scene.multifloor:
        if level is None:
            where, k = locate(scene, agent[0]) if agent is not None else ("floor", 0)
            level = k if where == "floor" else (scene.stairs[k].lower if where == "stairs" else 0)
        floor_y = scene.levels[level].y
        rooms = [r for r in scene.rooms if r.level == level]
        objects = [o for o in scene.objects if scene.rooms[o.room].level == level]
        walls = [w for w, r in zip(scene.walls, scene.wall_rooms, strict=True) if scene.rooms[r].level == level]
    for room in rooms:
        x0, z0, x1, z1 = room.rect
        cv2.rectangle(img, px(x0, z0), px(x1, z1), room.floor, -1)
    for st in scene.stairs:
        if level in (st.lower, st.upper):
            if st.upper == level:
                x0, z0, x1, z1 = st.opening
                cv2.rectangle(img, px(x0, z0), px(x1, z1), (25, 25, 25), -1)  # the hole down to the floor below
            for step in st.steps:  # lighter the higher
                t = (step.y1 - scene.levels[st.lower].y) / (scene.levels[st.upper].y - scene.levels[st.lower].y)
                shade = tuple(int(c * (0.45 + 0.55 * t)) for c in STEP_COLOR)
                cv2.fillPoly(img, [poly(step)], shade)
                cv2.polylines(img, [poly(step)], True, (60, 50, 40), 1)
            for rail in st.railings:
                cv2.fillPoly(img, [poly(rail)], RAILING_COLOR)
    for obj in sorted(objects, key=lambda o: o.box.y1):
        for part in obj.parts:
            cv2.fillPoly(img, [poly(part)], obj.color)
            cv2.polylines(img, [poly(part)], True, (20, 20, 20), 1)
    for wall in walls:
        if wall.y0 <= floor_y:
            cv2.fillPoly(img, [poly(wall)], (15, 15, 15))
    if scene.multifloor:
        name = "ground floor" if level == 0 else f"floor {level}"
        cv2.putText(img, name, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 2, cv2.LINE_AA)
        cv2.putText(img, name, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    if labels:
        for room in rooms:
            cx, cz = room.center
            (tw, th), _ = cv2.getTextSize(room.type, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
            x, y = px(cx, cz)
            cv2.putText(img, room.type, (x - tw // 2, y + th // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 2, cv2.LINE_AA)
            cv2.putText(img, room.type, (x - tw // 2, y + th // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    if points:
        # A success radius is wider than the house near a wall: drawn thin, and only inside the house.
        rings = img.copy()
        for pos, color, radius in points:
            cv2.circle(rings, px(pos[0], pos[2]), max(int(radius * s), 2), color, 1, cv2.LINE_AA)
        (x0, z0), (x1, z1) = px(0.0, 0.0), px(scene.width, scene.depth)
        img[z0:z1, x0:x1] = rings[z0:z1, x0:x1]
    for path, color, *nodes in paths or []:
        # Straight segments through the points themselves: no curve, so no overshoot past a node.
        path = np.asarray(path)
        pts = np.array([px(p[0], p[2]) for p in path], np.int32)
        if len(path) >= 2:
            cv2.polylines(img, [pts], False, color, 2, cv2.LINE_AA)
        if nodes and nodes[0]:
            for q in pts:
                cv2.circle(img, (int(q[0]), int(q[1])), 3, color, -1, cv2.LINE_AA)
    if agent is not None:
        pos, heading = agent
        tip = (pos[0] - 0.35 * np.sin(heading), pos[2] - 0.35 * np.cos(heading))
        cv2.circle(img, px(pos[0], pos[2]), max(int(0.12 * s), 3), (255, 60, 60), -1, cv2.LINE_AA)
        cv2.arrowedLine(img, px(pos[0], pos[2]), px(*tip), (255, 60, 60), 2, cv2.LINE_AA, tipLength=0.4)
    return img

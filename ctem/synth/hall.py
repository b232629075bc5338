"""The hall around the yard (floor, walls, ceiling, equipment: background) and each trial's light.

A part of :class:`ctem.synth.yard.Yard` (a mixin: the yard's state lives on the yard)."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from ctem.synth.noise import fbm, white

FLOOR_Z = -0.10
HALL = (-3.0, 11.0, -3.0, 9.0, 4.0)  # x0, x1, y0, y1, height
HALL_RGB = ((0.36, 0.36, 0.35), (0.62, 0.62, 0.63),  # floor (concrete), ceiling
            (0.52, 0.53, 0.55), (0.50, 0.40, 0.28), (0.09, 0.08, 0.08), (0.42, 0.44, 0.47))  # the four walls
EQUIPMENT_RGB = ((0.10, 0.12, 0.18), (0.06, 0.06, 0.06), (0.42, 0.42, 0.42), (0.45, 0.24, 0.08), (0.20, 0.28, 0.18))


class Hall:
    """The hall around the yard (floor, walls, ceiling, equipment: background) and each trial's light."""

    def _make_hall(self) -> None:
        rng = self.rng
        x0, x1, y0, y1, hz = HALL
        v = np.array([
            [x0, y0, FLOOR_Z], [x1, y0, FLOOR_Z], [x1, y1, FLOOR_Z], [x0, y1, FLOOR_Z],
            [x0, y0, hz], [x1, y0, hz], [x1, y1, hz], [x0, y1, hz],
        ])
        f = np.array([
            [0, 1, 2], [0, 2, 3],  # floor (faces 0, 1)
            [4, 6, 5], [4, 7, 6],  # ceiling
            [0, 4, 5], [0, 5, 1], [1, 5, 6], [1, 6, 2], [2, 6, 7], [2, 7, 3], [3, 7, 4], [3, 4, 0],  # walls
        ])
        verts, faces, kinds = [v], [f], [np.array([0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5])]
        # equipment boxes standing in the hall, outside the yard
        boxes = int(rng.integers(3, 7))
        for b in range(boxes):
            w, d, h = rng.uniform(0.4, 1.5, 3)
            side = rng.integers(4)
            cx = rng.uniform(x0 + 1, x1 - 1) if side < 2 else (x0 + 0.8 if side == 2 else x1 - 0.8)
            cy = (y0 + 0.8 if side == 0 else y1 - 0.8) if side < 2 else rng.uniform(y0 + 1, y1 - 1)
            box = o3d.geometry.TriangleMesh.create_box(w, d, h)
            bv = np.asarray(box.vertices) + [cx - w / 2, cy - d / 2, FLOOR_Z]
            faces.append(np.asarray(box.triangles) + sum(len(a) for a in verts))
            verts.append(bv)
            kinds.append(np.full(len(box.triangles), 6 + b))
        self.hall_vertices = np.concatenate(verts)
        self.hall_faces = np.concatenate(faces)
        self.hall_face_kind = np.concatenate(kinds)  # 0 floor, 1 ceiling, 2-5 walls (y0, x1, y1, x0), 6 + b box b
        # grey concrete floor, a light ceiling, walls of their own finish each (one of the sand's beige, one a dark
        # curtain), equipment of a few colours: the hall is told from the yard partly by its colour, partly by its
        # geometry and texture (the floor's greys are the gravel's, the beige wall's the sand's)
        equipment = np.asarray(EQUIPMENT_RGB, np.float32)[rng.integers(0, len(EQUIPMENT_RGB), boxes)]
        self.hall_colors = (np.concatenate([np.asarray(HALL_RGB, np.float32), equipment])
                            * rng.uniform(0.9, 1.1, (6 + boxes, 1))
                            * (1.0 + rng.normal(0, 0.02, (6 + boxes, 3)))).astype(np.float32)
        tile = 1.0 + 0.08 * fbm(rng, (512, 512), 16, 4) + 0.04 * white(rng, (512, 512))
        self.hall_tile = tile.astype(np.float32)

    def _make_light(self) -> None:
        rng = self.rng
        el, az = np.radians(rng.uniform(35, 75)), rng.uniform(0, 2 * np.pi)
        self.light_dir = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        # trials are recorded on other days under the hall's lamps, the camera's exposure and white balance
        # automatic: brightness within +-40 %, each channel's gain within +-12 %
        self.brightness = float(rng.uniform(0.6, 1.4))
        self.ambient = float(rng.uniform(0.3, 0.45))
        self.light_color = rng.uniform(0.88, 1.12, 3).astype(np.float32)

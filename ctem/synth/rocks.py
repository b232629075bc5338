"""The yard's rocks: boulders of the bedrock's stone, clear of the rover's path, a few on the ground in view.

A part of :class:`ctem.synth.yard.Yard` (a mixin: the yard's state lives on the yard)."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from ctem.synth.materials import BEDROCK_RGB
from ctem.synth.noise import fbm, white
from ctem.synth.terrain import YARD_X, YARD_Y

ROCKS_IN_VIEW = 2  # rocks placed on the ground the camera sees, whatever else happens
def _sphere(resolution: int = 12) -> tuple[np.ndarray, np.ndarray]:
    m = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=resolution)
    return np.asarray(m.vertices, np.float64), np.asarray(m.triangles, np.int64)


class Rocks:
    """The yard's rocks: boulders of the bedrock's stone, clear of the rover's path, a few on the ground in view."""

    # ------------------------------------------------------------------------------------------
    def _make_rocks(self, avoid: np.ndarray | None, view_points: np.ndarray | None) -> None:
        rng = self.rng
        n = int(rng.integers(10, 17))
        base_v, base_f = _sphere(12)
        verts, faces, tints, centers, radii = [], [], [], [], []
        offset = 0
        tries = 0
        seen = view_points is not None and len(view_points) > 0
        while len(centers) < n and tries < 2000:
            tries += 1
            size = rng.uniform(0.10, 0.50)  # largest dimension, m
            if seen and len(centers) < ROCKS_IN_VIEW and tries < 1500:
                # the first ones right where the camera looks, on the nearer half of the ground it sees
                size = rng.uniform(0.25, 0.50)
                p = view_points[rng.integers(max(1, len(view_points) // 2))] + rng.normal(0, 0.1, 2)
            elif seen and rng.random() < 0.75:
                p = view_points[rng.integers(len(view_points))] + rng.normal(0, 0.8, 2)
            else:
                p = rng.uniform([0.3, 0.3], [YARD_X - 0.3, YARD_Y - 0.3])
            r = size / 2
            if not (r + 0.05 < p[0] < YARD_X - r - 0.05 and r + 0.05 < p[1] < YARD_Y - r - 0.05):
                continue
            # the wheels' contact points (0.25 m either side of the path) never meet a rock: rocks keep 0.45 m + their
            # half size from the path (their footprint lies within sqrt(2) half sizes of the centre)
            if avoid is not None and len(avoid) and np.min(np.hypot(*(avoid - p).T)) < 0.45 + r:
                continue
            if len(self.anchors) and np.min(np.hypot(*(self.anchors - p).T)) < 0.15 + 1.5 * r:
                continue  # nor hide the anchor patches' own texels
            if centers and np.min(np.hypot(*(np.asarray(centers) - p).T) - np.asarray(radii)) < r + 0.05:
                continue
            # irregular shape: a sphere displaced by random low-order harmonics, then squashed
            dirs = base_v / np.linalg.norm(base_v, axis=1, keepdims=True)
            disp = np.zeros(len(dirs))
            for _ in range(6):
                k = rng.normal(size=3)
                disp += rng.uniform(0.05, 0.15) * np.sin(dirs @ (k * rng.uniform(1.0, 3.0)) + rng.uniform(0, 6.3))
            shape = dirs * (1.0 + disp)[:, None]
            scale = np.array([1.0, rng.uniform(0.6, 1.0), rng.uniform(0.45, 0.8)]) * r
            shape = shape * scale / np.abs(shape).max(axis=0)
            yaw, tilt = rng.uniform(0, 2 * np.pi), rng.normal(0, 0.15, 2)
            from scipy.spatial.transform import Rotation

            R = Rotation.from_euler("zxy", [yaw, tilt[0], tilt[1]]).as_matrix()
            ground = float(self.height_at(p[None])[0])
            pos = np.array([p[0], p[1], ground + 0.55 * scale[2]])  # sunk into the ground a little
            verts.append(shape @ R.T + pos)
            faces.append(base_f + offset)
            offset += len(base_v)
            tints.append(np.full(len(base_f), len(centers)))
            centers.append(p)
            radii.append(r)
        self.rock_centers = np.asarray(centers)
        self.rock_radii = np.asarray(radii)
        self.rock_vertices = np.concatenate(verts)
        self.rock_faces = np.concatenate(faces)
        self.rock_face_rock = np.concatenate(tints)
        k = len(centers)
        self.rock_tints = (np.asarray(BEDROCK_RGB, np.float32) * rng.uniform(0.75, 1.25, (k, 1))
                           * (1.0 + rng.normal(0, 0.04, (k, 3)))).astype(np.float32)
        # smooth shading: per-vertex normals, interpolated at the hit with the barycentric coordinates
        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(self.rock_vertices),
                                         o3d.utility.Vector3iVector(self.rock_faces))
        mesh.compute_vertex_normals()
        self.rock_vertex_normals = np.asarray(mesh.vertex_normals, np.float32)
        tile = 0.5 + 0.18 * fbm(rng, (256, 256), 8, 4) + 0.05 * white(rng, (256, 256))
        self.rock_tile = np.clip(tile, 0.1, 1.0).astype(np.float32)

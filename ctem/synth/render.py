"""Rendering the yard: Open3D ray casting of one ray per pixel centre, Lambertian shading with cast shadows.

A part of :class:`ctem.synth.yard.Yard` (a mixin: the yard's state lives on the yard)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from ctem.geometry.camera import PinholeCamera
from ctem.synth.materials import _sample
from ctem.synth.terrain import TEXEL


@dataclass
class Render:
    """One rendered view. All arrays (H, W[, 3])."""

    color: np.ndarray  # float32 RGB in [0, 1], before sensor noise
    depth: np.ndarray  # float32 true z-depth in metres (inf where nothing was hit)
    label: np.ndarray  # uint8 class ids
    incidence: np.ndarray  # float32 angle between ray and surface normal, radians
def _mesh(vertices: np.ndarray, triangles: np.ndarray) -> tuple[o3d.core.Tensor, o3d.core.Tensor]:
    return (
        o3d.core.Tensor(np.ascontiguousarray(vertices, np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(triangles, np.uint32)),
    )
def _grid_triangles(rows: int, cols: int) -> np.ndarray:
    idx = np.arange(rows * cols).reshape(rows, cols)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([b, d, c], 1)])


class Rendering:
    """Rendering the yard: Open3D ray casting of one ray per pixel centre, Lambertian shading with cast shadows."""

    def _build_scenes(self) -> None:
        rows, cols = len(self.gy), len(self.gx)
        X, Y = np.meshgrid(self.gx, self.gy)
        tv = np.stack([X, Y, self.z], -1).reshape(-1, 3)
        tf = _grid_triangles(rows, cols)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.gid_terrain = self.scene.add_triangles(*_mesh(tv, tf))
        self.gid_rocks = self.scene.add_triangles(*_mesh(self.rock_vertices, self.rock_faces))
        self.gid_hall = self.scene.add_triangles(*_mesh(self.hall_vertices, self.hall_faces))
        self.terrain_scene = o3d.t.geometry.RaycastingScene()  # terrain alone, for occlusion checks
        self.terrain_scene.add_triangles(*_mesh(tv, tf))

    # ------------------------------------------------------------------------------------------
    def raycast(self, origins: np.ndarray, dirs: np.ndarray, terrain_only: bool = False) -> dict[str, np.ndarray]:
        """Cast (n, 3) rays; returns t_hit (in units of |dir|), geometry_ids, primitive_ids, normals."""
        rays = np.concatenate([origins, dirs], 1).astype(np.float32)
        scene = self.terrain_scene if terrain_only else self.scene
        out = scene.cast_rays(o3d.core.Tensor(rays))
        return {k: v.numpy() for k, v in out.items()}

    def _rays(self, camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
        """(H*W, 3) float32 camera-frame rays with z = 1 and their lengths, cached per camera."""
        key = (camera.width, camera.height, camera.K.tobytes())
        cache = self.__dict__.setdefault("_ray_cache", {})
        if key not in cache:
            d = camera.rays().reshape(-1, 3).astype(np.float32)
            cache.clear()
            cache[key] = (d, np.linalg.norm(d, axis=1))
        return cache[key]

    def _cast_view(self, camera: PinholeCamera, T_world_camera: np.ndarray):
        R = T_world_camera[:3, :3].astype(np.float32)
        t = T_world_camera[:3, 3].astype(np.float32)
        d_cam, d_norm = self._rays(camera)  # z = 1: t_hit is the z-depth
        d_world = d_cam @ R.T
        hit = self.raycast(np.broadcast_to(t, d_world.shape), d_world)
        missed = ~np.isfinite(hit["t_hit"])
        p = t + d_world * np.where(missed, np.float32(0.0), hit["t_hit"])[:, None]
        return t, d_world, d_norm, hit, missed, p

    def _labels(self, gid: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Class ids of the ray hits: the terrain's type at the texel hit, rock, else background."""
        label = np.full(len(gid), self.background_id, np.uint8)
        m = gid == self.gid_terrain
        i, j, inside = self._texel(p[m, :2])
        label[m] = np.where(inside, self.class_ids[self.terrain[i, j]], self.background_id)
        label[gid == self.gid_rocks] = self.rock_id
        return label

    def label_view(self, camera: PinholeCamera, T_world_camera: np.ndarray) -> np.ndarray:
        """(H, W) uint8 class ids of the view of ``camera`` at ``T_world_camera``: the labels of :meth:`render`,
        without the textures and the shading (cheap)."""
        _, _, _, hit, _, p = self._cast_view(camera, T_world_camera)
        return self._labels(hit["geometry_ids"], p).reshape(camera.height, camera.width)

    def render(self, camera: PinholeCamera, T_world_camera: np.ndarray, shadows: bool = True) -> Render:
        """Render the view of ``camera`` at pose ``T_world_camera`` (camera-to-world)."""
        H, W = camera.height, camera.width
        t, d_world, d_norm, hit, missed, p = self._cast_view(camera, T_world_camera)
        t_hit = hit["t_hit"]
        gid = hit["geometry_ids"]
        prim = hit["primitive_ids"]
        normal = hit["primitive_normals"]
        n_px = H * W

        albedo = np.zeros((n_px, 3), np.float32)
        label = self._labels(gid, p)

        # terrain
        m = m_terrain = gid == self.gid_terrain
        shading_normal = None
        if np.any(m):
            xy = p[m, :2]
            u = (xy[:, 0] / TEXEL - 0.5).astype(np.float32)
            v = (xy[:, 1] / TEXEL - 0.5).astype(np.float32)
            a = _sample(self.albedo, u, v, cv2.BORDER_REPLICATE)
            s = _sample(self.slope, u, v, cv2.BORDER_REPLICATE)
            _, _, inside = self._texel(xy)
            floor_like = ~inside  # the skirt at the yard's edge looks like the hall floor
            a[floor_like] = self.hall_colors[0]
            albedo[m] = a
            nm = normal[m].copy()
            nm[:, 0] -= s[:, 0] * inside
            nm[:, 1] -= s[:, 1] * inside
            shading_normal = nm / np.linalg.norm(nm, axis=1, keepdims=True)

        # rocks
        m = gid == self.gid_rocks
        if np.any(m):
            pr = p[m]
            rock = self.rock_face_rock[prim[m]]
            tu = ((pr[:, 0] + 0.7 * pr[:, 1]) * 200.0 % 256).astype(np.float32)
            tv = ((pr[:, 2] + 0.3 * pr[:, 1]) * 200.0 % 256).astype(np.float32)
            tex = _sample(self.rock_tile, tu, tv, cv2.BORDER_WRAP)
            albedo[m] = self.rock_tints[rock] * (0.6 + 0.8 * tex[:, None])
            tri = self.rock_faces[prim[m]]
            uv = hit["primitive_uvs"][m]
            vn = self.rock_vertex_normals
            nr = (vn[tri[:, 0]] * (1 - uv[:, :1] - uv[:, 1:]) + vn[tri[:, 1]] * uv[:, :1] + vn[tri[:, 2]] * uv[:, 1:])
            normal[m] = nr / np.linalg.norm(nr, axis=1, keepdims=True)

        # the depth sensor sees the geometric surface; shading sees the fine relief of the terrain too
        geometric = normal
        normal = normal.copy()
        if shading_normal is not None:
            normal[m_terrain] = shading_normal

        # hall
        m = gid == self.gid_hall
        if np.any(m):
            ph = p[m]
            kind = self.hall_face_kind[prim[m]]
            tu = ((ph[:, 0] + ph[:, 1]) * 100.0 % 512).astype(np.float32)
            tv = ((ph[:, 2] * 100.0 + ph[:, 1] * 37.0) % 512).astype(np.float32)
            fl = kind == 0
            tv[fl] = (ph[fl, 1] * 100.0 % 512).astype(np.float32)
            tu[fl] = (ph[fl, 0] * 100.0 % 512).astype(np.float32)
            tex = _sample(self.hall_tile, tu, tv, cv2.BORDER_WRAP)
            col = self.hall_colors[kind] * tex[:, None]
            # floor tiles: dark joints every 0.5 m
            joint = fl & ((np.abs((ph[:, 0] + 0.25) % 0.5 - 0.25) < 0.006) | (np.abs((ph[:, 1] + 0.25) % 0.5 - 0.25)
                                                                                 < 0.006))
            col[joint] *= 0.6
            albedo[m] = col

        # shading: Lambertian, ambient, cast shadows (computed on every third pixel and row, then interpolated)
        facing = np.einsum("ij,ij->i", normal, d_world) < 0
        normal[~facing] *= -1.0  # shade the side the camera sees
        geometric[~facing] *= -1.0
        ndotl = np.clip(normal @ self.light_dir.astype(np.float32), 0.0, 1.0)
        lit = np.ones(n_px, np.float32)
        if shadows:
            hs = np.zeros((H, W), bool)
            hs[::3, ::3] = True
            sel = hs.ravel() & ~missed & (ndotl > 0)
            if np.any(sel):
                o = p[sel] + normal[sel] * 0.004
                sh = self.raycast(o, np.broadcast_to(self.light_dir.astype(np.float32), o.shape))
                occluded = np.isfinite(sh["t_hit"]) & (sh["geometry_ids"] != self.gid_hall)
                small = np.ones((H, W), np.float32)
                small[hs & (sel.reshape(H, W))] = np.where(occluded, 0.0, 1.0)
                small = small[::3, ::3]
                lit = cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR).ravel()
        shade = self.ambient + (1.0 - self.ambient) * ndotl * lit
        color = albedo * (self.brightness * shade)[:, None] * self.light_color[None, :]
        with np.errstate(invalid="ignore"):
            # the depth sensor sees the geometric surface: incidence from the mesh normals, not the fine relief
            cosang = np.abs(np.einsum("ij,ij->i", geometric, d_world)) / d_norm
        incidence = np.arccos(np.clip(cosang, 0.0, 1.0)).astype(np.float32)
        depth = np.where(missed, np.inf, t_hit).astype(np.float32)
        return Render(
            color=np.clip(color, 0, 1).reshape(H, W, 3).astype(np.float32),
            depth=depth.reshape(H, W),
            label=label.reshape(H, W),
            incidence=incidence.reshape(H, W),
        )

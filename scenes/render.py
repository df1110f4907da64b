"""Ray-cast renderer: RGB (texture / colour lookup, Lambertian + ambient),
z-depth and hit mask for one camera pose."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from scenes.camera import forward_vector, pixel_rays
from scenes.raycast import SceneGeometry
from scenes.types import Frame


@dataclass(frozen=True)
class Shading:
    """Fixed lighting of every render.

    sun_elevation_deg / sun_azimuth_deg: direction towards the sun, in the
    scene's (elevation, azimuth) convention (scenes/camera.py).
    ambient: share of the albedo seen in shadow, in [0, 1].
    sky_rgb: colour of pixels where no ray hits.
    """

    sun_elevation_deg: float = 55.0
    sun_azimuth_deg: float = 35.0
    ambient: float = 0.35
    sky_rgb: tuple[int, int, int] = (172, 200, 232)


@lru_cache(maxsize=8)
def _camera_rays(height: int, width: int, K_bytes: bytes) -> np.ndarray:
    K = np.frombuffer(K_bytes, dtype=np.float64).reshape(3, 3)
    return pixel_rays(height, width, K).reshape(-1, 3)


@lru_cache(maxsize=8)
def _subpixel_rays(height: int, width: int, K_bytes: bytes, samples: int) -> np.ndarray:
    """(samples**2, H * W, 3) rays through a regular samples x samples grid inside each pixel
    (offsets (k + 0.5) / samples - 0.5), z = 1."""
    K = np.frombuffer(K_bytes, dtype=np.float64).reshape(3, 3)
    offsets = (np.arange(samples) + 0.5) / samples - 0.5
    rays = []
    for dy in offsets:
        for dx in offsets:
            shifted = K.copy()
            # Moving the principal point by -d moves every ray through pixel + d.
            shifted[0, 2] -= dx
            shifted[1, 2] -= dy
            rays.append(pixel_rays(height, width, shifted).reshape(-1, 3))
    return np.stack(rays)


_LOW = np.uint32(0x00FF00FF)
_HALF = np.uint32(0x00800080)  # rounds both slots to nearest


def _lerp_rgba(a: np.ndarray, b: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Per-channel a + (b - a) * weight / 256 of packed RGBA uint32 texels.

    Two channels at a time in 16-bit slots of one uint32 (R|B, then G|A):
    255 * 256 fits a slot, so integer lerps of all four channels take four
    multiplies per texel instead of twelve float ones on strided data
    (rounded to nearest, 255 * 256 + 128 still fits a slot).
    """
    inverse = np.uint32(256) - weight
    red_blue = (((a & _LOW) * inverse + (b & _LOW) * weight + _HALF) >> 8) & _LOW
    green_alpha = ((((a >> 8) & _LOW) * inverse + ((b >> 8) & _LOW) * weight + _HALF) >> 8) & _LOW
    return red_blue | (green_alpha << 8)


class Renderer:
    """Renders frames of one SceneGeometry; appearance tables are built once."""

    def __init__(self, geometry: SceneGeometry, up_axis: str, shading: Shading = Shading(),
                 bilinear: bool = True, supersample: int = 1):
        if int(supersample) < 1:
            raise ValueError(f"supersample must be >= 1, got {supersample!r}")
        self.geometry = geometry
        self.bilinear = bilinear
        # RGB is the mean of supersample**2 rays per pixel, as a real sensor integrates light
        # over its pixel: without it, textures finer than a pixel alias differently from view
        # to view and photometric matching between frames (depth self-supervision) breaks.
        # Depth and mask stay those of the pixel-centre ray.
        self.supersample = int(supersample)
        self.shading = shading
        self.sun = forward_vector(shading.sun_elevation_deg, shading.sun_azimuth_deg, up_axis)
        n_faces = len(geometry.triangles)
        # Colour parts: per-face corner colours, interpolated by barycentrics.
        # Textured parts: all images flattened into one texel table, so a
        # frame's texture lookup is a single gather whatever the part count.
        self.corner_colours = np.zeros((n_faces, 3, 3), dtype=np.float32)
        self.face_uv = np.zeros((n_faces, 3, 2), dtype=np.float32)
        self.face_textured = np.zeros(n_faces, dtype=bool)
        self.face_texture_size = np.ones((n_faces, 2), dtype=np.int64)  # (h, w)
        self.face_texel_offset = np.zeros(n_faces, dtype=np.int64)
        # Bilinear lookups use a second table of the images padded by one
        # wrapped texel on every side, so the four neighbours of any sample
        # are in range without modulo arithmetic per pixel.
        self.face_padded_offset = np.zeros(n_faces, dtype=np.int64)
        texels, padded, n_texels, n_padded, offset = [], [], 0, 0, 0
        for part in geometry.mesh.parts:
            faces = slice(offset, offset + len(part.faces))
            offset += len(part.faces)
            if part.texture is not None:
                h, w = part.texture.shape[:2]
                self.face_uv[faces] = part.uv[part.faces]
                self.face_textured[faces] = True
                self.face_texture_size[faces] = (h, w)
                self.face_texel_offset[faces] = n_texels
                self.face_padded_offset[faces] = n_padded
                texels.append(part.texture.reshape(-1, 3))
                padded.append(np.pad(part.texture, ((1, 1), (1, 1), (0, 0)), mode="wrap").reshape(-1, 3))
                n_texels += h * w
                n_padded += (h + 2) * (w + 2)
            elif part.vertex_colors is not None:
                self.corner_colours[faces] = part.vertex_colors[part.faces]
            else:
                self.corner_colours[faces] = part.face_colors[:, None, :]
        self.texels = np.concatenate(texels) if texels else np.zeros((1, 3), np.uint8)
        # Packed as one uint32 (RGBA) per texel: a 1-D gather moves a texel at once.
        padded_rgb = np.concatenate(padded) if padded else np.zeros((1, 3), np.uint8)
        rgba = np.zeros((len(padded_rgb), 4), dtype=np.uint8)
        rgba[:, :3] = padded_rgb
        self.padded_texels = rgba.view(np.uint32).reshape(-1)
        self.any_colour_faces = bool((~self.face_textured).any())
        self.face_sun = (geometry.face_normals @ self.sun).astype(np.float32)
        # n . x = face_plane on each face's plane; the camera sees the front when n . c > face_plane.
        self.face_plane = np.einsum("fc,fc->f", geometry.face_normals, geometry.triangles[:, 0])

    def _albedo(self, face: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(M, 3) float32 colours of hit points (``take`` beats fancy indexing here)."""
        u = u.astype(np.float32)
        v = v.astype(np.float32)
        w0 = 1.0 - u - v
        albedo = np.empty((len(face), 3), dtype=np.float32)
        textured = self.face_textured.take(face)
        if self.any_colour_faces:
            plain = np.flatnonzero(~textured)
            c = self.corner_colours.reshape(-1, 9).take(face[plain], axis=0)
            a, b, d = w0[plain, None], u[plain, None], v[plain, None]
            albedo[plain] = a * c[:, 0:3] + b * c[:, 3:6] + d * c[:, 6:9]
        rows = np.flatnonzero(textured) if self.any_colour_faces else slice(None)
        f = face[rows]
        if len(f):
            corners = self.face_uv.reshape(-1, 6).take(f, axis=0)
            a, b, d = w0[rows], u[rows], v[rows]
            tex_u = a * corners[:, 0] + b * corners[:, 2] + d * corners[:, 4]
            tex_v = a * corners[:, 1] + b * corners[:, 3] + d * corners[:, 5]
            # uv repeats outside [0, 1]; v runs up the image (OBJ/trimesh convention).
            tex_u -= np.floor(tex_u)
            tex_v -= np.floor(tex_v)
            size = self.face_texture_size.take(f, axis=0)
            h, w = size[:, 0], size[:, 1]
            if not self.bilinear:
                col = np.minimum((tex_u * w).astype(np.int64), w - 1)
                row = np.minimum(((1.0 - tex_v) * h).astype(np.int64), h - 1)
                albedo[rows] = self.texels.take(self.face_texel_offset.take(f) + row * w + col, axis=0)
                return albedo
            # Bilinear between the four nearest texel centres, wrapping round
            # (glTF's default REPEAT): colours vary smoothly with sub-pixel
            # motion, as photometric matching between views expects.
            x = tex_u * w.astype(np.float32) - 0.5
            y = (1.0 - tex_v) * h.astype(np.float32) - 0.5
            x0, y0 = np.floor(x), np.floor(y)
            fx, fy = (x - x0)[:, None], (y - y0)[:, None]
            stride = w + 2
            # Padded coordinates: texel -1 is column 0, texel w is column w + 1.
            top = self.face_padded_offset.take(f) + (y0.astype(np.int64) + 1) * stride + x0.astype(np.int64) + 1
            bottom = top + stride
            t = self.padded_texels
            wx = (fx[:, 0] * 256.0 + 0.5).astype(np.uint32)
            wy = (fy[:, 0] * 256.0 + 0.5).astype(np.uint32)
            upper = _lerp_rgba(t.take(top), t.take(top + 1), wx)
            lower = _lerp_rgba(t.take(bottom), t.take(bottom + 1), wx)
            albedo[rows] = _lerp_rgba(upper, lower, wy).view(np.uint8).reshape(-1, 4)[:, :3]
        return albedo

    def _face_light(self, camera_centre: np.ndarray) -> np.ndarray:
        """(F,) float32 light factor of every face seen from a camera centre.

        Faces are lit on the side the camera sees (two-sided shading): which
        side that is depends on the face's plane only, not on the pixel.
        """
        front = self.geometry.face_normals @ camera_centre > self.face_plane
        lambert = np.clip(np.where(front, self.face_sun, -self.face_sun), 0.0, 1.0)
        return (self.shading.ambient + (1.0 - self.shading.ambient) * lambert).astype(np.float32)

    def render(self, world_T_cam: np.ndarray, K: np.ndarray, height: int, width: int) -> Frame:
        """One Frame (rgb, z-depth, mask) seen from world_T_cam with intrinsics K."""
        world_T_cam = np.asarray(world_T_cam, dtype=np.float64)
        if world_T_cam.shape != (4, 4) or not np.all(np.isfinite(world_T_cam)):
            raise ValueError(f"world_T_cam must be a finite 4x4 matrix, got shape {world_T_cam.shape}")
        K_bytes = np.ascontiguousarray(K, dtype=np.float64).tobytes()
        rays_cam = _camera_rays(height, width, K_bytes)
        light = self._face_light(world_T_cam[:3, 3])
        hits = self.geometry.intersect(world_T_cam[:3, 3], rays_cam @ world_T_cam[:3, :3].T)
        index = np.flatnonzero(hits.hit)
        depth = np.zeros(height * width, dtype=np.float32)
        # Camera-frame rays have z = 1, so the ray parameter is the z-depth.
        depth[index] = hits.t.take(index)
        if self.supersample > 1:
            # All sub-pixel rays in one cast; the centre ray above only gives depth and mask.
            subpixel = _subpixel_rays(height, width, K_bytes, self.supersample)
            _, colour = self._shade(world_T_cam, subpixel.reshape(-1, 3), light)
            colour = colour.reshape(subpixel.shape).mean(axis=0)
        else:
            colour = self._colour(hits, len(rays_cam), light)
        rgb = np.clip(colour + 0.5, 0, 255).astype(np.uint8)
        mask = np.zeros(height * width, dtype=bool)
        mask[index] = True
        return Frame(rgb=rgb.reshape(height, width, 3), depth=depth.reshape(height, width),
                     mask=mask.reshape(height, width), world_T_cam=world_T_cam)

    def _shade(self, world_T_cam: np.ndarray, rays_cam: np.ndarray, light: np.ndarray):
        """(hits, colour (N, 3) float32 in [0, 255]) of camera-frame rays (N, 3); sky where nothing is hit."""
        hits = self.geometry.intersect(world_T_cam[:3, 3], rays_cam @ world_T_cam[:3, :3].T)
        return hits, self._colour(hits, len(rays_cam), light)

    def _colour(self, hits, n_rays: int, light: np.ndarray) -> np.ndarray:
        """(n_rays, 3) float32 colour in [0, 255] of cast rays; sky where nothing is hit."""
        index = np.flatnonzero(hits.hit)
        face = hits.face.take(index)
        colour = np.empty((n_rays, 3), dtype=np.float32)
        colour[:] = self.shading.sky_rgb
        if len(face):
            albedo = self._albedo(face, hits.bary_u.take(index), hits.bary_v.take(index))
            colour[index] = albedo * light.take(face)[:, None]
        return colour

    def hit_fractions(self, world_T_cams: np.ndarray, K: np.ndarray, height: int, width: int) -> np.ndarray:
        """(P,) share of pixels hitting non-ground geometry, for P poses (cheap: no colour)."""
        rays_cam = _camera_rays(height, width, np.ascontiguousarray(K, dtype=np.float64).tobytes())
        world_T_cams = np.asarray(world_T_cams, dtype=np.float64).reshape(-1, 4, 4)
        directions = np.einsum("rc,pkc->prk", rays_cam, world_T_cams[:, :3, :3]).reshape(-1, 3)
        origins = np.repeat(world_T_cams[:, :3, 3], len(rays_cam), axis=0)
        hits = self.geometry.intersect(origins, directions)
        scene_hit = hits.hit & ~self.geometry.face_is_ground[np.maximum(hits.face, 0)]
        return scene_hit.reshape(len(world_T_cams), -1).mean(axis=1)

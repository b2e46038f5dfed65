"""Rendering of the synthetic scene: pinhole cameras at four viewpoints, Blinn-Phong shading of the deformed
surface, tools occluding in RGB and depth, and a consumer RGB-D depth sensor (noise ~ Z^2, mm steps, holes).

Geometry is in camera coordinates (x right, y down, z forward, metres). The specimen frame has axes e1, e2
(in the plate) and n_up (towards the camera); a specimen point (x, y, h) is at origin + x e1 + y e2 + h n_up.
The static surface is ray-cast once per recording; per frame only the boxes around dimples and tools change.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from forcevision.data.recording import GAO2018_INTRINSICS, Intrinsics
from forcevision.synth.physics import hertz_surface_displacement, hertz_surface_slope

REFERENCE_CROP = 151  # the reference crop size the Kinect-style intrinsics refer to


def depth_intrinsics(depth_size: int) -> Intrinsics:
    """Depth-grid intrinsics: the reference code's Kinect-style constants, scaled to ``depth_size``."""
    s = depth_size / REFERENCE_CROP
    fx, fy, cx, cy = GAO2018_INTRINSICS
    return Intrinsics(fx * s, fy * s, cx * s, cy * s)


def smooth_noise(
    rng: np.random.Generator, size: int, scales: tuple[float, ...], weights: tuple[float, ...]
) -> np.ndarray:
    """Isotropic smooth noise [size, size], zero mean and unit std: blurred white noise, one octave per scale
    (Gaussian sigma as a fraction of the image size)."""
    out = np.zeros((size, size), np.float32)
    for sc, w in zip(scales, weights, strict=True):
        white = rng.standard_normal((size, size)).astype(np.float32)
        octave = cv2.GaussianBlur(white, (0, 0), sigmaX=max(sc * size, 0.5), borderType=cv2.BORDER_REFLECT)
        out += w * octave / (octave.std() + 1e-8)
    out -= out.mean()
    return out / (out.std() + 1e-8)


#: (tilt of the specimen normal from the optical axis, its azimuth, in-plane rotation, distance) per view
VIEWS: tuple[tuple[float, float, float, float], ...] = (
    (0.0, 0.0, 0.0, 0.775),
    (22.0, 40.0, 70.0, 0.765),
    (26.0, 160.0, 160.0, 0.785),
    (32.0, 280.0, 250.0, 0.775),
)
LIGHT = np.array([0.3, -0.45, -1.0]) / np.linalg.norm([0.3, -0.45, -1.0])  # towards the light, camera frame
KINECT_SIGMA = 1.425e-3  # depth noise sigma = KINECT_SIGMA * Z^2 (m), Khoshelham & Elberink 2012
PROJECTOR_BASELINE = 0.075  # m, projector-camera offset along +u that casts depth shadows
GRAZING_COS = 0.2  # depth is invalid where the surface is seen more obliquely than this


@dataclass(frozen=True)
class Camera:
    """A pinhole pixel grid (square images of ``size`` pixels)."""

    size: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def intrinsics(self) -> Intrinsics:
        """The grid's intrinsics in the store's form."""
        return Intrinsics(self.fx, self.fy, self.cx, self.cy)

    def rays(self) -> np.ndarray:
        """Ray direction with unit z per pixel, [S, S, 3] float64."""
        u = (np.arange(self.size) - self.cx) / self.fx
        v = (np.arange(self.size) - self.cy) / self.fy
        uu, vv = np.meshgrid(u, v)
        return np.stack([uu, vv, np.ones_like(uu)], axis=-1)

    def project(self, p: np.ndarray) -> tuple[float, float]:
        """Pixel (u, v) of a camera-frame point."""
        return self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy


def cameras(depth_size: int, rgb_size: int) -> tuple[Camera, Camera]:
    """Depth and RGB grids: the reference code's Kinect-style crop intrinsics, scaled to each size."""
    d = depth_intrinsics(depth_size)
    s = rgb_size / depth_size
    return Camera(depth_size, d.fx, d.fy, d.cx, d.cy), Camera(
        rgb_size, d.fx * s, d.fy * s, d.cx * s, d.cy * s
    )


@dataclass(frozen=True)
class Pose:
    """Specimen frame in camera coordinates: origin and rows e1, e2, n_up."""

    origin: np.ndarray
    axes: np.ndarray

    def to_camera(self, p: np.ndarray) -> np.ndarray:
        """Camera-frame coordinates of specimen-frame points [..., 3]."""
        return self.origin + np.asarray(p) @ self.axes


def view_pose(view: int, depth_cam: Camera) -> Pose:
    """The specimen pose of viewpoint ``view`` (0-3): its centre on the crop's central ray; view 0 looks
    straight down the plate normal (so depth differences equal displacements), the others are tilted."""
    tilt, az, spin, dist = VIEWS[view % len(VIEWS)]
    t, a, s = np.deg2rad([tilt, az, spin])
    n_up = np.array([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), -np.cos(t)])
    e1 = np.array([1.0, 0.0, 0.0]) - n_up[0] * n_up
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n_up, e1)
    e1, e2 = np.cos(s) * e1 + np.sin(s) * e2, -np.sin(s) * e1 + np.cos(s) * e2
    mid = (depth_cam.size - 1) / 2
    ray = np.array([(mid - depth_cam.cx) / depth_cam.fx, (mid - depth_cam.cy) / depth_cam.fy, 1.0])
    return Pose(origin=dist * ray, axes=np.stack([e1, e2, n_up]))


@dataclass
class Field:
    """Specimen height (m) and albedo on a square specimen-frame grid centred on the origin."""

    height: np.ndarray  # [G, G] float32
    albedo: np.ndarray  # [G, G, 3] float32
    extent: float  # half width, m

    @property
    def res(self) -> float:
        """Metres per grid cell."""
        return 2 * self.extent / (self.height.shape[0] - 1)

    def sample(self, arr: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear sample of a field array at specimen coordinates (x, y) (rows = y, columns = x)."""
        mx = ((x + self.extent) / self.res).astype(np.float32)
        my = ((y + self.extent) / self.res).astype(np.float32)
        return cv2.remap(arr, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


class SurfaceView:
    """The static surface as one camera grid sees it, and per-frame dimple patches on top of it."""

    def __init__(self, cam: Camera, pose: Pose, field: Field, specular: float, shininess: float):
        self.cam, self.pose, self.field = cam, pose, field
        e1, e2, n_up = pose.axes
        r = cam.rays()
        self.ndr = (r @ n_up).astype(np.float32)  # < 0
        self.r1 = (r @ e1).astype(np.float32)
        self.r2 = (r @ e2).astype(np.float32)
        c_n, c_1, c_2 = pose.origin @ n_up, pose.origin @ e1, pose.origin @ e2
        h = np.zeros(self.ndr.shape, np.float64)
        for _ in range(5):  # fixed point of the ray / height-field intersection
            s = (c_n + h) / self.ndr
            x, y = s * self.r1 - c_1, s * self.r2 - c_2
            h = field.sample(field.height, x, y).astype(np.float64)
        self.z = s.astype(np.float32)  # camera z (rays have unit z)
        self.x, self.y = x.astype(np.float32), y.astype(np.float32)
        gy, gx = np.gradient(field.height, field.res)
        self.hx = field.sample(gx.astype(np.float32), x, y)
        self.hy = field.sample(gy.astype(np.float32), x, y)
        view = -r / np.linalg.norm(r, axis=-1, keepdims=True)
        half = LIGHT[None, None] + view
        self.half = (half / np.linalg.norm(half, axis=-1, keepdims=True)).astype(np.float32)
        self.view = view.astype(np.float32)
        self.specular, self.shininess = np.float32(specular), float(shininess)
        full = (slice(None), slice(None))
        self.albedo = field.sample(field.albedo, self.x, self.y)
        normal = self._normals(full, self.hx, self.hy)
        self.rgb0, self.spec0 = self._shade(full, normal, self.albedo)
        self.cos_view = np.einsum("...k,...k->...", normal, self.view)

    def _normals(self, box, hx: np.ndarray, hy: np.ndarray) -> np.ndarray:
        e1, e2, n_up = self.pose.axes.astype(np.float32)
        n = n_up - hx[..., None] * e1 - hy[..., None] * e2
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def _shade(self, box, normal: np.ndarray, albedo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ndl = np.maximum(normal @ LIGHT.astype(np.float32), 0.0)
        ndh = np.maximum(np.einsum("...k,...k->...", normal, self.half[box]), 0.0)
        spec = ndh**self.shininess
        img = albedo * (0.18 + 0.82 * ndl)[..., None] + (self.specular * spec)[..., None]
        return np.clip(img * 255.0, 0, 255).astype(np.uint8), spec

    def box_around(self, p: np.ndarray, radius: float) -> tuple[slice, slice] | None:
        """Pixel box around the camera-frame point ``p`` covering ``radius`` metres (None if off-image)."""
        u, v = self.cam.project(p)
        ru, rv = radius * self.cam.fx / p[2] * 1.6, radius * self.cam.fy / p[2] * 1.6  # 1.6: oblique views
        n = self.cam.size
        u0, u1 = max(int(np.floor(u - ru)), 0), min(int(np.ceil(u + ru)) + 1, n)
        v0, v1 = max(int(np.floor(v - rv)), 0), min(int(np.ceil(v + rv)) + 1, n)
        if u0 >= u1 or v0 >= v1:
            return None
        return slice(v0, v1), slice(u0, u1)

    def dimple(self, contacts: list[tuple[np.ndarray, float, float, float]], shade: bool = True):
        """Deformed surface in the box around the contacts [(tip xy, delta, tip radius, taper)]:
        (box, depth, rgb or None, specular) or None when nothing is indented."""
        live = [c for c in contacts if c[1] > 1e-6]
        if not live:
            return None
        boxes = []
        for xy, delta, radius, taper in live:
            p = self.pose.to_camera(np.array([xy[0], xy[1], 0.0]))
            b = self.box_around(p, np.sqrt(radius * delta) + 2.5 * taper)
            if b is not None:
                boxes.append(b)
        if not boxes:
            return None
        box = (
            slice(min(b[0].start for b in boxes), max(b[0].stop for b in boxes)),
            slice(min(b[1].start for b in boxes), max(b[1].stop for b in boxes)),
        )
        x, y = self.x[box], self.y[box]
        w = np.zeros(x.shape, np.float32)
        hx, hy = self.hx[box].copy(), self.hy[box].copy()
        for xy, delta, radius, taper in live:
            dx, dy = x - np.float32(xy[0]), y - np.float32(xy[1])
            r = np.sqrt(dx * dx + dy * dy)
            w += hertz_surface_displacement(r, delta, radius, taper)
            if shade:
                g = hertz_surface_slope(r, delta, radius, taper) / np.maximum(r, np.float32(1e-6))
                hx += g * dx  # height = h0 - w, so dh/dx = dh0/dx - dw/dr * dx / r
                hy += g * dy
        ds = w / -self.ndr[box]
        depth = self.z[box] + ds
        if not shade:
            return box, depth, None, None
        albedo = self.field.sample(self.field.albedo, x + ds * self.r1[box], y + ds * self.r2[box])
        rgb, spec = self._shade(box, self._normals(box, hx, hy), albedo)
        return box, depth, rgb, spec


def tool_patch(cam: Camera, centre: np.ndarray, end: np.ndarray, tip_radius: float, shaft_radius: float):
    """Screen-space render of a tool (sphere at ``centre``, shaft to ``end``): (box, depth or inf, normal z
    share in [0, 1], on-tip mask) or None when off-image."""
    uc, vc = cam.project(centre)
    ue, ve = cam.project(end)
    pad = max(tip_radius, shaft_radius) * cam.fx / max(min(centre[2], end[2]), 0.05) + 1
    n = cam.size
    u0, u1 = max(int(np.floor(min(uc, ue) - pad)), 0), min(int(np.ceil(max(uc, ue) + pad)) + 1, n)
    v0, v1 = max(int(np.floor(min(vc, ve) - pad)), 0), min(int(np.ceil(max(vc, ve) + pad)) + 1, n)
    if u0 >= u1 or v0 >= v1:
        return None
    box = slice(v0, v1), slice(u0, u1)
    fx = np.float32(cam.fx)
    zc, ze = np.float32(centre[2]), np.float32(end[2])
    du = np.arange(u0, u1, dtype=np.float32)[None, :] - np.float32(uc)
    dv = np.arange(v0, v1, dtype=np.float32)[:, None] - np.float32(vc)
    rho = np.sqrt(du * du + dv * dv) * (zc / fx)
    tr, sr = np.float32(tip_radius), np.float32(shaft_radius)
    sphere = np.where(rho < tr, zc - np.sqrt(np.maximum(tr * tr - rho * rho, 0)), np.inf)
    eu, ev = np.float32(ue - uc), np.float32(ve - vc)
    s = np.clip((du * eu + dv * ev) / (eu * eu + ev * ev + 1e-6), 0.0, 1.0)
    zs = zc + s * (ze - zc)
    pu, pv = du - s * eu, dv - s * ev
    dist = np.sqrt(pu * pu + pv * pv) * zs / fx
    shaft = np.where(dist < sr, zs - np.sqrt(np.maximum(sr * sr - dist * dist, 0)), np.inf)
    on_tip = sphere <= shaft
    nz = np.where(
        on_tip, np.sqrt(np.maximum(1 - (rho / tr) ** 2, 0)), np.sqrt(np.maximum(1 - (dist / sr) ** 2, 0))
    )
    return box, np.minimum(sphere, shaft), nz, on_tip


def shade_tool(nz: np.ndarray, on_tip: np.ndarray, tip_colour, shaft_colour) -> np.ndarray:
    """Metal-like shading of a tool patch from its normal's camera share: diffuse + a sharp highlight."""
    base = np.where(on_tip[..., None], np.float32(tip_colour), np.float32(shaft_colour))
    img = base * (0.25 + 0.75 * nz)[..., None] + (0.6 * nz**24)[..., None]
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)


def projector_shadow(cam: Camera, tool_mask: np.ndarray, tool_z: float, surface_z: float) -> int:
    """Width in pixels of the depth shadow a tool casts along +u (structured-light projector parallax)."""
    return max(int(round(PROJECTOR_BASELINE * cam.fx * (1.0 / tool_z - 1.0 / surface_z))), 0)


def depth_sensor(
    depth_m: np.ndarray, invalid: np.ndarray, rng: np.random.Generator | None, sigma: float = KINECT_SIGMA
) -> np.ndarray:
    """Depth as a consumer RGB-D camera gives it: uint16 mm, Gaussian noise sigma * Z^2, invalid pixels 0.

    ``rng`` None → an ideal sensor (no noise, no holes, only the mm quantisation).
    """
    z = depth_m.astype(np.float32)
    if rng is not None:
        noise = rng.standard_normal(size=z.shape, dtype=np.float32)
        z = z + noise * (np.float32(sigma) * z * z)
    mm = np.clip(np.rint(z * np.float32(1000.0)), 1, 65535).astype(np.uint16)
    if rng is not None:
        mm[invalid] = 0
    return mm

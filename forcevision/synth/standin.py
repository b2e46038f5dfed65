"""A small, fast, learnable procedural stand-in for a synthetic RGB-D + force benchmark (tool pressing tissue).

Scene: a textured, slightly tilted and bumpy tissue surface seen from above by a static pinhole camera at
~0.78 m, with the depth grid placed like the reference code's 151x151 crop of a Kinect-v1 image (so the
reference point-cloud normalisation fits it too); one spherical-tipped tool on a shaft moves along a smooth
random path. After a rest period (tool hovering) it performs press-hold-release events of random depth.

Force: indentation delta >= 0 gives the elastic Hertz-like response Fe = k * delta**1.5, passed through a
quasi-linear viscoelastic standard linear solid with one Prony term, G(t) = g_inf + g1 * exp(-t / tau),
G(0) = 1, so force depends on the indentation history (loading > unloading at equal indentation). The
sensor reads z = rest_bias - F + noise (pressing is negative, as in the real data).

Visible cues: a Gaussian dimple in the depth map whose depth equals the indentation at the tip, and
shading (diffuse, specular, cavity darkening) around it in RGB, so force can be learned from images.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from forcevision.data.recording import GAO2018_INTRINSICS, Intrinsics, Recording

FPS = 30.0
NOISE_N = 0.0125  # sensor noise sigma (N)
REFERENCE_CROP = 151  # the reference crop size the Kinect-style intrinsics refer to


@dataclass(frozen=True)
class TissuePreset:
    """Material, appearance and motion parameters of one stand-in tissue."""

    name: str
    k: float  # Hertz-like stiffness, N / m**1.5 (at force_scale 1)
    g1: float  # relaxing fraction of the instantaneous modulus (0 = elastic)
    tau: float  # Prony time constant, s
    depth_range_mm: tuple[float, float]  # range of the indentation depth of a press
    sigma_mm: float  # dimple width at zero indentation
    colour_dark: tuple[float, float, float]
    colour_light: tuple[float, float, float]
    specular: float
    shininess: float


PRESETS: dict[str, TissuePreset] = {
    "liver": TissuePreset(
        name="liver",
        k=5.0e4,
        g1=0.6,
        tau=0.5,
        depth_range_mm=(4.0, 14.0),
        sigma_mm=11.0,
        colour_dark=(0.22, 0.04, 0.04),
        colour_light=(0.52, 0.14, 0.11),
        specular=0.35,
        shininess=32.0,
    ),
    "phantom": TissuePreset(
        name="phantom",
        k=1.1e5,
        g1=0.05,
        tau=0.5,
        depth_range_mm=(3.0, 10.0),
        sigma_mm=8.0,
        colour_dark=(0.72, 0.55, 0.46),
        colour_light=(0.88, 0.76, 0.66),
        specular=0.10,
        shininess=8.0,
    ),
}

TOOL_RADIUS = 0.004  # m, spherical tip
SHAFT_RADIUS = 0.003  # m
SHAFT_LENGTH = 0.15  # m


def qlv_force(indentation_m: np.ndarray, dt: float, k: float, g1: float, tau: float) -> np.ndarray:
    """Force (N, >= 0) of a Hertz-like (k * delta**1.5) standard linear solid for an indentation history.

    Quasi-linear viscoelasticity with one Prony term: F = g_inf * Fe + h, where the relaxing part h obeys
    dh/dt = g1 * dFe/dt - h / tau (exact recursion for Fe linear within a step). Loading is stiffer than
    unloading; at constant indentation the force relaxes to g_inf * Fe with time constant tau.
    """
    delta = np.maximum(np.asarray(indentation_m, dtype=np.float64), 0.0)
    fe = k * delta**1.5
    a = np.exp(-dt / tau)
    b = g1 * tau / dt * (1.0 - a)
    dfe = np.diff(fe, prepend=0.0)
    h = np.empty_like(fe)
    acc = 0.0
    for i, d in enumerate(dfe):
        acc = a * acc + b * d
        h[i] = acc
    return np.maximum((1.0 - g1) * fe + h, 0.0)


def standin_intrinsics(depth_size: int) -> Intrinsics:
    """Depth-grid intrinsics: the reference code's Kinect-style constants, scaled to ``depth_size``."""
    s = depth_size / REFERENCE_CROP
    fx, fy, cx, cy = GAO2018_INTRINSICS
    return Intrinsics(fx * s, fy * s, cx * s, cy * s)


def _smooth_noise(rng: np.random.Generator, size: int, scales: tuple[float, ...], weights: tuple[float, ...]):
    """Isotropic smooth noise [size, size], zero mean and unit std: blurred white noise, one octave per scale
    (Gaussian sigma as a fraction of the image size)."""
    out = np.zeros((size, size), np.float32)
    for sc, w in zip(scales, weights, strict=True):
        white = rng.standard_normal((size, size)).astype(np.float32)
        octave = cv2.GaussianBlur(white, (0, 0), sigmaX=max(sc * size, 0.5), borderType=cv2.BORDER_REFLECT)
        out += w * octave / (octave.std() + 1e-8)
    out -= out.mean()
    return out / (out.std() + 1e-8)


def _ease(x: np.ndarray) -> np.ndarray:
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0.0, 1.0))


def _height_profile(rng: np.random.Generator, n: int, n_rest: int, preset: TissuePreset) -> np.ndarray:
    """Tip height above the undeformed surface per frame (m); negative = indentation."""
    hover = rng.uniform(0.012, 0.025)
    knots_t = [0.0, n_rest / FPS]
    knots_h = [hover, hover]
    t = n_rest / FPS
    end = n / FPS
    lo, hi = preset.depth_range_mm
    while t < end:
        d = rng.uniform(lo, hi) * 1e-3
        for dur, h in (
            (rng.uniform(0.25, 0.45), 0.0),  # descend to contact
            (rng.uniform(0.4, 1.0), -d),  # press
            (rng.uniform(0.2, 0.7), -d),  # hold
            (rng.uniform(0.4, 1.0), 0.0),  # release
            (rng.uniform(0.25, 0.45), hover),  # lift
            (rng.uniform(0.2, 0.6), hover),  # pause
        ):
            t += dur
            knots_t.append(t)
            knots_h.append(h)
    kt, kh = np.asarray(knots_t), np.asarray(knots_h)
    ts = np.arange(n) / FPS
    seg = np.clip(np.searchsorted(kt, ts, side="right") - 1, 0, len(kt) - 2)
    frac = (ts - kt[seg]) / (kt[seg + 1] - kt[seg])
    return kh[seg] + (kh[seg + 1] - kh[seg]) * _ease(frac)


class _Grid:
    """Per-pixel geometry of the undeformed surface on one image grid (rgb or depth)."""

    def __init__(self, size: int, intr: Intrinsics, surf: dict, bump: np.ndarray):
        self.size, self.intr = size, intr
        xt = ((np.arange(size, dtype=np.float32) - intr.cx) / intr.fx)[None, :]
        yt = ((np.arange(size, dtype=np.float32) - intr.cy) / intr.fy)[:, None]
        z_plane = (surf["z0"] - surf["a"] * surf["xc"] - surf["b"] * surf["yc"]) / (
            1.0 - surf["a"] * xt - surf["b"] * yt
        )
        self.bump = (cv2.resize(bump, (size, size), interpolation=cv2.INTER_LINEAR) * surf["bump"]).astype(
            np.float32
        )
        self.z = (z_plane + self.bump).astype(np.float32)
        self.x = (xt * self.z).astype(np.float32)
        self.y = (yt * self.z).astype(np.float32)
        # surface slope dZ/dX, dZ/dY (metric) of the static surface
        gz_v, gz_u = np.gradient(self.z)
        gx_u = np.gradient(self.x, axis=1)
        gy_v = np.gradient(self.y, axis=0)
        self.dzdx = (gz_u / gx_u).astype(np.float32)
        self.dzdy = (gz_v / gy_v).astype(np.float32)
        self.u = np.arange(size, dtype=np.float32)
        self.v = np.arange(size, dtype=np.float32)

    def _box(self, u: float, v: float, ru: float, rv: float) -> tuple[slice, slice] | None:
        u0, u1 = max(int(np.floor(u - ru)), 0), min(int(np.ceil(u + ru)) + 1, self.size)
        v0, v1 = max(int(np.floor(v - rv)), 0), min(int(np.ceil(v + rv)) + 1, self.size)
        if u0 >= u1 or v0 >= v1:
            return None
        return slice(v0, v1), slice(u0, u1)

    def _project(self, p: np.ndarray) -> tuple[float, float]:
        return self.intr.fx * p[0] / p[2] + self.intr.cx, self.intr.fy * p[1] / p[2] + self.intr.cy

    def dimple(self, tip: np.ndarray, delta: float, sigma: float):
        """Region around the tip where the dimple matters: (box, depth, dZ/dX, dZ/dY, dimple) or None."""
        if delta <= 1e-6:
            return None
        u, v = self._project(tip)
        r = 3.5 * sigma / tip[2]
        box = self._box(u, v, r * self.intr.fx, r * self.intr.fy)
        if box is None:
            return None
        dx = self.x[box] - np.float32(tip[0])
        dy = self.y[box] - np.float32(tip[1])
        s2 = np.float32(sigma * sigma)
        dimple = np.float32(delta) * np.exp(-(dx * dx + dy * dy) / (2 * s2))
        return (
            box,
            self.z[box] + dimple,
            self.dzdx[box] - dimple * dx / s2,
            self.dzdy[box] - dimple * dy / s2,
            dimple,
        )

    def tool(self, centre: np.ndarray, end: np.ndarray):
        """The tool (spherical tip at ``centre``, shaft to ``end``): (box, depth or inf, shade) or None."""
        uc, vc = self._project(centre)
        ue, ve = self._project(end)
        pad = max(TOOL_RADIUS, SHAFT_RADIUS) * self.intr.fx / min(centre[2], end[2]) + 1
        box = self._box((uc + ue) / 2, (vc + ve) / 2, abs(ue - uc) / 2 + pad, abs(ve - vc) / 2 + pad)
        if box is None:
            return None
        fx = np.float32(self.intr.fx)
        zc, ze = np.float32(centre[2]), np.float32(end[2])
        du = self.u[box[1]][None, :] - np.float32(uc)
        dv = self.v[box[0]][:, None] - np.float32(vc)
        rho = np.sqrt(du * du + dv * dv) * (zc / fx)
        sphere = np.where(rho < TOOL_RADIUS, zc - np.sqrt(np.maximum(TOOL_RADIUS**2 - rho * rho, 0)), np.inf)
        eu, ev = np.float32(ue - uc), np.float32(ve - vc)
        s = np.clip((du * eu + dv * ev) / (eu * eu + ev * ev + 1e-6), 0.0, 1.0)
        zs = zc + s * (ze - zc)
        pu, pv = du - s * eu, dv - s * ev
        dist = np.sqrt(pu * pu + pv * pv) * zs / fx
        shaft = np.where(
            dist < SHAFT_RADIUS, zs - np.sqrt(np.maximum(SHAFT_RADIUS**2 - dist * dist, 0)), np.inf
        )
        on_sphere = sphere <= shaft
        shade = np.where(
            on_sphere,
            np.sqrt(np.maximum(1 - (rho / TOOL_RADIUS) ** 2, 0)),
            np.sqrt(np.maximum(1 - (dist / SHAFT_RADIUS) ** 2, 0)),
        )
        return box, np.minimum(sphere, shaft), shade


class _Shader:
    """Lambertian + Blinn-Phong shading of the tissue, darkened inside the dimple (a cavity cue)."""

    def __init__(self, albedo: np.ndarray, preset: TissuePreset):
        light = np.array([0.35, -0.45, -1.0], np.float32)
        self.light = light / np.linalg.norm(light)
        half = self.light + np.array([0, 0, -1], np.float32)
        self.half = half / np.linalg.norm(half)
        self.albedo = albedo
        self.specular = np.float32(preset.specular)
        self.squarings = int(round(np.log2(preset.shininess)))  # shininess 2**n by repeated squaring

    def __call__(self, box, dzdx: np.ndarray, dzdy: np.ndarray, dimple: np.ndarray | None) -> np.ndarray:
        inv = 1.0 / np.sqrt(dzdx * dzdx + dzdy * dzdy + 1.0)
        # normal towards the camera: (dZ/dX, dZ/dY, -1) / norm
        ndl = np.maximum((dzdx * self.light[0] + dzdy * self.light[1] - self.light[2]) * inv, 0.0)
        spec = np.maximum((dzdx * self.half[0] + dzdy * self.half[1] - self.half[2]) * inv, 0.0)
        for _ in range(self.squarings):
            spec = spec * spec
        diffuse = 0.2 + 0.75 * ndl
        if dimple is not None:
            diffuse = diffuse * (1.0 - np.minimum(dimple * (0.45 / 0.02), 0.45))
        img = self.albedo[box] * diffuse[..., None] + (self.specular * spec)[..., None]
        return np.clip(img * 255.0, 0, 255).astype(np.uint8)


def _make_recording(
    preset: TissuePreset,
    view: int,
    seed: int,
    frames: int,
    rgb_size: int,
    depth_size: int,
    force_scale: float,
) -> Recording:
    rng = np.random.default_rng([seed, view, list(PRESETS).index(preset.name)])
    n = frames
    n_rest = int(round(0.25 * n))
    dt = 1.0 / FPS
    intr_d = standin_intrinsics(depth_size)
    s_rgb = rgb_size / depth_size
    intr_c = Intrinsics(intr_d.fx * s_rgb, intr_d.fy * s_rgb, intr_d.cx * s_rgb, intr_d.cy * s_rgb)

    # --- static scene: surface (tilt, bumps) and texture -----------------------------------------------------
    z0 = rng.uniform(0.76, 0.79)
    mid = (REFERENCE_CROP - 1) / 2 / REFERENCE_CROP * depth_size
    xc = (mid - intr_d.cx) / intr_d.fx * z0
    yc = (mid - intr_d.cy) / intr_d.fy * z0
    surf = {"z0": z0, "xc": xc, "yc": yc, "a": rng.uniform(-0.12, 0.12), "b": rng.uniform(-0.12, 0.12)}
    surf["bump"] = 0.002
    bump = _smooth_noise(rng, 64, (0.15, 0.06), (1.0, 0.4))
    gd = _Grid(depth_size, intr_d, surf, bump)
    gc = _Grid(rgb_size, intr_c, surf, bump)
    mottle = _smooth_noise(rng, rgb_size, (0.08, 0.03, 0.008), (1.0, 0.6, 0.25))
    mottle = np.clip(0.5 + 0.3 * mottle, 0, 1)[..., None]
    albedo = (np.asarray(preset.colour_dark, np.float32) * (1 - mottle)) + np.asarray(
        preset.colour_light, np.float32
    ) * mottle

    # --- tool motion -------------------------------------------------------------------------------------
    height = _height_profile(rng, n, n_rest, preset)
    delta = np.maximum(-height, 0.0)
    contact = np.clip((0.004 - height) / 0.004, 0, 1)  # 1 in contact, 0 when >= 4 mm above
    clock = np.cumsum(1.0 - 0.85 * contact) * dt  # lateral motion slows down in contact
    freqs = rng.uniform(0.04, 0.25, size=(2, 3))
    phases = rng.uniform(0, 2 * np.pi, size=(2, 3))
    amps = rng.uniform(0.3, 1.0, size=(2, 3))
    amps *= 0.05 / amps.sum(axis=1, keepdims=True)
    lat = (amps[None] * np.sin(2 * np.pi * freqs[None] * clock[:, None, None] + phases[None])).sum(-1)
    tip_xy = np.stack([xc + lat[:, 0], yc + lat[:, 1]], axis=1)
    # undeformed surface depth under the tip: the plane plus the bump at the tip's depth pixel
    z_plane = z0 + surf["a"] * (tip_xy[:, 0] - xc) + surf["b"] * (tip_xy[:, 1] - yc)
    uu = np.clip(np.rint(intr_d.fx * tip_xy[:, 0] / z_plane + intr_d.cx).astype(int), 0, depth_size - 1)
    vv = np.clip(np.rint(intr_d.fy * tip_xy[:, 1] / z_plane + intr_d.cy).astype(int), 0, depth_size - 1)
    z_surf = z_plane + gd.bump[vv, uu]
    tip = np.column_stack([tip_xy, z_surf - height])  # bottom point of the spherical tip
    theta = rng.uniform(0, 2 * np.pi)  # shaft azimuth
    alpha = np.deg2rad(rng.uniform(40, 60))  # shaft elevation
    axis = np.array([np.cos(alpha) * np.cos(theta), np.cos(alpha) * np.sin(theta), -np.sin(alpha)])
    centre = tip - np.array([0.0, 0.0, TOOL_RADIUS])
    end = centre + SHAFT_LENGTH * axis
    sigma = preset.sigma_mm * 1e-3 + 0.5 * delta

    # --- force ---------------------------------------------------------------------------------------------
    k = preset.k * force_scale * rng.uniform(0.9, 1.1)
    force_mag = qlv_force(delta, dt, k, preset.g1, preset.tau)
    bias = np.array([rng.normal(0.0, 0.05), rng.normal(0.05, 0.05), rng.normal(1.96, 0.1)])
    shear = 0.04 * np.array([np.cos(theta), np.sin(theta)])
    force = np.empty((n, 3), np.float32)
    force[:, 0] = bias[0] + shear[0] * force_mag
    force[:, 1] = bias[1] + shear[1] * force_mag
    force[:, 2] = bias[2] - force_mag
    force += rng.normal(0.0, NOISE_N, size=(n, 3)).astype(np.float32)

    # --- render: a static background once, then per frame only the regions of the dimple and the tool ------
    shader = _Shader(albedo, preset)
    full = (slice(None), slice(None))
    rgb = np.empty((n, rgb_size, rgb_size, 3), np.uint8)
    rgb[:] = shader(full, gc.dzdx, gc.dzdy, None)
    depth_m = np.empty((n, depth_size, depth_size), np.float32)
    depth_m[:] = gd.z
    for i in range(n):
        d = gd.dimple(tip[i], delta[i], sigma[i])
        if d is not None:
            depth_m[i][d[0]] = d[1]
        tl = gd.tool(centre[i], end[i])
        if tl is not None:
            np.minimum(depth_m[i][tl[0]], tl[1], out=depth_m[i][tl[0]])
        d = gc.dimple(tip[i], delta[i], sigma[i])
        if d is not None:
            rgb[i][d[0]] = shader(d[0], d[2], d[3], d[4])
        tl = gc.tool(centre[i], end[i])
        if tl is not None:
            box, tz, shade = tl
            col = (0.07 + 0.16 * shade + 0.3 * shade**12) * 255.0
            mask = np.isfinite(tz)
            rgb[i][box][mask] = np.clip(col[mask], 0, 255).astype(np.uint8)[:, None]
    depth_mm = depth_m * np.float32(1000.0)
    depth_mm += rng.standard_normal(size=depth_mm.shape, dtype=np.float32) * np.float32(0.4)
    depth = np.clip(np.rint(depth_mm), 1, 65535).astype(np.uint16)

    t0 = 1_600_000_000_000_000_000 + int(seed) * 10**12 + view * 10**10
    jitter = rng.integers(-2_000_000, 2_000_000, size=n)
    t = t0 + np.rint(np.arange(n) * 1e9 / FPS).astype(np.int64) + jitter
    vel = np.gradient(tip, dt, axis=0)
    state = np.concatenate([tip, vel], axis=1).astype(np.float32)
    meta = {
        "generator": "standin",
        "preset": preset.name,
        "view": view,
        "seed": seed,
        "stiffness": float(k),
        "g1": preset.g1,
        "tau": preset.tau,
        "rest_bias": bias.tolist(),
        "rest_frames": n_rest,
        "fps": FPS,
        "force_scale": force_scale,
        "shaft_azimuth": float(theta),
        "tool_radius": TOOL_RADIUS,
        "dimple_sigma_m": preset.sigma_mm * 1e-3,
        "state_fields": ["x", "y", "z", "vx", "vy", "vz"],
    }
    return Recording(
        name=f"standin-{preset.name}-{seed}-{view}",
        rgb=rgb,
        depth=depth,
        force=force,
        t=t.astype(np.int64),
        intrinsics=intr_d,
        depth_scale=0.001,
        force_axis=2,
        state=state,
        meta=meta,
    )


def generate_standin(
    preset: str = "liver",
    n_recordings: int = 3,
    frames: int = 300,
    seed: int = 0,
    rgb_size: int = 224,
    depth_size: int = 151,
    force_scale: float = 1.0,
) -> list[Recording]:
    """Generate ``n_recordings`` deterministic stand-in recordings (one view each) of a tissue preset.

    ``preset`` is "liver" (soft, strongly viscoelastic, up to ~60 N) or "phantom" (stiffer, nearly
    elastic, up to ~100 N); ``force_scale`` scales the stiffness. Frames are ~30 fps.
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown stand-in preset {preset!r}; valid: {', '.join(PRESETS)}")
    if frames < 8:
        raise ValueError(f"frames must be >= 8, got {frames}")
    return [
        _make_recording(PRESETS[preset], view, seed, frames, rgb_size, depth_size, force_scale)
        for view in range(n_recordings)
    ]

"""The synthetic RGB-D + force benchmark: recordings of instruments pressing a specimen on a force plate.

Each recording: one preset (phantom or liver), one viewpoint, one instrument kind; after a rest period the
tool tips press, hold (and sometimes slide), release and lift along random smooth trajectories. Force comes
from forcevision.synth.physics (Hertz + bonded-layer correction + QLV), images from forcevision.synth.render.
Everything is drawn from numpy generators seeded by (seed, recording index, preset), so a seed fixes the data.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from forcevision.data.recording import Recording
from forcevision.synth.physics import (
    hertz_force,
    lateral_drag,
    lateral_path,
    press_schedule,
    qlv_response,
    sensor_reading,
)
from forcevision.synth.presets import PRESETS, TOOLS, TissuePreset, Tool, get_preset
from forcevision.synth.render import (
    GRAZING_COS,
    VIEWS,
    Camera,
    Field,
    SurfaceView,
    cameras,
    depth_sensor,
    projector_shadow,
    shade_tool,
    smooth_noise,
    tool_patch,
    view_pose,
)
from forcevision.utils.progress import progress_bar

FPS = 30.0
REST_FRACTION = 0.1  # share of frames at rest before the first press (the real sample rests 27%: ~190 of 700)
FIELD_EXTENT = 0.16  # m, half width of the specimen-frame grid
FIELD_SIZE = 320
PLATE_COLOUR = (0.55, 0.56, 0.58)
EDGE_JUMP = 0.008  # m, depth step between neighbours that the sensor drops (edge holes)
#: called per recording with its scene (field, pose, preset, cam_c), per-frame contacts and tools
SceneHook = Callable[[object, list, list], None]


def make_field(rng: np.random.Generator, preset: TissuePreset) -> Field:
    """Specimen height and albedo: a blob of ``thickness`` with a wobbly outline and relief on a grey plate."""
    g = FIELD_SIZE
    ax = np.linspace(-FIELD_EXTENT, FIELD_EXTENT, g)
    xx, yy = np.meshgrid(ax, ax)
    rho, phi = np.hypot(xx, yy), np.arctan2(yy, xx)
    k = np.arange(1, 5)
    outline = 0.085 * (
        1
        + (
            rng.uniform(0.02, 0.08, 4)[:, None, None]
            * np.cos(k[:, None, None] * phi + rng.uniform(0, 6.3, 4)[:, None, None])
        ).sum(0)
    )
    edge = np.clip((outline - rho) / 0.005, 0.0, 1.0)
    edge = edge * edge * (3 - 2 * edge)
    relief = smooth_noise(rng, g, (0.05, 0.02), (1.0, 0.5))
    height = (preset.thickness * edge + preset.bump * relief * edge).astype(np.float32)
    scales = tuple(s / (2 * FIELD_EXTENT) for s in preset.mottle_scales)
    mottle = smooth_noise(rng, g, scales, tuple(0.6**i for i in range(len(scales))))
    m = np.clip(0.5 + 0.28 * mottle, 0, 1)[..., None]
    tissue = (
        np.asarray(preset.colour_dark, np.float32) * (1 - m) + np.asarray(preset.colour_light, np.float32) * m
    )
    plate = (
        np.asarray(PLATE_COLOUR, np.float32) * (1 + 0.05 * smooth_noise(rng, g, (0.01,), (1.0,)))[..., None]
    )
    e = edge[..., None].astype(np.float32)
    albedo = (tissue * e + plate * (1 - e)).astype(np.float32)
    return Field(height=height, albedo=albedo, extent=FIELD_EXTENT)


def _static_invalid(vd: SurfaceView, preset: TissuePreset) -> np.ndarray:
    """Depth holes of the static scene: grazing views, depth edges and glare spots."""
    z = vd.z
    jump = np.zeros(z.shape, bool)
    jump[:, 1:] |= np.abs(np.diff(z, axis=1)) > EDGE_JUMP
    jump[1:, :] |= np.abs(np.diff(z, axis=0)) > EDGE_JUMP
    return jump | (vd.cos_view < GRAZING_COS) | (vd.spec0 > preset.specular_dropout)


class _Scene:
    """One recording's static scene: the field and the two camera grids' views of it."""

    def __init__(
        self, rng: np.random.Generator, preset: TissuePreset, view: int, rgb_size: int, depth_size: int
    ):
        self.preset = preset
        self.field = make_field(rng, preset)
        self.cam_d, self.cam_c = cameras(depth_size, rgb_size)
        self.pose = view_pose(view, self.cam_d)
        self.vd = SurfaceView(self.cam_d, self.pose, self.field, preset.specular, preset.shininess)
        self.vc = SurfaceView(self.cam_c, self.pose, self.field, preset.specular, preset.shininess)
        self.invalid0 = _static_invalid(self.vd, preset)

    def surface_height(self, xy: np.ndarray) -> np.ndarray:
        """Undeformed surface height (m) at specimen points [..., 2]."""
        f = self.field
        x = xy[..., 0].reshape(1, -1).astype(np.float32)
        y = xy[..., 1].reshape(1, -1).astype(np.float32)
        return f.sample(f.height, x, y).reshape(xy.shape[:-1]).astype(np.float64)

    def render(
        self,
        contacts: Sequence[Sequence[tuple[np.ndarray, float, float, float]]],
        tools: Sequence[Sequence[tuple[np.ndarray, np.ndarray, Tool]]],
        sensor: np.random.Generator | None,
        progress: Callable[[int], None] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """RGB uint8 [n,H,W,3] and depth uint16 [n,h,w] for per-frame contacts [(tip xy, delta, R, taper)] and
        tools [(tip centre, shaft end, Tool)] in camera coordinates; ``sensor`` None → ideal depth."""
        n = len(contacts)
        vd, vc = self.vd, self.vc
        rgb = np.empty((n, *vc.rgb0.shape), np.uint8)
        rgb[:] = vc.rgb0
        depth = np.empty((n, *vd.z.shape), np.float32)
        depth[:] = vd.z
        invalid = np.empty(depth.shape, bool)
        invalid[:] = self.invalid0
        dropout = self.preset.specular_dropout
        for i in range(n):
            d = vd.dimple(list(contacts[i]), shade=sensor is not None)
            if d is not None:
                depth[i][d[0]] = d[1]
                if sensor is not None:
                    invalid[i][d[0]] = d[3] > dropout
            c = vc.dimple(list(contacts[i]))
            if c is not None:
                rgb[i][c[0]] = c[2]
            for centre, end, tool in tools[i]:
                tl = tool_patch(self.cam_d, centre, end, tool.tip_radius, tool.shaft_radius)
                if tl is not None:
                    box, tz, _, _ = tl
                    patch = depth[i][box]
                    mask = tz < patch
                    patch[mask] = tz[mask]
                    if sensor is not None and mask.any():
                        self._tool_holes(
                            invalid[i], box, mask, float(tz[mask].min()), float(vd.z[box].mean())
                        )
                tl = tool_patch(self.cam_c, centre, end, tool.tip_radius, tool.shaft_radius)
                if tl is not None:
                    box, tz, nz, on_tip = tl
                    mask = np.isfinite(tz)
                    img = shade_tool(nz, on_tip, tool.tip_colour, tool.shaft_colour)
                    rgb[i][box][mask] = img[mask]
            if progress is not None:
                progress(1)
        return rgb, depth_sensor(depth, invalid, sensor)

    def _tool_holes(self, inv: np.ndarray, box, mask: np.ndarray, tool_z: float, surf_z: float) -> None:
        """Mark the tool's silhouette edge and its projector shadow (+u side) as invalid depth."""
        (vs, us), w = box, self.cam_d.size
        k = projector_shadow(self.cam_d, mask, tool_z, surf_z)
        for s in range(1, k + 1):
            u0, u1 = us.start + s, min(us.stop + s, w)
            if u0 >= u1:
                break
            inv[vs, u0:u1] |= mask[:, : u1 - u0]
        inv[box] &= ~mask  # the tool itself is seen
        edge = np.zeros_like(mask)
        edge[:, 1:] |= mask[:, 1:] != mask[:, :-1]
        edge[1:, :] |= mask[1:, :] != mask[:-1, :]
        inv[box] |= edge


def _trajectories(
    rng: np.random.Generator, scene: _Scene, n: int, n_rest: int, n_tools: int, tool: Tool
) -> dict[str, np.ndarray]:
    """Per tool [n_tools, n, ...]: tip xy, tip height above the surface, indentation, slide flag, shaft axis."""
    p = scene.preset
    out: dict[str, list] = {"xy": [], "height": [], "delta": [], "slide": [], "axis": []}
    base = rng.uniform(-0.012, 0.012, 2)
    away = rng.uniform(0, 2 * np.pi)
    for j in range(n_tools):
        start = n_rest / FPS + (0 if j == 0 else rng.uniform(0.3, 1.5))
        height, slide = press_schedule(rng, n, FPS, n_rest, p.depth_max, p.depth_shape, start=start)
        centre = base + (0 if j == 0 else 0.045) * np.array([np.cos(away), np.sin(away)])
        xy = lateral_path(rng, height, slide, FPS, tuple(centre), extent=0.03)
        theta = away + np.pi * j + rng.uniform(-0.6, 0.6)  # shafts come from opposite sides
        alpha = np.deg2rad(rng.uniform(45, 65))
        out["xy"].append(xy)
        out["height"].append(height)
        out["delta"].append(np.maximum(-height, 0.0))
        out["slide"].append(slide)
        out["axis"].append(
            np.array([np.cos(alpha) * np.cos(theta), np.cos(alpha) * np.sin(theta), np.sin(alpha)])
        )
    return {k: np.asarray(v) for k, v in out.items()}


def _make_recording(
    preset: TissuePreset,
    index: int,
    view: int,
    tool: Tool,
    seed: int,
    frames: int,
    rgb_size: int,
    depth_size: int,
    n_tools: int,
    noise: bool,
    force_scale: float,
    rest_fraction: float,
    progress: Callable[[int], None] | None,
    on_scene: SceneHook | None = None,
) -> Recording:
    rng = np.random.default_rng([seed, index, list(PRESETS).index(preset.name)])
    n, dt = frames, 1.0 / FPS
    n_rest = int(round(rest_fraction * n))
    scene = _Scene(rng, preset, view, rgb_size, depth_size)
    tr = _trajectories(rng, scene, n, n_rest, n_tools, tool)
    youngs = preset.youngs * float(np.exp(rng.normal(0.0, preset.stiffness_spread)))
    thickness = np.maximum(scene.surface_height(tr["xy"]), 0.005)  # [n_tools, n]

    # --- force: Hertz + bonded layer per tool, QLV over time, summed on the plate sensor ---------------------
    chi_fe = [
        hertz_force(tr["delta"][j], tool.tip_radius, youngs, preset.poisson, float(np.median(thickness[j])))
        for j in range(n_tools)
    ]
    per_tool = qlv_response(np.stack(chi_fe, axis=1), dt, preset.prony_g, preset.prony_tau)  # [n, n_tools]
    normal = per_tool.sum(axis=1)
    bias = np.array([rng.normal(0.0, 0.05), rng.normal(0.05, 0.05), rng.normal(1.96, 0.1)])
    sensor_rng = np.random.default_rng([seed, index, 99]) if noise else None
    force = np.empty((n, 3), np.float32)
    vel_xy = np.gradient(tr["xy"], dt, axis=1)  # [n_tools, n, 2]
    speed = np.linalg.norm(vel_xy, axis=-1, keepdims=True)
    friction = 0.3 * (
        tr["slide"][..., None] * vel_xy / np.maximum(speed, 1e-6)
    )  # mu * direction while sliding
    tilt = 0.05 * tr["axis"][:, None, :2]
    shear = ((friction + tilt) * per_tool.T[..., None]).sum(axis=0)  # [n, 2]
    shear = shear + lateral_drag(per_tool.T, vel_xy).sum(axis=0)
    for k in range(2):
        force[:, k] = sensor_reading(-shear[:, k], bias[k], sensor_rng)
    force[:, 2] = sensor_reading(normal, bias[2], sensor_rng)

    # --- geometry in camera coordinates, then render ---------------------------------------------------------
    surf = scene.surface_height(tr["xy"])
    bottom = np.concatenate([tr["xy"], (surf + tr["height"])[..., None]], axis=-1)  # [n_tools, n, 3] specimen
    centre_s = bottom + np.array([0.0, 0.0, tool.tip_radius])
    end_s = centre_s + tool.shaft_length * tr["axis"][:, None, :]
    centre_c, end_c = (scene.pose.to_camera(a) for a in (centre_s, end_s))
    taper = 0.6 * preset.thickness
    contacts = [
        [(tr["xy"][j, i], float(tr["delta"][j, i]), tool.tip_radius, taper) for j in range(n_tools)]
        for i in range(n)
    ]
    tools = [[(centre_c[j, i], end_c[j, i], tool) for j in range(n_tools)] for i in range(n)]
    rgb, depth = scene.render(
        contacts, tools, np.random.default_rng([seed, index, 98]) if noise else None, progress
    )
    if on_scene is not None:  # e.g. forcevision.synth.stereo renders a second camera of the same frames
        on_scene(scene, contacts, tools)

    t0 = 1_600_000_000_000_000_000 + int(seed) * 10**12 + index * 10**10
    jitter = rng.integers(-2_000_000, 2_000_000, size=n)
    t = t0 + np.rint(np.arange(n) * 1e9 / FPS).astype(np.int64) + jitter
    # robot kinematics live in the robot's base frame, registered to the plate, not in the camera's
    vel = np.gradient(bottom, dt, axis=1)
    # per tool: tip position, velocity and the shaft's unit axis (the robot knows its tool's orientation)
    axis = np.broadcast_to(tr["axis"][:, None, :], bottom.shape)
    state = np.concatenate(
        [np.concatenate([bottom[j], vel[j], axis[j]], axis=1) for j in range(n_tools)], axis=1
    )
    fields = list(synthetic_state_fields(n_tools))
    meta = {
        "generator": "synth",
        "preset": preset.name,
        "index": index,
        "view": view,
        "seed": seed,
        "tool": tool.name,
        "n_tools": n_tools,
        "stiffness": youngs,
        "poisson": preset.poisson,
        "thickness": preset.thickness,
        "prony_g": list(preset.prony_g),
        "prony_tau": list(preset.prony_tau),
        "force_scale": force_scale,
        "rest_bias": bias.tolist(),
        "rest_frames": n_rest,
        "elastic": not any(preset.prony_g),
        "fps": FPS,
        "noise": noise,
        "tool_radius": tool.tip_radius,
        "max_indentation": float(tr["delta"].max()),
        "rgb_intrinsics": [scene.cam_c.fx, scene.cam_c.fy, scene.cam_c.cx, scene.cam_c.cy],
        "camera_from_specimen": {"origin": scene.pose.origin.tolist(), "axes": scene.pose.axes.tolist()},
        "state_fields": fields,
        "state_frame": "plate (m, m/s; z up from the plate, the robot base registered to it): bottom point of "
        "each tool tip, its velocity, and the unit axis of its shaft (tip to handle)",
    }
    return Recording(
        name=f"synth-{preset.name}-{seed}-{index}",
        rgb=rgb,
        depth=depth,
        force=force,
        t=t.astype(np.int64),
        intrinsics=scene.cam_d.intrinsics,
        depth_scale=0.001,
        force_axis=2,
        state=state.astype(np.float32),
        meta=meta,
    )


#: one tool's robot state: tip (bottom point), its velocity and the shaft's unit axis (tip to handle)
STATE_BLOCK = ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")


def synthetic_state_fields(n_tools: int) -> tuple[str, ...]:
    """The names of the synthetic robot state's columns (``meta.state_fields``) for ``n_tools`` tools."""
    return tuple(f"{a}{j}" for j in range(n_tools) for a in STATE_BLOCK)


def recording_plan(n_recordings: int, views: Sequence[int] | None = None) -> list[tuple[int, int, str]]:
    """(index, view, tool) per recording: views cycle fastest, tools alternate so each view sees both."""
    vs = list(range(len(VIEWS))) if views is None else [int(v) for v in views]
    for v in vs:
        if not 0 <= v < len(VIEWS):
            raise ValueError(f"views: {v} is not a viewpoint; valid: 0..{len(VIEWS) - 1}")
    names = list(TOOLS)
    return [(i, vs[i % len(vs)], names[(i + i // len(vs)) % len(names)]) for i in range(n_recordings)]


def generate_recordings(
    preset: str = "liver",
    n_recordings: int = 3,
    frames: int = 300,
    seed: int = 0,
    rgb_size: int = 224,
    depth_size: int = 151,
    views: Sequence[int] | None = None,
    n_tools: int = 1,
    force_scale: float = 1.0,
    noise: bool = True,
    rest_fraction: float = REST_FRACTION,
    elastic: bool = False,
    held_out: int = 0,
    progress: Callable[[int], None] | None = None,
    on_scene: SceneHook | None = None,
) -> list[Recording]:
    """Generate ``n_recordings`` deterministic recordings of a preset ("liver" or "phantom") at 30 fps.

    Recording i uses viewpoint ``views[i % len(views)]`` (default all four) and alternating instruments;
    ``n_tools`` (1 or 2) instruments press at once; ``force_scale`` scales the force range (the modulus);
    ``noise`` False gives ideal sensors (no force/depth noise, no depth holes); ``rest_fraction`` is the share
    of frames at rest before the first press; ``elastic`` True switches relaxation off (a control: same scene,
    same presses, no hysteresis). ``held_out`` more recordings follow the ``n_recordings`` (recording i is
    the same whatever follows it): the ones a training run holds out whole as test
    (:func:`forcevision.data.loading.synthetic_held_out`). ``progress`` gets frame counts; None → the shared bar of
    :mod:`forcevision.utils.progress` (drawn on a terminal only, never in quiet mode). ``on_scene(scene,
    contacts, tools)``, if given, is called after each recording is rendered (the recordings are unchanged).
    """
    p = get_preset(preset, force_scale)
    if elastic:
        p = replace(p, prony_g=tuple(0.0 for _ in p.prony_g))
    if not 0.0 <= rest_fraction < 1.0:
        raise ValueError(f"rest_fraction must be in [0, 1), got {rest_fraction}")
    if frames < 8:
        raise ValueError(f"frames must be >= 8, got {frames}")
    if n_tools not in (1, 2):
        raise ValueError(f"n_tools must be 1 or 2, got {n_tools}")
    if int(held_out) < 0:
        raise ValueError(f"held_out must be >= 0 (recordings after the n_recordings), got {held_out}")
    plan = recording_plan(n_recordings + int(held_out), views)
    with progress_bar(
        len(plan) * frames, f"synth {preset}: rendering frames", enabled=progress is None
    ) as bar:
        return [
            _make_recording(
                p,
                i,
                view,
                TOOLS[tool],
                seed,
                frames,
                rgb_size,
                depth_size,
                n_tools,
                noise,
                force_scale,
                rest_fraction,
                bar if progress is None else progress,
                on_scene,
            )
            for i, view, tool in plan
        ]


__all__ = [
    "STATE_BLOCK",
    "Camera",
    "generate_recordings",
    "make_field",
    "recording_plan",
    "synthetic_state_fields",
]

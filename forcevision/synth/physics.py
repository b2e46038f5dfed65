"""Contact mechanics, viscoelasticity and tool trajectories of the synthetic benchmark: pure, vectorised functions.

Force of a spherical tip (radius R) pressed a depth delta into a soft layer of thickness h bonded to a rigid
plate: Hertz, F = 4/3 * E* * sqrt(R) * delta**1.5 with E* = E / (1 - nu**2), times the bonded-layer
correction of Dimitriadis et al. (2002), a polynomial in chi = sqrt(R * delta) / h. Viscoelasticity is
quasi-linear (Fung): F(t) = int G(t - s) dFe(s)/ds ds with a Prony series G(t) = g_inf + sum g_i exp(-t/tau_i),
G(0) = 1, evaluated by the exact recursion for Fe piecewise linear in time. The surface dimple is Hertz's
surface displacement field (inside and outside the contact radius a = sqrt(R * delta)). Tangential forces:
Coulomb friction mu * F while the tip slides, shear from an oblique tool axis, and viscous drag beta * F * v
while it moves sideways in contact.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def effective_modulus(youngs: float, poisson: float) -> float:
    """Plane-strain modulus E* = E / (1 - nu^2) of the tissue against a rigid tip (Pa)."""
    return youngs / (1.0 - poisson**2)


def bonded_correction(chi: np.ndarray, poisson: float) -> np.ndarray:
    """Dimitriadis et al. (2002) finite-thickness factor for a layer bonded to its substrate, chi = sqrt(R delta)/h."""
    chi = np.asarray(chi, dtype=np.float64)
    a0 = -(1.2876 - 1.4678 * poisson + 1.3442 * poisson**2) / (1.0 - poisson)
    b0 = (0.6387 - 1.0277 * poisson + 1.5164 * poisson**2) / (1.0 - poisson)
    pi = np.pi
    return (
        1.0
        - 2.0 * a0 / pi * chi
        + 4.0 * a0**2 / pi**2 * chi**2
        - 8.0 / pi**3 * (a0**3 + 4.0 * pi**2 / 15.0 * b0) * chi**3
        + 16.0 * a0 / pi**4 * (a0**3 + 3.0 * pi**2 / 5.0 * b0) * chi**4
    )


def hertz_force(
    delta: np.ndarray, radius: float, youngs: float, poisson: float, thickness: float | None = None
) -> np.ndarray:
    """Elastic (instantaneous) contact force, N, of a sphere indenting a layer by ``delta`` m (<= 0: no contact)."""
    d = np.maximum(np.asarray(delta, dtype=np.float64), 0.0)
    f = 4.0 / 3.0 * effective_modulus(youngs, poisson) * np.sqrt(radius) * d**1.5
    if thickness is not None:
        f = f * bonded_correction(np.sqrt(radius * d) / thickness, poisson)
    return f


def prony_relaxation(t: np.ndarray, g: Sequence[float], tau: Sequence[float]) -> np.ndarray:
    """Normalised relaxation function G(t) = g_inf + sum_i g_i exp(-t / tau_i), G(0) = 1."""
    t = np.asarray(t, dtype=np.float64)
    out = np.full_like(t, 1.0 - float(np.sum(g)))
    for gi, ti in zip(g, tau, strict=True):
        out = out + gi * np.exp(-t / ti)
    return out


def qlv_response(elastic: np.ndarray, dt: float, g: Sequence[float], tau: Sequence[float]) -> np.ndarray:
    """Hereditary integral F = int G(t-s) dFe/ds ds of an elastic force history (QLV), clipped at 0 (no adhesion).

    Each Prony term obeys h_i[n] = a_i h_i[n-1] + g_i tau_i/dt (1 - a_i) dFe[n] with a_i = exp(-dt/tau_i),
    exact when Fe is linear within a step; the elastic share g_inf = 1 - sum g_i responds instantly.
    """
    fe = np.asarray(elastic, dtype=np.float64)
    dfe = np.diff(fe, prepend=0.0, axis=0)
    out = (1.0 - float(np.sum(g))) * fe
    for gi, ti in zip(g, tau, strict=True):
        a = np.exp(-dt / ti)
        b = gi * ti / dt * (1.0 - a)
        h = np.empty_like(fe)
        acc = np.zeros(fe.shape[1:])
        for n in range(len(fe)):
            acc = a * acc + b * dfe[n]
            h[n] = acc
        out = out + h
    return np.maximum(out, 0.0)


def hertz_surface_displacement(
    r: np.ndarray, delta: float, radius: float, taper: float | None = None
) -> np.ndarray:
    """Downward surface displacement w(r), m, of Hertz contact at depth ``delta``; w(0) = delta.

    Inside the contact radius a = sqrt(R delta): w = delta - r^2 / (2R) (the surface follows the sphere);
    outside: w = delta / (pi a^2) [(2a^2 - r^2) asin(a/r) + a sqrt(r^2 - a^2)]. The half-space field decays as
    1/r; a bonded layer of thickness h confines it, modelled by the taper exp(-(r/taper)^2) outside a.
    """
    r = np.asarray(r)
    if delta <= 0:
        return np.zeros_like(r)
    a2 = radius * delta
    a = np.sqrt(a2)
    rr = np.maximum(r, a)
    outside = (
        delta
        / (np.pi * a2)
        * ((2 * a2 - rr * rr) * np.arcsin(a / rr) + a * np.sqrt(np.maximum(rr * rr - a2, 0)))
    )
    if taper is not None:
        outside = outside * np.exp(-(((rr - a) / taper) ** 2))
    return np.where(r < a, delta - r * r / (2 * radius), outside).astype(r.dtype, copy=False)


def hertz_surface_slope(r: np.ndarray, delta: float, radius: float, taper: float | None = None) -> np.ndarray:
    """Radial derivative dw/dr (<= 0) of :func:`hertz_surface_displacement`, for the normals of the dimple."""
    r = np.asarray(r)
    if delta <= 0:
        return np.zeros_like(r)
    a2 = radius * delta
    a = np.sqrt(a2)
    rr = np.maximum(r, a)
    root = np.sqrt(np.maximum(rr * rr - a2, 0))
    w_out = delta / (np.pi * a2) * ((2 * a2 - rr * rr) * np.arcsin(a / rr) + a * root)
    dw_out = delta / (np.pi * a2) * (-2 * rr * np.arcsin(a / rr) + 2 * a * root / rr)
    if taper is not None:
        env = np.exp(-(((rr - a) / taper) ** 2))
        dw_out = dw_out * env - w_out * env * 2 * (rr - a) / taper**2
    return np.where(r < a, -r / radius, dw_out).astype(r.dtype, copy=False)


#: viscous (rate-dependent) friction of a tip ploughing through soft tissue, s/m: at 5 cm/s it adds 0.1 of the
#: normal force to the Coulomb share; wet tissue friction grows with sliding speed
DRAG_COEFFICIENT = 2.0


def lateral_drag(
    normal_force: np.ndarray, velocity: np.ndarray, coefficient: float = DRAG_COEFFICIENT
) -> np.ndarray:
    """Drag on the tissue, N, of a tip moving sideways in contact: viscous friction ``coefficient * F * v``
    (zero out of contact, growing with the load and the speed). ``normal_force`` [..., n] N, ``velocity``
    [..., n, 2] m/s; the force on the tissue points along the tip's motion."""
    load = np.maximum(np.asarray(normal_force, dtype=np.float64), 0.0)
    return float(coefficient) * load[..., None] * np.asarray(velocity, dtype=np.float64)


def sensor_reading(
    normal_force: np.ndarray,
    bias: float,
    rng: np.random.Generator | None = None,
    noise: float = 0.0125,
    resolution: float = 0.0125,
) -> np.ndarray:
    """The plate sensor's z reading, N: bias - F (pressing is negative) + Gaussian noise, quantised to resolution."""
    z = bias - np.asarray(normal_force, dtype=np.float64)
    if rng is not None and noise > 0:
        z = z + rng.normal(0.0, noise, size=z.shape)
    if resolution > 0:
        z = np.round(z / resolution) * resolution
    return z


def _ease(x: np.ndarray) -> np.ndarray:
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0.0, 1.0))


def press_schedule(
    rng: np.random.Generator,
    n: int,
    fps: float,
    n_rest: int,
    depth_max: float,
    depth_shape: tuple[float, float] = (1.3, 2.6),
    start: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Tip height above the undeformed surface (m; negative = indentation) and a slide flag, per frame.

    After ``n_rest`` frames of hovering, repeated events: descend (approach and press in one smooth motion of
    random speed), hold, ascend (release and lift in one motion), pause. The tip crosses the surface moving, as
    a surgeon's instrument does, so the kinematics alone do not mark the moment of contact. Press depths are
    depth_max * Beta(depth_shape): most presses shallow, a few deep. The flag is 1 where the tip slides
    sideways during an event's hold (half of the events).
    """
    hover = rng.uniform(0.010, 0.022)
    t = n_rest / fps if start is None else start
    knots_t, knots_h, slides = [0.0, t], [hover, hover], []
    end = n / fps
    while t < end:
        d = depth_max * rng.beta(*depth_shape)
        slide = rng.random() < 0.5
        for phase, dur, h in (
            ("descend", rng.uniform(0.2, 0.4) + rng.uniform(0.25, 1.2), -d),  # approach + press
            ("hold", rng.uniform(0.1, 1.2), -d),  # relaxation; the tip may slide
            ("ascend", rng.uniform(0.25, 1.2) + rng.uniform(0.2, 0.4), hover),  # release + lift
            ("pause", rng.uniform(0.1, 0.8), hover),
        ):
            if phase == "hold" and slide:
                slides.append((t, t + dur))
            t += dur
            knots_t.append(t)
            knots_h.append(h)
    kt, kh = np.asarray(knots_t), np.asarray(knots_h)
    ts = np.arange(n) / fps
    seg = np.clip(np.searchsorted(kt, ts, side="right") - 1, 0, len(kt) - 2)
    frac = (ts - kt[seg]) / (kt[seg + 1] - kt[seg])
    height = kh[seg] + (kh[seg + 1] - kh[seg]) * _ease(frac)
    flag = np.zeros(n)
    for a, b in slides:
        flag[(ts >= a) & (ts < b)] = 1.0
    return height, flag


def lateral_path(
    rng: np.random.Generator,
    height: np.ndarray,
    slide: np.ndarray,
    fps: float,
    centre: tuple[float, float],
    extent: float,
) -> np.ndarray:
    """Smooth random tip path (x, y) in the specimen plane, [n, 2] m: sums of sinusoids on a clock that nearly
    stops in contact (the tip holds its place) unless the event slides."""
    contact = np.clip((0.004 - height) / 0.004, 0.0, 1.0)
    speed = 1.0 - 0.9 * contact * (1.0 - slide) - 0.4 * contact * slide
    clock = np.cumsum(speed) / fps
    freqs = rng.uniform(0.05, 0.3, size=(2, 3))
    phases = rng.uniform(0, 2 * np.pi, size=(2, 3))
    amps = rng.uniform(0.3, 1.0, size=(2, 3))
    amps *= extent / amps.sum(axis=1, keepdims=True)
    lat = (amps[None] * np.sin(2 * np.pi * freqs[None] * clock[:, None, None] + phases[None])).sum(-1)
    return lat + np.asarray(centre)[None, :]

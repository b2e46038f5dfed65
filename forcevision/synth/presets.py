"""Tissue presets of the synthetic benchmark (phantom, liver) and the instruments: frozen dataclasses."""

from __future__ import annotations

from dataclasses import dataclass, replace

from forcevision.synth.physics import hertz_force


@dataclass(frozen=True)
class Tool:
    """An instrument: spherical tip (contact radius) on a cylindrical shaft, with its colours."""

    name: str
    tip_radius: float  # m
    shaft_radius: float  # m
    shaft_length: float  # m
    tip_colour: tuple[float, float, float]
    shaft_colour: tuple[float, float, float]


TOOLS: dict[str, Tool] = {
    "probe": Tool("probe", 0.006, 0.004, 0.16, (0.62, 0.62, 0.64), (0.55, 0.56, 0.58)),
    "grasper": Tool("grasper", 0.0045, 0.0035, 0.16, (0.50, 0.48, 0.45), (0.07, 0.07, 0.08)),
}
REFERENCE_TOOL = "probe"  # the tool the force calibration (f_max) refers to


@dataclass(frozen=True)
class TissuePreset:
    """Mechanics and appearance of one specimen; the modulus is calibrated so the reference tool pressed to
    ``depth_max`` gives an instantaneous (unrelaxed) force of ``f_max``; as presses are rarely that deep and
    relax while loading, a set of recordings peaks at ~0.6-0.75 f_max (the paper's range)."""

    name: str
    f_max: float  # N, instantaneous force at depth_max with the reference tool (force_scale multiplies it)
    depth_max: float  # m, deepest press
    depth_shape: tuple[float, float]  # Beta shape of press depth / depth_max (most presses shallow)
    thickness: float  # m, specimen thickness (bonded to the plate)
    poisson: float
    prony_g: tuple[float, ...]  # relaxing fractions of G(0) = 1
    prony_tau: tuple[float, ...]  # s
    stiffness_spread: float  # log-normal sigma of the modulus between recordings
    bump: float  # m, amplitude of the surface relief
    colour_dark: tuple[float, float, float]
    colour_light: tuple[float, float, float]
    mottle_scales: tuple[float, ...]  # m, texture length scales
    specular: float
    shininess: float
    specular_dropout: float  # depth is invalid where the specular term exceeds this (wet glare)

    @property
    def youngs(self) -> float:
        """Young's modulus (Pa) reproducing f_max at depth_max for the reference tool."""
        unit = hertz_force(
            self.depth_max, TOOLS[REFERENCE_TOOL].tip_radius, 1.0, self.poisson, self.thickness
        )
        return float(self.f_max / unit)


PRESETS: dict[str, TissuePreset] = {
    "phantom": TissuePreset(
        name="phantom",
        f_max=320.0,  # recordings then peak near the paper's ~239 N
        depth_max=0.010,
        depth_shape=(1.8, 1.5),
        thickness=0.020,
        poisson=0.49,
        prony_g=(0.04,),
        prony_tau=(1.0,),
        stiffness_spread=0.1,
        bump=0.0006,
        colour_dark=(0.80, 0.62, 0.52),
        colour_light=(0.90, 0.74, 0.64),
        mottle_scales=(0.02, 0.004),
        specular=0.06,
        shininess=8.0,
        specular_dropout=2.0,  # matte: no glare holes
    ),
    "liver": TissuePreset(
        name="liver",
        f_max=285.0,  # relaxation: recordings peak near the paper's ~190 N
        depth_max=0.013,
        depth_shape=(1.8, 1.5),
        thickness=0.025,
        poisson=0.49,
        prony_g=(0.45, 0.2),
        prony_tau=(0.35, 2.5),
        stiffness_spread=0.2,
        bump=0.0015,
        colour_dark=(0.20, 0.03, 0.03),
        colour_light=(0.50, 0.12, 0.10),
        mottle_scales=(0.025, 0.008, 0.002),
        specular=0.55,
        shininess=64.0,
        specular_dropout=0.55,
    ),
}


def get_preset(name: str, force_scale: float = 1.0) -> TissuePreset:
    """The named preset with its force range (f_max, hence the modulus) multiplied by ``force_scale``."""
    if name not in PRESETS:
        raise ValueError(f"unknown synthetic preset {name!r}; valid: {', '.join(PRESETS)}")
    if force_scale <= 0:
        raise ValueError(f"force_scale must be > 0, got {force_scale}")
    p = PRESETS[name]
    return replace(p, f_max=p.f_max * force_scale)

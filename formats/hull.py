"""Vessel parameter sets: the hull of a ``model: otter`` vehicle (docs/formats.md, "Hull
files"; the model itself is docs/design.md, "The vessel model").

A hull file is YAML with SI units. :func:`load_hull` reads and checks one; :func:`builtin_hull`
returns a named hull shipped in ``formats/hulls/``. :class:`Hull` is plain data: the
derived quantities (mass matrix, thrust limits, top speed) are properties computed from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Hull", "HULL_DIR", "BUILTIN_HULLS", "builtin_hull", "load_hull"]

#: Where the built-in hull files live.
HULL_DIR = Path(__file__).resolve().parent / "hulls"
#: The built-in hull names (``model: otter``).
BUILTIN_HULLS = ("otter",)


@dataclass(frozen=True)
class Hull:
    """A 3-DOF surface vessel: rigid body, added mass, damping, cross-flow drag and two
    fixed propellers. Every number is SI; signs are positive (damping and added mass enter
    the equations with the signs of docs/design.md, "The vessel model").

    Attributes
    ----------
    name : str. length_m, beam_m : the hull box [m]. mass_kg : [kg]. cg_x_m : centre of
    gravity ahead of the body origin [m]. inertia_z_kgm2 : yaw inertia about the body
    origin [kg m^2]. added_surge_kg, added_sway_kg, added_yaw_kgm2 : -X_udot, -Y_vdot,
    -N_rdot. damp_surge, damp_sway, damp_yaw : -X_u [N s/m], -Y_v [N s/m], -N_r [N m s].
    damp_yaw_quadratic : -N_|r|r [N m s^2]. draft_m, crossflow_cd, crossflow_strips : the
    strip integral of the cross-flow drag (draft [m], 2-D drag coefficient, strips). water_density :
    [kg/m^3]. prop_y_m : (port, starboard) lateral positions of the propellers [m] (y to
    the left). k_forward, k_reverse : thrust = k n|n| [N s^2]. n_max, n_min : propeller
    speed limits [rad/s] (n_min < 0). prop_time_constant_s : first-order propeller lag [s].
    source : the file it came from ("" for a built-in).
    """

    name: str
    length_m: float
    beam_m: float
    mass_kg: float
    cg_x_m: float
    inertia_z_kgm2: float
    added_surge_kg: float
    added_sway_kg: float
    added_yaw_kgm2: float
    damp_surge: float
    damp_sway: float
    damp_yaw: float
    damp_yaw_quadratic: float
    draft_m: float
    crossflow_cd: float
    crossflow_strips: int
    water_density: float
    prop_y_m: tuple[float, float]
    k_forward: float
    k_reverse: float
    n_max: float
    n_min: float
    prop_time_constant_s: float
    source: str = ""

    @property
    def circumscribed_radius_m(self) -> float:
        """Half the diagonal of the L x B box [m] (the hull's reach from its centre)."""
        return 0.5 * math.hypot(self.length_m, self.beam_m)

    @property
    def thrust_forward_n(self) -> float:
        """One propeller's largest forward thrust k_forward n_max^2 [N]."""
        return self.k_forward * self.n_max * self.n_max

    @property
    def thrust_reverse_n(self) -> float:
        """One propeller's largest reverse thrust k_reverse n_min^2 [N] (a magnitude)."""
        return self.k_reverse * self.n_min * self.n_min

    @property
    def surge_mass_kg(self) -> float:
        """m - X_udot [kg]."""
        return self.mass_kg + self.added_surge_kg

    @property
    def max_speed_mps(self) -> float:
        """Steady surge speed under full forward thrust in calm water [m/s]: the thrust of
        both propellers equals the linear surge damping."""
        return 2.0 * self.thrust_forward_n / self.damp_surge

    @property
    def max_accel_mps2(self) -> float:
        """The smaller of the full-thrust acceleration and the full-reverse deceleration
        from rest along the hull's axis [m/s^2]."""
        return 2.0 * min(self.thrust_forward_n, self.thrust_reverse_n) / self.surge_mass_kg

    @property
    def max_yaw_moment_nm(self) -> float:
        """The largest yaw moment of the two propellers [N m]: one full ahead, one full
        astern."""
        arm = 0.5 * abs(self.prop_y_m[0] - self.prop_y_m[1])
        return arm * (self.thrust_forward_n + self.thrust_reverse_n)


def builtin_hull(name: str) -> Hull:
    """A hull shipped with formca.

    Parameters
    ----------
    name : one of :data:`BUILTIN_HULLS`.

    Returns
    -------
    Hull (``source`` is its file).
    """
    if name not in BUILTIN_HULLS:
        raise ValueError(f"unknown hull {name!r}; built in: {', '.join(BUILTIN_HULLS)}")
    from dataclasses import replace

    return replace(load_hull(HULL_DIR / f"{name}.yaml"), source="")


def load_hull(path: str | Path) -> Hull:
    """Read and check a hull file (docs/formats.md, "Hull files").

    Parameters
    ----------
    path : the YAML file.

    Returns
    -------
    Hull.

    Raises
    ------
    InputError
        One line naming the file and the key path: a missing or unknown key, a wrong type,
        a negative, zero (where it must be > 0) or non-finite number.
    """
    from formats.yamlio import Node, read_yaml

    root = Node(read_yaml(path), str(path))
    keys = root.mapping(
        required=("name", "length_m", "beam_m", "mass_kg", "inertia_z_kgm2", "added_mass",
                  "linear_damping", "propellers"),
        optional=("cg_x_m", "quadratic_yaw_damping_nms2", "crossflow", "water_density_kgm3"))
    am = keys["added_mass"].mapping(required=("surge_kg", "sway_kg", "yaw_kgm2"))
    ld = keys["linear_damping"].mapping(required=("surge_ns_per_m", "sway_ns_per_m", "yaw_nms"))
    cf = (keys["crossflow"].mapping(required=("draft_m", "drag_coefficient"),
                                    optional=("strips",))
          if "crossflow" in keys else None)
    pr = keys["propellers"].mapping(
        required=("y_m", "k_forward", "k_reverse", "n_max_rad_s", "n_min_rad_s"),
        optional=("time_constant_s",))
    ys = pr["y_m"].point(2)
    if not (ys[0] > 0.0 > ys[1]):
        raise pr["y_m"].fail(f"must be [port, starboard]: port > 0 > starboard (y to the "
                             f"left), got {list(ys)}")
    n_min_node = pr["n_min_rad_s"]
    n_min = n_min_node.number()
    if not n_min < 0.0:
        raise n_min_node.fail(f"must be < 0 (the reverse limit), got {n_min:g}")
    hull = Hull(
        name=keys["name"].string(),
        length_m=keys["length_m"].number(positive=True),
        beam_m=keys["beam_m"].number(positive=True),
        mass_kg=keys["mass_kg"].number(positive=True),
        cg_x_m=keys["cg_x_m"].number() if "cg_x_m" in keys else 0.0,
        inertia_z_kgm2=keys["inertia_z_kgm2"].number(positive=True),
        added_surge_kg=am["surge_kg"].number(nonneg=True),
        added_sway_kg=am["sway_kg"].number(nonneg=True),
        added_yaw_kgm2=am["yaw_kgm2"].number(nonneg=True),
        damp_surge=ld["surge_ns_per_m"].number(positive=True),
        damp_sway=ld["sway_ns_per_m"].number(nonneg=True),
        damp_yaw=ld["yaw_nms"].number(positive=True),
        damp_yaw_quadratic=(keys["quadratic_yaw_damping_nms2"].number(nonneg=True)
                            if "quadratic_yaw_damping_nms2" in keys else 0.0),
        draft_m=cf["draft_m"].number(positive=True) if cf else 0.0,
        crossflow_cd=cf["drag_coefficient"].number(nonneg=True) if cf else 0.0,
        crossflow_strips=(_strips(cf["strips"]) if cf and "strips" in cf else 20),
        water_density=(keys["water_density_kgm3"].number(positive=True)
                       if "water_density_kgm3" in keys else 1026.0),
        prop_y_m=(float(ys[0]), float(ys[1])),
        k_forward=pr["k_forward"].number(positive=True),
        k_reverse=pr["k_reverse"].number(positive=True),
        n_max=pr["n_max_rad_s"].number(positive=True),
        n_min=n_min,
        prop_time_constant_s=(pr["time_constant_s"].number(positive=True)
                              if "time_constant_s" in pr else 1.0),
        source=str(path),
    )
    m_ok = hull.mass_kg * hull.inertia_z_kgm2 - (hull.mass_kg * hull.cg_x_m) ** 2
    if not m_ok > 0.0:
        raise keys["inertia_z_kgm2"].fail(
            f"the mass matrix is not positive definite: inertia_z_kgm2 {hull.inertia_z_kgm2:g} "
            f"must exceed mass_kg x cg_x_m^2 = {hull.mass_kg * hull.cg_x_m ** 2:g}")
    return hull


def _strips(node) -> int:
    k = node.integer(nonneg=True)
    if not 1 <= k <= 1000:
        raise node.fail(f"must be an integer in 1..1000, got {k}")
    return k

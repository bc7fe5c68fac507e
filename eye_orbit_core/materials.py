"""Material laws, each defined by its strain energy (kernels in ``material_kernels``).

A material is a small frozen description: a kernel code, a parameter vector,
its density, how its volumetric part is integrated ("element" or "nodal",
the averaged-nodal-volume tetrahedron of Bonet & Burton 1998), and an optional
Kelvin-Voigt viscosity. The FE assembly and the user tools (material curves,
fits) call the same kernels.
"""
from dataclasses import dataclass

import numpy as np

from . import material_kernels as mk

VOLUMETRIC_MODES = ("element", "nodal")


@dataclass(frozen=True)
class Material:
    code: int
    params: tuple
    density: float = 1000.0
    volumetric: str = "element"
    viscosity: float = 0.0  # Pa s, Kelvin-Voigt on the Green-Lagrange strain rate
    name: str = ""

    def __post_init__(self):
        if self.volumetric not in VOLUMETRIC_MODES:
            raise ValueError(f"volumetric must be one of {VOLUMETRIC_MODES}, got {self.volumetric!r}")
        if not self.density > 0:
            raise ValueError(f"density must be > 0 kg/m^3, got {self.density}")
        if self.viscosity < 0:
            raise ValueError(f"viscosity must be >= 0 Pa s, got {self.viscosity}")

    @property
    def param_vector(self):
        p = np.zeros(mk.N_PARAMS)
        p[: len(self.params)] = self.params
        return p

    @property
    def has_fibres(self):
        return self.code == mk.MUSCLE

    def evaluate(self, F, fibre=(1.0, 0.0, 0.0), activation=0.0, tangent=True):
        """Energy density (J/m^3), first Piola-Kirchhoff stress (Pa) and tangent dP/dF (9x9)
        at one deformation gradient, volumetric part included at J = det F."""
        m = np.asarray(fibre, dtype=float)
        m = m / np.linalg.norm(m)
        return mk.full_stress(self.code, self.param_vector, np.asarray(F, dtype=float), m,
                              float(activation), tangent)

    def uniaxial_nominal_stress(self, stretch, activation=0.0):
        """Nominal fibre stress (Pa) of the incompressible uniaxial state along the fibre.

        F = diag(l, l^-1/2, l^-1/2); the lateral stress is removed by the
        incompressibility multiplier: P = P11 - P22 l2 / l1 (any volumetric
        term is a pure pressure and cancels).
        """
        lam = float(stretch)
        F = np.diag([lam, lam ** -0.5, lam ** -0.5])
        _, P, _ = self.evaluate(F, (1.0, 0.0, 0.0), activation, tangent=False)
        return P[0, 0] - P[1, 1] * F[1, 1] / F[0, 0]


def muscle(mu, alpha, beta, w0, kappa=1000.0, density=1060.0, volumetric="element", viscosity=0.0,
           name="muscle", hill=None):
    """Active-passive muscle law of physics.md section 2 (Ehret/Weickenmeier form).

    kappa is the exponent of the coupled penalty mu/(4 kappa)(det C^-kappa - 1):
    small-strain bulk modulus mu (2 kappa + 1) / 2.

    hill: None (activation is Ehret's w_a, inside the exponential), or
    (sigma_max, gamma, lambda_opt[, v_max]): the Ehret law stays as the passive part and the
    activation a drives an added Hill-type fibre stress a sigma_max f_L(lambda) f_V(rate),
    f_L = exp(-(lambda/lambda_opt - 1)^2 / gamma) (Thelen 2003) derived from its energy, and
    f_V the force-velocity factor (material_kernels.add_force_velocity) of Hill's hyperbola
    with maximal shortening rate v_max (1/s; None or 0: no force-velocity factor); f_V acts
    in dynamics only (it is 1 at rest).
    """
    for key, val in (("mu", mu), ("alpha", alpha), ("beta", beta), ("kappa", kappa)):
        if not val > 0:
            raise ValueError(f"muscle {key} must be > 0, got {val}")
    if not 0.0 <= w0 <= 1.0:
        raise ValueError(f"muscle w0 must be in [0, 1], got {w0}")
    params = (mu, alpha, beta, w0, kappa)
    if hill is not None:
        sigma_max, gamma, lam_opt = (float(x) for x in hill[:3])
        v_max = float(hill[3] or 0.0) if len(hill) > 3 else 0.0
        for key, val in (("sigma_max", sigma_max), ("gamma", gamma), ("lambda_opt", lam_opt)):
            if not val > 0:
                raise ValueError(f"muscle Hill {key} must be > 0, got {val}")
        if v_max < 0:
            raise ValueError(f"muscle Hill v_max must be >= 0 1/s, got {v_max}")
        params = params + (sigma_max, gamma, lam_opt, v_max)
    return Material(mk.MUSCLE, params, density, volumetric, viscosity, name)


def muscle_from_set(set_name, **kwargs):
    """The muscle law of a parameter set (config/<set_name>.yaml): mu, alpha, beta, w0, kappa, density."""
    from . import config
    try:
        m = config.load(set_name)["muscle"]
    except config.ConfigError as e:
        raise KeyError(f"muscle parameter set {set_name!r}: {e}") from None
    args = dict(mu=m["mu"], alpha=m["alpha"], beta=m["beta"], w0=m["w0"], kappa=m["kappa"], density=m["density"],
                hill=hill_params(m))
    args.update(kwargs)
    return muscle(**args)


def hill_params(muscle_cfg):
    """(sigma_max, gamma, lambda_opt, v_max) of a config's muscle section when its activation mapping
    is "hill", else None."""
    if muscle_cfg["activation_mapping"] != "hill":
        return None
    return (muscle_cfg["max_active_stress"], muscle_cfg["force_length_width"], muscle_cfg["optimal_stretch"],
            muscle_cfg.get("max_shortening_rate", 0.0))


def neo_hooke(shear_modulus, bulk_modulus, density=1000.0, volumetric="nodal", viscosity=0.0, name="neo-Hooke"):
    """Nearly incompressible neo-Hookean: mu/2 (J^-2/3 I1 - 3) + K/4 (J^2 - 1 - 2 ln J)."""
    if not shear_modulus > 0 or not bulk_modulus > 0:
        raise ValueError(f"neo-Hooke moduli must be > 0, got mu={shear_modulus}, K={bulk_modulus}")
    return Material(mk.NEO_HOOKE, (shear_modulus, bulk_modulus), density, volumetric, viscosity, name)


def neo_hooke_from_E_nu(E, nu, **kwargs):
    if not 0 < nu < 0.5:
        raise ValueError(f"Poisson's ratio must be in (0, 0.5), got {nu}")
    return neo_hooke(E / (2 * (1 + nu)), E / (3 * (1 - 2 * nu)), **kwargs)

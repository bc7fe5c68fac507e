"""Muscle-tendon cables: tension-only 1-D muscles acting on a rigid body (the obliques).

A cable runs from a fixed origin through fixed pulley points (the superior oblique's trochlea) to
an insertion fixed on a rigid body; on its last segment it wraps over the body's sphere (centre =
the body's centre, radius = the insertion's distance from it) where the straight segment would cut
through it: tangent line from the last pulley, then the great-circle arc to the insertion. The
path slides freely through the pulleys (frictionless), so the tension T is the same all along and
the cable's generalized force on the body is T dl/dq, q = (centre, body-frame rotation), with the
rotation increment of the Problem's Lie-group update R <- R exp(dtheta).

The tension is the 1-D form of the recti's calibrated muscle law (materials.muscle with a Hill
term): the passive Ehret law in its incompressible uniaxial state, plus a sigma_max f_L f_V active
fibre stress, times a cross-section A = F_max / sigma_max, so the cable's maximal isometric force is
F_max. Tension-only: below its rest length the passive part is zero (a cable cannot push).
"""
import math
from dataclasses import dataclass, replace

import numpy as np

from . import material_kernels as mk
from .rigid import hat


def _exp(x):
    return math.exp(x) if x < 709.0 else math.inf


@dataclass(frozen=True)
class CableLaw:
    """Tension of a muscle-tendon line: rigid tendon of length tendon_length (m) in series with
    a fibre of rest length fibre_length (m), fibre stretch lambda = (l - tendon_length) /
    fibre_length. Passive Ehret (mu Pa, alpha, beta, w0) and Hill active (sigma_max Pa, gamma,
    lambda_opt, v_max 1/s; v_max 0: no force-velocity factor) parameters as in materials.muscle;
    area (m^2) is the physiological cross-section."""
    mu: float
    alpha: float
    beta: float
    w0: float
    sigma_max: float
    gamma: float
    lambda_opt: float
    v_max: float
    area: float
    fibre_length: float = 1.0
    tendon_length: float = 0.0

    def __post_init__(self):
        for key in ("mu", "alpha", "beta", "sigma_max", "gamma", "lambda_opt", "area", "fibre_length"):
            if not getattr(self, key) > 0:
                raise ValueError(f"cable law {key} must be > 0, got {getattr(self, key)}")
        if not 0.0 <= self.w0 <= 1.0:
            raise ValueError(f"cable law w0 must be in [0, 1], got {self.w0}")
        if self.v_max < 0 or self.tendon_length < 0:
            raise ValueError(f"cable law v_max and tendon_length must be >= 0, got {self.v_max}, "
                             f"{self.tendon_length}")

    @classmethod
    def from_set(cls, parameter_set, max_force, **kwargs):
        """The muscle law of a parameter set (a name or path, config/<name>.yaml, or a validated
        config dict; Hill activation mapping) with the cross-section that gives the maximal
        isometric force max_force (N)."""
        from . import config
        from .materials import hill_params
        cfg = parameter_set if isinstance(parameter_set, dict) else config.load(parameter_set)
        m = cfg["muscle"]
        hill = hill_params(m)
        if hill is None:
            name = cfg.get("parameter_set", parameter_set) if isinstance(parameter_set, dict) else parameter_set
            raise ValueError(f"parameter set {name!r} has activation_mapping {m['activation_mapping']!r}, "
                             "not hill: a muscle cable needs the Hill active term (F_max)")
        if not max_force > 0:
            raise ValueError(f"max_force must be > 0 N, got {max_force}")
        sigma_max, gamma, lam_opt, v_max = hill
        return cls(m["mu"], m["alpha"], m["beta"], m["w0"], sigma_max, gamma, lam_opt, float(v_max or 0.0),
                   max_force / sigma_max, **kwargs)

    @property
    def max_force(self):
        return self.area * self.sigma_max

    def with_lengths(self, rest_length, tendon_length=None):
        """This law for a cable whose unloaded total length is rest_length (m)."""
        lt = self.tendon_length if tendon_length is None else tendon_length
        if not rest_length > lt:
            raise ValueError(f"rest length {rest_length} m must exceed the tendon length {lt} m")
        return replace(self, fibre_length=rest_length - lt, tendon_length=lt)

    # ------------------------------------------------------------ per volume
    def passive_stress(self, lam):
        """(W, P, dP/dlambda): the Ehret law's energy density and nominal stress in the
        incompressible uniaxial state F = diag(lam, lam^-1/2, lam^-1/2); zero below lam = 1."""
        if lam <= 1.0:
            return 0.0, 0.0, 0.0
        w0, a, b = self.w0, self.alpha, self.beta
        I = (1 - w0) * lam ** 2 + w0 / 3 * (lam ** 2 + 2 / lam)
        dI = 2 * (1 - w0) * lam + w0 / 3 * (2 * lam - 2 / lam ** 2)
        d2I = 2 * (1 - w0) + w0 / 3 * (2 + 4 / lam ** 3)
        K = (1 - w0) / lam ** 2 + w0 / 3 * (1 / lam ** 2 + 2 * lam)
        dK = -2 * (1 - w0) / lam ** 3 + w0 / 3 * (2 - 2 / lam ** 3)
        d2K = 6 / lam ** 4 * (1 - w0 + w0 / 3)
        # a Newton trial far out (a wild stretch) overflows exp: inf, so the solver sees a
        # non-finite residual and cuts the step, as for an inverted element
        eI, eK = _exp(a * (I - 1)), _exp(b * (K - 1))
        q = 0.25 * self.mu
        return (q * ((eI - 1) / a + (eK - 1) / b), q * (eI * dI + eK * dK),
                q * (eI * (a * dI * dI + d2I) + eK * (b * dK * dK + d2K)))

    def active_stress(self, lam, rate, activation):
        """(W, P, dP/dlambda, dP/drate): Hill fibre stress a sigma_max f_L(lam) f_V(rate) and its
        energy at f_V = 1 (a sigma_max int_1^lam f_L, as materials' hill_active_into)."""
        s = activation * self.sigma_max
        if s == 0.0:
            return 0.0, 0.0, 0.0, 0.0
        g, lo = self.gamma, self.lambda_opt
        fl = mk.force_length(lam, g, lo)
        dfl = -2.0 * (lam / lo - 1.0) / (g * lo) * fl
        fv, dfv = mk.force_velocity_factor(rate, self.v_max) if self.v_max > 0 else (1.0, 0.0)
        r = math.sqrt(g)
        W = s * 0.5 * lo * math.sqrt(math.pi) * r * (math.erf((lam / lo - 1.0) / r) - math.erf((1.0 / lo - 1.0) / r))
        return W, s * fl * fv, s * dfl * fv, s * fl * dfv

    # ------------------------------------------------------------- per cable
    def tension(self, length, rate=0.0, activation=0.0):
        """(T N, dT/dl N/m, dT/dldot N s/m, energy J) at total length l (m) and its rate (m/s);
        the energy is the elastic part (f_V = 1), whose l-derivative is T at rest."""
        Lf = self.fibre_length
        lam = (length - self.tendon_length) / Lf
        Wp, Pp, dPp = self.passive_stress(lam)
        Wa, Pa, dPa, dPr = self.active_stress(lam, rate / Lf, activation)
        A = self.area
        return A * (Pp + Pa), A * (dPp + dPa) / Lf, A * dPr / Lf, A * Lf * (Wp + Wa)


@dataclass
class CableLoad:
    """What a body element gives the Problem, in the body's 6 DOFs (centre, body-frame rotation):
    force = its contribution to the residual, stiffness = d force / d(increment) (full, not
    symmetrized), damping = d force / d(velocity), energy (J) and tension (N)."""
    force: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    energy: float
    tension: float


class MuscleCable:
    """A tension-only muscle cable: fixed origin -> fixed pulleys -> insertion on a rigid body.

    origin, pulleys, insertion and centre (the body's reference centre) are spatial points in
    the reference configuration (m). law: a CableLaw; the rest length (m) defaults to the path's
    reference_length, its length at the reference pose (no passive tension there).
    activation: a number or a function of time.
    """

    def __init__(self, name, origin, pulleys, insertion, centre, law, activation=0.0, rest_length=None):
        self.name = name
        origin, pulleys = np.asarray(origin, float), np.asarray(pulleys, float)
        if origin.shape != (3,) or pulleys.size % 3 or (pulleys.ndim > 1 and pulleys.shape[-1] != 3):
            raise ValueError(f"cable {name!r}: origin must be a 3-D point and pulleys 3-D points, got "
                             f"shapes {origin.shape} and {pulleys.shape}")
        pts = [origin] + list(pulleys.reshape(-1, 3))
        self.fixed_points = np.array(pts)  # origin, then the pulleys
        self.fixed_length = float(sum(np.linalg.norm(b - a) for a, b in zip(pts[:-1], pts[1:])))
        self.last_pulley = pts[-1]
        self.centre = np.asarray(centre, float)
        self.offset = np.asarray(insertion, float) - self.centre  # insertion in the body frame
        self.radius = float(np.linalg.norm(self.offset))
        if not self.radius > 0:
            raise ValueError(f"cable {name!r}: the insertion coincides with the body centre")
        if np.linalg.norm(self.last_pulley - self.centre) <= self.radius * (1 + 1e-9):
            raise ValueError(f"cable {name!r}: the last pulley lies inside the wrapping sphere")
        self.activation = activation if callable(activation) else (lambda t, a=float(activation): a)
        self.reference_length = self.length(np.zeros(3), np.eye(3))
        self.law = law.with_lengths(self.reference_length if rest_length is None else rest_length)

    # --------------------------------------------------------------- path
    def _segment(self, c, R):
        """Length of the last segment and its gradient and Hessian in p = pulley - centre and
        q = insertion - centre, and whether it wraps."""
        p = self.last_pulley - self.centre - c
        q = R @ self.offset
        d, r = np.linalg.norm(p), np.linalg.norm(q)
        if d <= r:
            raise ValueError(f"cable {self.name!r}: the last pulley is inside the globe (|p| = {d:.4g} m)")
        n, m = p / d, q / r
        u = float(n @ m)
        I3 = np.eye(3)
        if u >= r / d:  # the straight segment stays outside the sphere
            e = p - q
            ell = np.linalg.norm(e)
            e /= ell
            B = (I3 - np.outer(e, e)) / ell
            return ell, e, -e, B, -B, B, False
        # wrapped: tangent line s = sqrt(d^2 - r^2), arc r (phi - beta), beta = acos(r / d)
        sin_phi = math.sqrt(max(1.0 - u * u, 0.0))
        if sin_phi < 1e-9:
            raise ValueError(f"cable {self.name!r}: insertion opposite the pulley, wrapping plane undefined")
        phi, beta, s = math.acos(u), math.acos(r / d), math.sqrt(d * d - r * r)
        Pn, Pm = I3 - np.outer(n, n), I3 - np.outer(m, m)
        du_p, du_q = Pn @ m / d, Pm @ n / r
        d2u_pp = (-(np.outer(m, n) + np.outer(n, m)) - u * I3 + 3 * u * np.outer(n, n)) / d ** 2
        d2u_qq = (-(np.outer(n, m) + np.outer(m, n)) - u * I3 + 3 * u * np.outer(m, m)) / r ** 2
        d2u_pq = Pn @ Pm / (d * r)
        # phi = acos(u): phi' = -1/sin, phi'' = -cos/sin^3
        c1, c2 = -1.0 / sin_phi, -u / sin_phi ** 3
        f_p, f_q = c1 * du_p, c1 * du_q
        f_pp = c1 * d2u_pp + c2 * np.outer(du_p, du_p)
        f_qq = c1 * d2u_qq + c2 * np.outer(du_q, du_q)
        f_pq = c1 * d2u_pq + c2 * np.outer(du_p, du_q)
        # l(d, r, phi): l_d = s/d, l_r = phi - beta, l_phi = r;
        # l_dd = r^2/(s d^2), l_dr = -r/(s d), l_rr = 1/s, l_rphi = 1
        ell = s + r * (phi - beta)
        ld, lr, lf = s / d, phi - beta, r
        ldd, ldr, lrr = r * r / (s * d * d), -r / (s * d), 1.0 / s
        g_p = ld * n + lf * f_p
        g_q = lr * m + lf * f_q
        B_pp = ldd * np.outer(n, n) + ld * Pn / d + lf * f_pp
        B_qq = lrr * np.outer(m, m) + lr * Pm / r + lf * f_qq + np.outer(m, f_q) + np.outer(f_q, m)
        B_pq = ldr * np.outer(n, m) + lf * f_pq + np.outer(f_p, m)
        return ell, g_p, g_q, B_pp, B_pq, B_qq, True

    def length(self, c, R):
        """Path length (m) for body centre displacement c and rotation R."""
        return self.fixed_length + self._segment(np.asarray(c, float), np.asarray(R, float))[0]

    def length_derivatives(self, c, R):
        """(l, g, K): path length, its gradient in the body DOFs (6,), and K = dg/d(increment)
        (6x6) along the Problem's update c += dc, R <- R exp(dtheta). K = H + (1/2) hat(g_rot) in
        the rotation block, H the symmetric Hessian of l(c, R exp(theta)) at theta = 0; the skew
        part comes from exp(a) exp(b) != exp(a + b)."""
        ell, g_p, g_q, B_pp, B_pq, B_qq, _ = self._segment(np.asarray(c, float), np.asarray(R, float))
        X = self.offset
        # dp = -dc, dq = -R hat(X) dtheta
        Jq = -R @ hat(X)
        gq = R.T @ g_q
        g = np.concatenate([-g_p, Jq.T @ g_q])
        K = np.zeros((6, 6))
        K[:3, :3] = B_pp
        K[:3, 3:] = -B_pq @ Jq
        K[3:, :3] = K[:3, 3:].T
        K[3:, 3:] = Jq.T @ B_qq @ Jq + 0.5 * (np.outer(gq, X) + np.outer(X, gq)) - (gq @ X) * np.eye(3)
        K[3:, 3:] += 0.5 * hat(g[3:])
        return self.fixed_length + ell, g, K

    def line_of_action(self, c, R):
        """(point, direction): where the cable leaves the body (the tangent point on the sphere
        when it wraps, else the insertion) and the unit direction from there to the last pulley,
        spatial, for body centre displacement c and rotation R. The cable's net force on the
        body is T direction along this line: the arc's pressure on a frictionless sphere points
        through the centre, so the moment about the centre is (point - centre) x T direction."""
        c, R = np.asarray(c, float), np.asarray(R, float)
        x_c = self.centre + c
        p = self.last_pulley - x_c
        q = R @ self.offset
        if not self.wraps(c, R):
            e = p - q
            return x_c + q, e / np.linalg.norm(e)
        d, r = np.linalg.norm(p), self.radius
        n = p / d
        w = q - (q @ n) * n
        w /= np.linalg.norm(w)
        beta = math.acos(r / d)
        point = x_c + r * (math.cos(beta) * n + math.sin(beta) * w)
        e = self.last_pulley - point
        return point, e / np.linalg.norm(e)

    def path_points(self, c, R, arc_points=8):
        """(k, 3) spatial points along the path (origin, pulleys, where it leaves the sphere, the
        arc over it, the insertion): the cable's centre line for display."""
        c, R = np.asarray(c, float), np.asarray(R, float)
        x_c = self.centre + c
        ins = x_c + R @ self.offset
        start, _ = self.line_of_action(c, R)
        if not self.wraps(c, R):
            return np.vstack([self.fixed_points, ins])
        a, b = (start - x_c) / self.radius, (ins - x_c) / self.radius
        phi = math.acos(float(np.clip(a @ b, -1.0, 1.0)))
        w = b - (a @ b) * a
        w /= np.linalg.norm(w)
        arc = [x_c + self.radius * (math.cos(t) * a + math.sin(t) * w) for t in np.linspace(0.0, phi, arc_points)]
        return np.vstack([self.fixed_points, arc])

    def describe(self):
        """What defines the cable (points in m, its law's constants): for model hashes."""
        return {"name": self.name, "fixed_points": self.fixed_points.tolist(), "centre": self.centre.tolist(),
                "insertion_offset": self.offset.tolist(), "law": {k: float(v) for k, v in vars(self.law).items()}}

    def wraps(self, c, R):
        """Whether the last segment wraps over the sphere."""
        return self._segment(np.asarray(c, float), np.asarray(R, float))[-1]

    # --------------------------------------------------------------- loads
    def load(self, t, c, R, v=None, want_tangent=True):
        """The cable's CableLoad at time t, body state (c, R) and body velocity v = (centre
        velocity, body-frame angular velocity) (None: at rest)."""
        try:
            ell, g, K = self.length_derivatives(c, R)
        except ValueError:
            # a Newton trial far out (the last pulley inside the globe) has no path: a non-finite
            # load, which the line search rejects like an inverted element
            nan = np.full((6, 6), np.nan)
            return CableLoad(nan[0], nan if want_tangent else None, nan if want_tangent else None, np.nan, np.nan)
        v = np.zeros(6) if v is None else np.asarray(v, float)
        rate = float(g @ v)
        T, dT_dl, dT_drate, energy = self.law.tension(ell, rate, self.activation(t))
        force = T * g
        if not want_tangent:
            return CableLoad(force, None, None, energy, T)
        stiffness = T * K + np.outer(g, dT_dl * g + dT_drate * (v @ K))
        damping = dT_drate * np.outer(g, g)
        return CableLoad(force, stiffness, damping, energy, T)

    def tension(self, t, c, R, v=None):
        """Cable tension (N): the same all along the frictionless path."""
        return self.load(t, c, R, v, want_tangent=False).tension

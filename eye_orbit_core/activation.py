"""Muscle activation dynamics: neural drive (excitation) u -> activation a, first order,

    da/dt = (u - a) / tau,   tau = tau_act while u > a (activation), tau_deact otherwise,

the excitation-contraction coupling of Hill-type muscle models in its simplest form (constant
time constants). The parameter sets' values, 5 ms and 5 ms, are those of the upat eye model's
Millard muscles (ms.tex Table 2; reference_values.yaml geometry.millard_muscle_params
.activation_time_constants_s and saccade_physiology.muscle_activation.upat_tau_act_deact_s).

Why a closed form, and why it is consistent in Newton: commands are held between messages
(zero-order hold), so over a time step [t_n, t_n + h] the excitation u is constant, a moves
monotonically towards u and the sign of u - a, hence tau, does not change within the step.
The ODE is then solved exactly,

    a(t) = u + (a_n - u) exp(-(t - t_n) / tau),   t_n <= t <= t_n + h,

and the muscle law is handed a(t) as a function of time (`Step.at`). The activation does not
depend on the mechanics (one-way coupling: no feedback from stretch or velocity), so it adds no
unknown to the implicit step: every Newton iteration, every halved sub-step and whatever time
the integrator evaluates the muscle at see the exact activation, the residual's tangent is the
mechanical one unchanged, and Newton converges as it does with a held activation. The scheme
is exact for piecewise-constant excitation at any step size; the time discretization error of
the coupled run is the generalized-alpha's alone (second order).
"""
import math
from dataclasses import dataclass

__all__ = ["ActivationDynamics", "Step", "TAU_MIN", "TAU_MAX"]

TAU_MIN, TAU_MAX = 1e-5, 1.0  # s: the range a time constant is accepted in (exclusive of 0)


def _tau(value, name):
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"activation dynamics: {name} must be a time in s, got {value!r}") from None
    if not math.isfinite(x) or not TAU_MIN <= x <= TAU_MAX:
        raise ValueError(f"activation dynamics: {name} = {value!r} s is outside [{TAU_MIN:g}, {TAU_MAX:g}] s")
    return x


@dataclass(frozen=True)
class ActivationDynamics:
    """The two time constants (s) of the excitation-to-activation filter."""
    tau_activation: float
    tau_deactivation: float

    def __post_init__(self):
        object.__setattr__(self, "tau_activation", _tau(self.tau_activation, "tau_activation"))
        object.__setattr__(self, "tau_deactivation", _tau(self.tau_deactivation, "tau_deactivation"))

    @classmethod
    def from_mapping(cls, d):
        """From {tau_activation, tau_deactivation} in s (a config entry after validation, or the
        record of a bag); a ValueError names a missing or unknown key."""
        if not isinstance(d, dict):
            raise ValueError(f"activation dynamics must be a mapping of tau_activation, tau_deactivation; got {d!r}")
        keys = {"tau_activation", "tau_deactivation"}
        if set(d) != keys:
            raise ValueError(f"activation dynamics needs exactly {sorted(keys)}; got {sorted(d)}")
        return cls(d["tau_activation"], d["tau_deactivation"])

    def as_dict(self):
        return {"tau_activation": self.tau_activation, "tau_deactivation": self.tau_deactivation}

    def tau(self, u, a):
        """The time constant that applies while the excitation u is held from activation a."""
        return self.tau_activation if u > a else self.tau_deactivation

    def step(self, t0, a0, u):
        """The activation over a step from time t0 at activation a0, excitation u held."""
        return Step(float(t0), float(a0), float(u), self.tau(u, a0))

    def advance(self, a0, u, h):
        """The activation after holding u for h from a0 (exact)."""
        return self.step(0.0, a0, u).at(h)


@dataclass(frozen=True)
class Step:
    """a(t) = u + (a0 - u) exp(-(t - t0) / tau) over one held-excitation step."""
    t0: float
    a0: float
    u: float
    tau: float

    def at(self, t):
        """The activation at time t >= t0 (clipped to t0 from below: a time before the step
        start is never asked for by the integrators, and must not extrapolate)."""
        s = max(t - self.t0, 0.0)
        # a0 + (u - a0)(1 - exp(-s / tau)), with expm1: exactly a0 at the step start, accurate for s << tau
        return self.a0 - (self.u - self.a0) * math.expm1(-s / self.tau)

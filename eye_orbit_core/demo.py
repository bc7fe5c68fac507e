"""The foundation demo: an activated muscle block contracting against a load.

A block of the active-passive muscle law (fibres along x) is clamped at x = 0;
its free end is carried by a rigid plate of mass m pulled by a constant force.
The muscle starts in static equilibrium at a tonic activation, then its
activation ramps up and the implicit dynamics follow the contraction.
"""
import time

import numpy as np

from .integrators import GeneralizedAlpha, StaticSolver
from .materials import muscle
from .mesh import box
from .problem import Problem
from .rigid import RigidBody


def muscle_block(length=0.02, width=0.004, cells=(10, 2, 2), mu=17.92e3, load=0.08, plate_mass=7.5e-3,
                 w_rest=0.1129, w_active=0.2, ramp=0.02, duration=0.1, dt=1e-3, viscosity=5.0, rho_inf=0.8,
                 progress=None):
    """Run the demo; returns a summary dict (SI units).

    mu defaults to 17.92 kPa (the seed constant read as kPa, physics.md section 3)
    so that an 80 mN load on a 16 mm^2 block sits at a physiological stretch.
    """
    mesh = box(length, width, width, *cells, origin=(0.0, -width / 2, -width / 2))
    mesh.fibres[:] = (1.0, 0.0, 0.0)
    mat = muscle(mu, 15.0, 1.0, 0.7866, kappa=1000.0, density=1060.0, viscosity=viscosity)
    problem = Problem(mesh, {"all": mat})
    problem.fix(mesh.node_sets["xmin"])
    end = mesh.node_sets["xmax"]
    plate = RigidBody("plate", end, plate_mass, plate_mass * width ** 2 / 6 * np.eye(3),
                      np.array([length, 0.0, 0.0]))
    problem.add_rigid_body(plate)
    # pseudo-time t in [-1, 0] loads the block statically; t > 0 is the dynamic run
    problem.add_body_force("plate", lambda t: [load * min(1.0, 1.0 + t), 0.0, 0.0])

    def activation(t):
        if t <= 0:
            return w_rest * (1.0 + t)
        return w_rest + (w_active - w_rest) * min(t / ramp, 1.0)

    problem.set_activation("all", activation)
    start = problem.initial_state(t=-1.0)
    t0 = time.perf_counter()
    rest = StaticSolver(problem).solve(start, t_end=0.0, steps=5)
    static_time = time.perf_counter() - t0
    x_rest = float(rest.bodies[0].c[0])
    integrator = GeneralizedAlpha(problem, rho_inf=rho_inf)
    n_steps = int(round(duration / dt))
    times, disp, vel, iters = [0.0], [x_rest], [0.0], []
    state = rest
    t0 = time.perf_counter()
    for k in range(n_steps):
        state = integrator.advance(state, dt)
        d = problem.body_dof0[0]
        times.append(state.t)
        disp.append(float(state.bodies[0].c[0]))
        vel.append(float(state.v[d]))
        iters.append(sum(s.iterations for _, s in integrator.last_stats))
        if progress:
            progress(k + 1, n_steps)
    wall = time.perf_counter() - t0
    disp = np.array(disp)
    vel = np.array(vel)
    r, _, info = problem.evaluate(state, dynamic=False, want_K=False)
    # the elastic part of the force at the plate; while the block still contracts, viscous stress
    # and the plate's inertia make up the difference to the load
    tension = float(info["node_forces"][end, 0].sum())
    return {
        "elements": mesh.n_elements,
        "dofs": problem.n_dofs,
        "rest_stretch": 1.0 + x_rest / length,
        "final_stretch": 1.0 + disp[-1] / length,
        "shortening_mm": (disp[0] - disp[-1]) * 1e3,
        "peak_shortening_velocity_mm_s": float(-vel.min() * 1e3),
        "final_elastic_end_force_N": tension,
        "load_N": load,
        "steps": n_steps,
        "dt_s": dt,
        "newton_iterations_mean": float(np.mean(iters)),
        "newton_iterations_max": int(np.max(iters)),
        "static_solve_s": static_time,
        "wall_time_s": wall,
        "wall_time_per_step_ms": wall / n_steps * 1e3,
        "times_s": times,
        "plate_displacement_m": disp.tolist(),
    }

"""Shared helpers of the tests (closed forms, finite differences, small problems, the
installed ROS executables), the tests' own rest cache, and the test tiers (docs/testing.md)."""
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from eye_orbit_core.mesh import Mesh

# physics.md section 2, seed constants as printed (mu in Pa)
SEED = {"mu": 17.92, "alpha": 15.0, "beta": 1.0, "w0": 0.7866}

# physics.md section 2: (stretch, w_a) -> nominal fibre stress (Pa), 4 significant figures
PHYSICS_MD_VALUES = [((1.0, 0.1129), 13.99), ((1.1, 0.0), 5.181), ((1.0, 0.5), 1.156e4), ((1.2, 0.1129), 334.6)]


def uniaxial_closed_form(lam, wa, mu=SEED["mu"], alpha=SEED["alpha"], beta=SEED["beta"], w0=SEED["w0"]):
    """Incompressible uniaxial nominal fibre stress, written out from physics.md section 2
    (independent of the package: no kernels, no tensors)."""
    lam = np.asarray(lam, dtype=float)
    # C = diag(l^2, 1/l, 1/l), cof C = diag(1/l^2, l, l), M = e1 (x) e1
    I = (w0 / 3.0) * (lam ** 2 + 2.0 / lam) + (1.0 - w0 + wa) * lam ** 2
    K = (w0 / 3.0) * (lam ** -2 + 2.0 * lam) + (1.0 - w0) * lam ** -2
    return 0.25 * mu * (np.exp(alpha * (I - 1.0)) * ((w0 / 3.0) * (2.0 * lam - 2.0 * lam ** -2)
                                                       + 2.0 * (1.0 - w0 + wa) * lam)
                        + np.exp(beta * (K - 1.0)) * ((w0 / 3.0) * (2.0 - 2.0 * lam ** -3)
                                                      - 2.0 * (1.0 - w0) * lam ** -3))


def random_rotation(rng):
    """Uniformly distributed rotation matrix (QR of a Gaussian matrix, det +1)."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def random_unit(rng):
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def central_gradient(fun, X, h):
    """Fourth-order central differences of a scalar or array function of a 3x3 matrix:
    returns d fun / dX_{iJ} stacked along a new last axis of length 9."""
    out = []
    for k in range(9):
        E = np.zeros(9)
        E[k] = h
        E = E.reshape(3, 3)
        d = (-fun(X + 2 * E) + 8 * fun(X + E) - 8 * fun(X - E) + fun(X - 2 * E)) / (12 * h)
        out.append(np.asarray(d, dtype=float))
    return np.stack(out, axis=-1)


def rel_err(a, b):
    """Norm-wise relative error |a - b| / |b|."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def single_tet(L, fibre=(1.0, 0.0, 0.0)):
    """Corner tetrahedron (0,0,0),(L,0,0),(0,L,0),(0,0,L) with one fibre direction."""
    nodes = np.array([[0, 0, 0], [L, 0, 0], [0, L, 0], [0, 0, L]], dtype=float)
    return Mesh(nodes, np.array([[0, 1, 2, 3]]), fibres=np.array([fibre], dtype=float))


@pytest.fixture
def rng():
    return np.random.default_rng(20240611)


# ---------------------------------------------------------------- installed ROS executables

INSTALLED = Path(__file__).resolve().parents[1] / "install" / "eye_orbit_ros" / "lib" / "eye_orbit_ros"


def require_installed(exe):
    """Skip (locally) or fail (in CI) when a colcon-installed executable is missing."""
    if exe.exists():
        return
    msg = f"{exe} missing (run scripts/setup.sh, which builds install/ with colcon)"
    if os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no"):
        pytest.fail(msg + " -- in CI the set-up must have built it")
    pytest.skip(msg)


def ros_test_node(name, domain):
    """Generator for a module fixture: an rclpy context on its own ROS domain and one node in it;
    yields (rclpy, context, node)."""
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node(name, context=ctx)
    yield rclpy, ctx, node
    node.destroy_node()
    rclpy.shutdown(context=ctx)


# ---------------------------------------------------------------- the tests' own cache

def pytest_configure(config):
    """Point EYE_ORBIT_CACHE at a fresh directory for the whole session, before collection, so
    no test reads or writes the user's ~/.cache/eye_orbit (its run time and results would
    depend on what is cached there). Subprocesses (nodes, the demo) inherit the variable.
    Numba's compiled kernels are cached elsewhere (__pycache__) and are not affected."""
    config._eye_orbit_cache = (os.environ.get("EYE_ORBIT_CACHE"), tempfile.mkdtemp(prefix="eye_orbit_cache-"))
    os.environ["EYE_ORBIT_CACHE"] = config._eye_orbit_cache[1]


def pytest_unconfigure(config):
    saved, made = getattr(config, "_eye_orbit_cache", (None, None))
    if made is None:
        return
    shutil.rmtree(made, ignore_errors=True)
    if saved is None:
        os.environ.pop("EYE_ORBIT_CACHE", None)
    else:
        os.environ["EYE_ORBIT_CACHE"] = saved


@pytest.fixture(scope="session")
def warm_rest_cache():
    """Build a model's resting equilibrium into the session's cache once: returns
    warm(model="coarse", parameter_set="calibrated", eye="left") -> the cached rest file.
    Tests that start nodes use it so their start-up time does not depend on test order."""
    from eye_orbit_core.simulation import Simulation, cache_dir
    done = {}

    def warm(model="coarse", parameter_set="calibrated", eye="left"):
        key = (model, parameter_set, eye)
        if key not in done:
            done[key] = cache_dir() / f"rest-{Simulation(model, parameter_set, eye=eye).model_hash}.npz"
            assert done[key].is_file(), f"building {key} left no rest cache at {done[key]}"
        return done[key]
    return warm


# ---------------------------------------------------------------- test tiers (docs/testing.md)
# `make test-fast` runs -m "not slow". A module of its own can say `pytestmark = pytest.mark.slow`;
# these lists assign the tier of modules and tests without editing them (measurements:
# docs/testing.md).

@pytest.fixture(scope="session")
def small_rom(warm_rest_cache, tmp_path_factory):
    """A small reduced model of the coarse left eye, trained from 8 FE steps (MR 0.35, LR 0.05
    from rest), with the metadata a trained file has (both eyes' hashes, rest activations,
    envelope): {"path", "sim" (the FE Simulation after the run), "states", "activations"}. For
    plumbing tests; its accuracy away from this run is not the point."""
    from eye_orbit_core import config, reduced
    from eye_orbit_core.simulation import Simulation, load_mesh, model_hash
    warm_rest_cache()
    sim = Simulation("coarse")
    states, acts = [sim.state.copy()], []
    for _ in range(8):
        a = dict(sim.rest_activations, MR=0.35, LR=0.05)
        sim.set_activations(a)
        sim.step()
        states.append(sim.state.copy())
        acts.append(a)
    rom = reduced.train(sim.model.problem, states, sim.rest_state, energy_tol=1e-10, ecsw_tol=1e-4,
                        stretch_regions=sim.muscles)
    free = sim.model.problem._free_mask
    q = np.array([rom.V.T @ (s.u[free] - rom.u_rest[free]) for s in states])
    every = [sim.rest_activations] + acts
    cfg = config.load("calibrated")
    rom.metadata.update(
        model_hash={e: model_hash(load_mesh("coarse", e), cfg, e) for e in ("left", "right")},
        trained_eye="left", rest_activations=sim.rest_activations,
        envelope={"q_min": q.min(axis=0).tolist(), "q_max": q.max(axis=0).tolist(),
                  "activation_min": {m: min(a[m] for a in every) for m in sim.muscles},
                  "activation_max": {m: max(a[m] for a in every) for m in sim.muscles}})
    path = tmp_path_factory.mktemp("rom") / "coarse-small.npz"
    rom.save(path)
    return {"path": path, "sim": sim, "states": states, "activations": acts}


SLOW_MODULES = {
    "test_ros_node.py": "the eye_dynamics node as a process, driven over DDS",
    "test_saccade_generator.py": "saccade_generator as a process; plans on the coarse model",
    "test_saccade_planner.py": "pulse searches on the coarse model",
    "test_experiments.py": "experiments on the coarse model",
    "test_main_sequence.py": "planned saccades on the coarse model",
    "test_offline.py": "bags recorded from coarse-model runs, replayed",
    "test_identify_pretension.py": "forward runs of the coarse model inside a least-squares fit",
    "test_eye_mesh.py": "meshes the eye with gmsh (minutes)",
    "test_rom_backend.py": "trains a small reduced model from FE steps of the coarse model",
}

SLOW_TESTS = {
    "test_eye_model.py::test_rest_reaches_pretension_at_primary_gaze": "resting equilibrium of the coarse model",
    "test_eye_model.py::test_forced_duction_within_collins_1981": "static solves of the coarse model",
    "test_eye_model.py::test_experiment_cli_writes_json": "the forced-duction experiment as a process",
    "test_experiment_report.py::test_experiment_json_is_deterministic": "the forced-duction experiment, twice",
    "test_newton_dynamics.py::test_energy_conserved_with_rho_inf_1_and_drift_is_h2": "150 steps of a nonlinear beam, ~28 s CPU",
    "test_modified_newton.py::test_same_trajectory_fewer_factorizations": "two plate runs, ~17 s CPU",
    "test_predictor.py::test_a_burst_of_the_fe_eye_starts_closer_from_the_velocity": "36 FE steps of a burst, ~50 s CPU",
    "test_uniaxial_fe.py::test_single_tet_reproduces_uniaxial_law": "200 load steps at kappa 1e7 per case",
    "test_uniaxial_fe.py::test_single_tet_compressibility_error_scales_with_one_over_kappa": "two penalty solves",
    "test_activation_player.py::test_player_wall_clock_publishes_rows_in_order": "the installed executable",
    "test_activation_player.py::test_player_sim_clock_waits_for_clock": "the installed executable",
    "test_activation_player.py::test_player_bad_csv_exits_2_naming_row_and_column": "the installed executable",
    "test_activation_player.py::test_player_sigint_is_quiet": "the installed executable",
    "test_activation_player.py::test_player_loop_repeats_until_signalled": "the installed executable",
    "test_mcap_log.py::test_sigkill_mid_run": "a recording child process",
    "test_mcap_log.py::test_signal_leaves_complete_bag": "a recording child process per signal",
    "test_mcap_log.py::test_an_ignored_sigint_stays_ignored": "a recording child process",
}

# modules that need ROS 2 (rclpy or the colcon-installed executables): `-m "not ros"` leaves them out
ROS_MODULES = {"test_ros_node.py", "test_demo.py", "test_saccade_generator.py", "test_activation_player.py",
               "test_mcap_log.py", "test_offline.py", "test_demo_targets.py",
               "test_ros_shutdown.py"}


@pytest.hookimpl(tryfirst=True)  # before -m deselects by marker
def pytest_collection_modifyitems(config, items):
    modules = {}
    for item in items:
        module = item.path.name
        modules[module] = getattr(item, "module", None)
        if module in SLOW_MODULES or f"{module}::{item.originalname}" in SLOW_TESTS \
                or f"{module}::{item.name}" in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
        if module in ROS_MODULES:
            item.add_marker(pytest.mark.ros)
    # a listed test whose module was collected but defines no such function was renamed
    stale = [n for n in SLOW_TESTS if n.split("::")[0] in modules
             and not hasattr(modules[n.split("::")[0]], n.split("::")[1].split("[")[0])]
    if stale:
        raise pytest.UsageError(f"test/conftest.py SLOW_TESTS names tests that do not exist (renamed?): {stale}")

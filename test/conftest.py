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

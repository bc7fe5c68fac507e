"""The six-muscle eye: the oblique cables in EyeModel (presets coarse6 / paper6), the four-recti
presets unchanged (their model hash is the one the shipped reduced model was trained for), body
elements in the reduced problem (full basis = the FE to round-off), the six-muscle rest
(pretensions, torsion) and the node with six activation channels."""
import json

import numpy as np
import pytest

from eye_orbit_core import config
from eye_orbit_core.cable import CableLaw, MuscleCable
from eye_orbit_core.materials import muscle, neo_hooke_from_E_nu
from eye_orbit_core.mesh import Mesh, box
from eye_orbit_core.problem import Problem
from eye_orbit_core.reduced import ReducedProblem
from eye_orbit_core.reduced.plant import shipped_path
from eye_orbit_core.rigid import RigidBody, exp_so3
from eye_orbit_core.simulation import build_model, model_hash, model_spec
from test_reduced_model import moved_state  # noqa: E402

SIX = ["LR", "MR", "SR", "IR", "SO", "IO"]


def shipped_hashes():
    with np.load(shipped_path("coarse"), allow_pickle=True) as d:
        md = d["metadata"]
        md = json.loads(str(md)) if md.dtype.kind in "US" else md.item()
    return md["model_hash"]


# ------------------------------------------------------------------ presets
def test_four_recti_presets_keep_the_hash_of_the_shipped_reduced_model():
    """coarse is the mesh alone: the parameter set's `obliques` section is not part of its hash,
    so both eyes' hashes are those recorded when the shipped reduced model was trained."""
    cfg = config.load("calibrated")
    assert "obliques" in cfg  # the section exists and still does not move the four-recti hash
    recorded = shipped_hashes()
    for eye in ("left", "right"):
        _, mesh, m = build_model("coarse", cfg, eye)
        assert m.muscles == SIX[:4] and m.cable_spec() == []
        assert model_hash(mesh, cfg, eye, m.cable_spec()) == recorded[eye]


def test_six_muscle_presets_are_the_meshes_plus_two_cables_deterministic():
    cfg = config.load("calibrated")
    assert model_spec("coarse6") == {"name": "coarse6", "mesh": "coarse", "obliques": True, "dt": None}
    assert model_spec("paper6")["mesh"] == "paper" and model_spec("paper")["obliques"] is False
    _, mesh, m = build_model("coarse6", cfg)
    _, mesh4, m4 = build_model("coarse", cfg)
    assert m.muscles == SIX and list(m.cables) == ["SO", "IO"]
    assert m.problem.n_dofs == m4.problem.n_dofs  # cables add no unknowns
    assert m.pretension == {"LR": 0.08, "MR": 0.08, "SR": 0.08, "IR": 0.08, "SO": 0.034, "IO": 0.032}
    h = model_hash(mesh, cfg, "left", m.cable_spec())
    _, mesh_again, again = build_model("coarse6", cfg)
    assert h == model_hash(mesh_again, cfg, "left", again.cable_spec())
    assert h != model_hash(mesh4, cfg, "left")
    # what the hash covers: the cables' F_max and the obliques' pretension
    other = json.loads(json.dumps(cfg))
    other["obliques"]["pretension"]["SO"] = 0.035
    assert model_hash(mesh, other, "left", m.cable_spec()) != h
    spec = m.cable_spec()
    spec[0]["law"]["area"] *= 1.01
    assert model_hash(mesh, cfg, "left", spec) != h


def test_six_muscle_outputs_at_the_reference_pose():
    """Cable tension, length and section point from the model, as for the recti: at the reference
    pose a cable at activation a pulls a F_max f_L(1), its length is its rest length, and the
    moment of its reported force about the centre is its generalized torque."""
    _, _, m = build_model("coarse6", "calibrated")
    m.set_activations({"SO": 0.3, "IO": 0.1})
    s = m.problem.initial_state()
    T = m.muscle_tensions(s)
    fl1 = np.exp(-(1 / 1.05 - 1) ** 2 / 0.15)
    assert T["SO"] == pytest.approx(0.3 * 0.6031 * fl1, rel=1e-12)
    assert T["IO"] == pytest.approx(0.1 * 0.5590 * fl1, rel=1e-12)
    L = m.muscle_lengths(s)
    assert L["SO"] == pytest.approx(m.path_length0["SO"], rel=1e-14)
    # a turned globe: the reported force x lever is the cable's torque -T R g_rot
    s.bodies[0].R = exp_so3([0.01, -0.02, 0.03])  # small: the tissue is not moved with it
    s.bodies[0].c = np.array([-1e-4, 2e-5, 1e-5])
    F, P = m.muscle_forces(s), m.section_points(s)
    centre = m.globe.centre + s.bodies[0].c
    for k in ("SO", "IO"):
        c = m.cables[k]
        ell, g, _ = c.length_derivatives(s.bodies[0].c, s.bodies[0].R)
        Tk = np.linalg.norm(F[k])
        assert np.allclose(F[k], -Tk * g[:3], rtol=0, atol=1e-12 * Tk)
        assert np.allclose(np.cross(P[k] - centre, F[k]), -Tk * s.bodies[0].R @ g[3:], rtol=0, atol=1e-12 * Tk)
        assert abs(np.linalg.norm(P[k] - centre) - c.radius) < 1e-12


def test_six_muscles_need_the_hill_law_and_the_oblique_pretensions(tmp_path):
    with pytest.raises(ValueError, match="not hill"):
        build_model("coarse6", "seed")
    data = json.loads(json.dumps(__import__("yaml").safe_load(open(config.CONFIG_DIR / "calibrated.yaml"))))
    del data["obliques"]
    cfg = config.validate(data)
    with pytest.raises(ValueError, match="no `obliques` section"):
        build_model("coarse6", cfg)
    data["obliques"] = {"pretension": {"SO": "30 mN"}}
    with pytest.raises(config.ConfigError, match="SO and IO"):
        config.validate(data)
    yml = tmp_path / "m.yaml"
    yml.write_text("mesh: coarse\nobliques: yes please\n")
    with pytest.raises(ValueError, match="obliques must be true or false"):
        model_spec(str(yml))
    yml.write_text("mesh: coarse\nobliques: true\n")
    assert model_spec(str(yml))["obliques"] is True


# ------------------------------------------------------------- reduced problem
def cable_block():
    """A 4-element muscle/fat block clamped at x = 0, a plate at x = L carrying an active,
    wrapped cable (origin and pulley fixed) and a force-velocity factor."""
    L, W = 0.02, 0.004
    mesh = box(L, W, W, 4, 1, 1, origin=(0.0, -W / 2, -W / 2))
    c = mesh.nodes[mesh.tets].mean(axis=1)
    mesh = Mesh(mesh.nodes, mesh.tets, np.where(c[:, 0] < L / 2, 0, 1), {"muscle": 0, "fat": 1}, None,
                mesh.node_sets, mesh.surface_sets)
    mesh.fibres[:] = (1.0, 0.0, 0.0)
    mus = muscle(17.92e3, 15.0, 1.0, 0.7866, kappa=100.0, density=1060.0, viscosity=1.0, volumetric="nodal",
                 hill=(2e5, 0.5, 1.0, 3.0))
    fat = neo_hooke_from_E_nu(2000.0, 0.49, density=1000.0, volumetric="nodal", viscosity=1.0)
    pb = Problem(mesh, {"muscle": mus, "fat": fat}, mass_damping=3.0)
    pb.fix(mesh.node_sets["xmin"])
    centre = np.array([L, 0.0, 0.0])
    pb.add_rigid_body(RigidBody("plate", mesh.node_sets["xmax"], 7.5e-3, 7.5e-3 * W ** 2 / 6, centre))
    pb.set_activation("muscle", 0.2)
    law = CableLaw.from_set("calibrated", 0.6)
    ins = centre + 0.003 * np.array([0.0, np.cos(2.5), np.sin(2.5)])
    cable = MuscleCable("c", centre + [0.0, 0.03, -0.02], [centre + [0.0, 0.015, 0.0]], ins, centre, law,
                        activation=0.3, rest_length=None)
    pb.add_body_element("plate", cable)
    return pb.finalize(), cable


def test_reduced_problem_with_a_body_element_is_the_fe_with_the_full_basis(rng):
    """Full basis, every unit at weight 1: residual, tangent (with the cable's stiffness and
    force-velocity damping) and energy equal Problem.evaluate's to round-off."""
    pb, cable = cable_block()
    s = moved_state(pb, rng)  # displaced, rotated, spinning: every term of the residual is on
    load = cable.load(s.t, s.bodies[0].c, s.bodies[0].R, s.v[-6:])
    assert cable.wraps(s.bodies[0].c, s.bodies[0].R) and load.tension > 0.05
    assert np.abs(load.damping).max() > 0  # the force-velocity term is in the tangent
    rp = ReducedProblem(pb, np.eye(pb.n_free), np.zeros((pb.mesh.n_nodes, 3)))
    rs = rp.reduce(s)
    for dynamic in (True, False):
        r, data, info = pb.evaluate(s, 3e5, 600.0, dynamic=dynamic)
        K = pb.matrix(data).toarray()
        rr, KK, ii = rp.evaluate(rs, 3e5, 600.0, dynamic=dynamic)
        assert np.abs(r - rr).max() <= 1e-13 * np.abs(r).max()
        assert np.abs(K - KK).max() <= 1e-13 * np.abs(K).max()
        assert abs(ii["energy"] - info["energy"]) <= 1e-14 * abs(info["energy"])
    # and the cable is really in both: without it the body rows differ by its force
    d = rp.body_dof0[0]
    pb._body_elements.clear()
    r0 = pb.evaluate(s, dynamic=False)[0]
    static = cable.load(s.t, s.bodies[0].c, s.bodies[0].R)
    assert np.allclose(rr[d:d + 6] - r0[-6:], static.force, rtol=1e-10, atol=1e-14)


# ------------------------------------------------------------------ rest (slow)
@pytest.mark.slow
def test_six_muscle_coarse_rest_meets_pretensions_with_zero_torsion():
    """The rest solve with the obliques (equilibrium.py: per antagonist pair): each pair's mean
    tension at the mean of its targets (80 / 80 / 33 mN) to 1 %, line of sight primary and
    torsion zero to 0.01 deg (the brief asks |torsion| <= 0.2 deg). Within the pairs the
    tensions differ as the angles need (LR < MR: the obliques abduct), each one still pulling."""
    from eye_orbit_core.simulation import Simulation
    sim = Simulation("coarse6", "calibrated")
    assert sim.muscles == SIX and list(sim.rest_activations) == SIX
    s = sim.rest_state
    T = sim.model.muscle_tensions(s)
    for pair, target in ((("LR", "MR"), 0.08), (("SR", "IR"), 0.08), (("SO", "IO"), 0.033)):
        assert abs(0.5 * (T[pair[0]] + T[pair[1]]) - target) <= 0.01 * target, (pair, T)
    assert all(t > 0.02 for t in T.values()), T
    assert T["MR"] > T["LR"]
    yaw, pitch, roll = sim.model.gaze_deg(s)
    assert abs(yaw) < 0.01 and abs(pitch) < 0.01 and abs(roll) < 0.01, (yaw, pitch, roll)
    d = sim.describe()
    assert d["muscles"] == SIX and len(d["rest_activations"]) == 6 and d["model"] == "coarse6"
    out = sim.outputs()
    assert list(out["muscle_tension"]) == SIX and list(out["muscle_length"]) == SIX
    assert out["muscle_tension"]["SO"] == pytest.approx(T["SO"], rel=1e-9)


def test_cli_model_choices_are_the_presets():
    from eye_orbit_core import cli
    from eye_orbit_core.simulation import PRESETS
    assert cli.MODELS == list(PRESETS)


# ------------------------------------------------------------------ node (ros, slow)
@pytest.mark.slow
@pytest.mark.ros
def test_node_with_six_muscles_takes_six_channels_rejects_four_and_its_bag_replays(tmp_path):
    """The node on coarse6 (FE): six channels named by the model, a four-value message rejected
    while the node keeps running, six muscle paths in the markers; its bag lists six muscles,
    replays to the logged gaze exactly and is analysed."""
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64, Float64MultiArray

    from eye_orbit_core import cli
    from eye_orbit_ros.eye_dynamics import EyeDynamics
    from eye_orbit_ros.mcap_log import read_bag
    ctx = Context()
    rclpy.init(context=ctx, domain_id=97)
    node = None
    bag = tmp_path / "six.mcap"
    try:
        node = EyeDynamics(autostart=False, context=ctx,
                           parameter_overrides=[Parameter("model", value="coarse6"), Parameter("backend", value="fe"),
                                                Parameter("log.enabled", value=True),
                                                Parameter("log.path", value=str(bag)),
                                                Parameter("output_rate_hz", value=1000.0)])
        sim = node.sim
        assert list(node.get_parameter("muscle_names").value) == SIX == sim.muscles
        assert sorted(node.sub_one) == sorted(SIX)
        rest = [sim.rest_activations[m] for m in SIX]
        node.runner.publish_current()
        node._on_activations(Float64MultiArray(data=rest[:4]))  # a four-muscle command
        assert node.runner.counters["rejected_length"] == 1
        cmd = [rest[0], rest[1], rest[2], rest[3], rest[4] + 0.05, rest[5]]
        node._on_activations(Float64MultiArray(data=cmd))
        node._on_activation("IO", Float64(data=rest[5] + 0.02))
        ok, msg = node.runner.step()  # the node keeps running and applies the six-value command
        assert ok, msg
        assert [sim.activations[m] for m in SIX] == cmd[:5] + [rest[5] + 0.02]
        for _ in range(2):
            assert node.runner.step()[0]
        strips = [mk for mk in node._markers(sim.outputs(), sim.state, 0).markers if mk.ns == "muscle_paths"]
        assert [mk.text for mk in strips] == SIX and len(strips[4].points) > 4  # SO: origin, trochlea, arc
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        rclpy.shutdown(context=ctx)
    meta = read_bag(bag).eye_orbit()
    assert meta["model"] == "coarse6" and meta["muscles"] == SIX and len(meta["rest_activations"]) == 6
    out = tmp_path / "replay.json"
    assert cli.main(["replay", str(bag), "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["steps"] == 3 and res["max_difference_rad"] == 0.0, res
    assert cli.main(["analyze", str(bag), "--out", str(tmp_path / "analysis")]) == 0
    assert (tmp_path / "analysis" / "summary.json").is_file()

"""The oblique muscles (SO, IO) as muscle cables on the globe: their anatomy and how a model adds
them. EyeModel(..., obliques=True) (the six-muscle presets coarse6, paper6) builds them with
oblique_cables; add_oblique_cables works on any Problem with a globe body (docs/obliques.md).

Coordinates: right eye, frame x anterior, y superior, z lateral, metres, mapped to the orbit frame
of either eye by anatomy.to_orbit exactly like the recti's (the right eye is the mirror image).
Source: reference_values.yaml geometry.muscle_path_points_eye_frame (mitkof6/upat_eye_model,
UPAT_Eye_Model_Passive_Pulleys_v4.osim, after Iskander et al. 2018) and millard_muscle_params
(upat ms.tex Table 2: F_max, tendon slack length).
"""
import numpy as np

from .anatomy import to_orbit, unit
from .cable import CableLaw, MuscleCable

OBLIQUES = {
    # SO: annulus of Zinn -> trochlea (the pulley it slides through) -> behind the equator,
    # superior-temporal
    "SO": {"origin": [-0.0308342, 0.00114521, -0.0164402], "pulley": [0.0082, 0.0122, -0.0152],
           "insertion": [-0.0044, 0.011, 0.0029], "max_force_N": 0.6031, "tendon_slack_m": 0.0265},
    # IO: anterior orbital floor, nasal -> its pulley under the globe -> behind the equator, temporal
    "IO": {"origin": [0.0113, -0.0154, -0.0111], "pulley": [-0.00718, -0.0135, 0.0],
           "insertion": [-0.008, 0.0, 0.009], "max_force_N": 0.5590, "tendon_slack_m": 0.0015},
}


def oblique_cables(eye="left", globe_radius=0.012, centre=(0.0, 0.0, 0.0), parameter_set="calibrated",
                   activation=None, names=("SO", "IO")):
    """{name: MuscleCable} of the obliques in the orbit frame of `eye`: the calibrated muscle law
    with the muscle's F_max, a rigid tendon of its tendon slack length, rest length = the path
    length at primary gaze, insertion projected onto the globe (as anatomy.MusclePath does).
    parameter_set: a set name or path, or a validated config dict; activation: {name: number or
    function of time} (default 0)."""
    centre = np.asarray(centre, float)
    activation = activation or {}
    out = {}
    for n in names:
        if n not in OBLIQUES:
            raise ValueError(f"unknown oblique {n!r}; known: {', '.join(OBLIQUES)}")
        d = OBLIQUES[n]
        law = CableLaw.from_set(parameter_set, d["max_force_N"], tendon_length=d["tendon_slack_m"])
        origin, pulley, ins = (centre + to_orbit(d[k], eye) for k in ("origin", "pulley", "insertion"))
        ins = centre + globe_radius * unit(ins - centre)
        out[n] = MuscleCable(n, origin, [pulley], ins, centre, law, activation.get(n, 0.0))
    return out


def add_oblique_cables(problem, body="globe", eye="left", globe_radius=0.012, **kwargs):
    """Add the oblique cables (oblique_cables) to a Problem's globe body; returns them by name."""
    b = problem.body_index(body) if isinstance(body, str) else body
    cables = oblique_cables(eye, globe_radius, problem.bodies[b].centre, **kwargs)
    for cable in cables.values():
        problem.add_body_element(b, cable)
    return cables

"""A trained reduced model in one .npz file: basis, expansion point, rest state, sampled units
and weights, projected mass, the stretch weights of its muscles' path lengths and the section
weights of their tensions, and metadata
(the FE model hash it was trained for, the parameter set, the training commands and fit
residuals). Loading it checks the hash: a reduced model is only valid for the FE model it was
trained from."""
import json
from dataclasses import dataclass, field

import numpy as np

from ..problem import BodyState
from .inertia import ReducedInertia
from .outputs import SectionForce, StretchWeights
from .reduced_problem import ReducedProblem, ReducedState, Sampling, basis_node_field

_MIRROR = np.array([1.0, -1.0, 1.0])

FORMAT = 1


class ModelMismatchError(ValueError):
    """The reduced model was trained for another FE model."""


@dataclass
class ReducedModel:
    V: np.ndarray                 # (n_free, r) orthonormal POD basis
    u_rest: np.ndarray            # (n, 3) expansion point (carries the prescribed values)
    rest_bodies: list             # BodyState per rigid body at rest
    sampling: Sampling
    inertia: dict                 # ReducedInertia.arrays()
    metadata: dict = field(default_factory=dict)  # model_hash, parameter_set, training, fits
    stretch: dict = field(default_factory=dict)   # region -> (elements, weights) of its fibre-stretch mean
    sections: dict = field(default_factory=dict)  # region -> (elements, weights) of its section force

    @property
    def r(self):
        return self.V.shape[1]

    def problem_for(self, problem, model_hash=None):
        """The ReducedProblem of this model on its FE problem (checked against model_hash)."""
        self.check(model_hash)
        return ReducedProblem(problem, self.V, self.u_rest, self.sampling, ReducedInertia.from_arrays(self.inertia))

    def stretch_for(self, rp, region):
        """The trained StretchWeights of a region (a muscle's path length / reference length)."""
        if region not in self.stretch:
            raise KeyError(f"no stretch weights for {region!r} in this reduced model (has {sorted(self.stretch)})")
        return StretchWeights(rp, *self.stretch[region])

    def section_for(self, rp, region, elements, distal):
        """A region's SectionForce across the section before `distal`: the trained weighted subset
        where this model has one, else the exact sum over every straddling element."""
        if region in self.sections:
            return SectionForce(rp, elements, distal, *self.sections[region])
        return SectionForce(rp, elements, distal)

    def rest_state(self, t=0.0):
        """The resting state in reduced coordinates (q = 0 at u_rest, no motion)."""
        z = np.zeros(self.r + 6 * len(self.rest_bodies))
        return ReducedState(t, np.zeros(self.r), [b.copy() for b in self.rest_bodies], z.copy(), z.copy(), z.copy())

    def hashes(self):
        """{eye: FE model hash} this model is valid for (a single hash: the eye it was trained on)."""
        h = self.metadata.get("model_hash")
        return dict(h) if isinstance(h, dict) else {self.metadata.get("trained_eye", "left"): h}

    def check(self, model_hash):
        """The eye this model serves for FE model `model_hash` (None: no check, the trained eye);
        ModelMismatchError if it was trained for another FE model."""
        hashes = self.hashes()
        if model_hash is None:
            return self.metadata.get("trained_eye", "left")
        for eye, h in hashes.items():
            if h == model_hash:
                return eye
        raise ModelMismatchError(f"this reduced model was trained for FE model hash "
                                 f"{', '.join(f'{h} ({e})' for e, h in hashes.items())}, not {model_hash}: "
                                 "train one for this model with `eye-orbit rom train`")

    def mirrored(self, problem):
        """The same model for the other eye, on that eye's FE problem. The other eye's mesh is this
        one mirrored y -> -y with node and element order kept (mesh_io.mirror), so its tissue
        modes are these with the y components negated, its rest poses are mirrored
        (c -> S c, R -> S R S), the sampled units and weights are the same units, and only the
        mass is projected again."""
        free = problem._free_mask
        flip = np.broadcast_to(_MIRROR, free.shape)[free]
        V = self.V * flip[:, None]
        S = np.diag(_MIRROR)
        bodies = [BodyState(b.c * _MIRROR, S @ b.R @ S) for b in self.rest_bodies]
        inertia = ReducedInertia(problem.finalize(), basis_node_field(problem, V)).arrays()
        meta = dict(self.metadata, mirrored_from=self.metadata.get("trained_eye", "left"))
        return ReducedModel(V, self.u_rest * _MIRROR, bodies, self.sampling, inertia, meta, dict(self.stretch),
                            dict(self.sections))

    def save(self, path):
        arrays = {"V": self.V, "u_rest": self.u_rest,
                  "rest_c": np.array([b.c for b in self.rest_bodies]).reshape(-1, 3),
                  "rest_R": np.array([b.R for b in self.rest_bodies]).reshape(-1, 3, 3),
                  "elements": self.sampling.elements, "element_weights": self.sampling.element_weights,
                  "groups": self.sampling.groups, "group_weights": self.sampling.group_weights,
                  "metadata": np.array(json.dumps({"format": FORMAT, **self.metadata, "stretch": sorted(self.stretch),
                                                   "sections": sorted(self.sections)}, default=str))}
        for region, (el, w) in self.stretch.items():
            arrays[f"stretch_elements/{region}"], arrays[f"stretch_weights/{region}"] = el, w
        for region, (el, w) in self.sections.items():
            arrays[f"section_elements/{region}"], arrays[f"section_weights/{region}"] = el, w
        arrays.update({f"mass_{k}": np.asarray(v) for k, v in self.inertia.items()})
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path, model_hash=None):
        """Read a model; with model_hash, refuse one trained for another FE model."""
        try:
            d = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise ValueError(f"reduced model {path}: not readable ({e})") from None
        with d:
            try:
                meta = json.loads(str(d["metadata"]))
                if meta.get("format") != FORMAT:
                    raise ValueError(f"reduced model {path}: format {meta.get('format')}, this code reads {FORMAT}; "
                                     "train it again with `eye-orbit rom train`")
                bodies = [BodyState(c.copy(), R.copy()) for c, R in zip(d["rest_c"], d["rest_R"])]
                stretch = {k: (d[f"stretch_elements/{k}"], d[f"stretch_weights/{k}"]) for k in meta.pop("stretch", [])}
                sections = {k: (d[f"section_elements/{k}"], d[f"section_weights/{k}"])
                            for k in meta.pop("sections", [])}
                model = cls(d["V"], d["u_rest"], bodies,
                            Sampling(d["elements"], d["element_weights"], d["groups"], d["group_weights"]),
                            {k: d[f"mass_{k}"] for k in ReducedInertia.ARRAYS}, meta, stretch, sections)
            except KeyError as e:
                raise ValueError(f"reduced model {path}: missing {e}; "
                                 "train it again with `eye-orbit rom train`") from None
        model.check(model_hash)
        return model

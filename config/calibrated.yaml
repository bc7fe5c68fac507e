# Physically consistent parameter set (physics.md section 3): the same laws as the seed set,
# with values from measurements or calibrated against a stated target (docs/model.md).
parameter_set: calibrated
description: physiological densities, activation mapped through a maximal active stress, calibrated mu and fat
muscle:
  # calibrated: forced-duction nasal stiffness 0.115 N*mm/deg on the paper mesh, inside Collins et al. 1981
  # (scripts/calibrate_forced_duction.py: 0.1817 x the seed constant read as kPa, 17.92 kPa; docs/model.md)
  mu: 3.256 kPa
  alpha: 15.0             # seed fit (Robinson 1969 length-tension data)
  beta: 1.0               # seed fit
  w0: 0.7866              # seed fit
  kappa: 100.0            # coupled-penalty exponent: bulk ~ mu (2 kappa + 1)/2 ~ 100 mu; |J - 1| ~ ln(2p/mu)/(2 kappa) < 2 % (docs/model.md)
  density: 1060 kg/m^3    # skeletal muscle (Leonard et al. 2021)
  viscosity: 0 Pa s
  # activation a in [0, 1] drives a Hill-type fibre stress a * max_active_stress * f_L(stretch) added to
  # the passive Ehret law (materials.muscle): Ehret's w_a sits inside exp(alpha I) and halves the
  # force per ~5 % of shortening, so the recti could not hold more than 13.7 deg (docs/model.md)
  activation_mapping: hill
  # F_max ~ 1.2-1.6 N (upat model, Millard parameters) over ~14 mm^2 of cross-section
  max_active_stress: 100 kPa
  force_length_width: 0.15  # f_L = exp(-(stretch/optimal - 1)^2 / 0.15) (Thelen 2003 form)
  optimal_stretch: 1.05     # the recti work on the ascending limb (their force grows with length)
  # force-velocity (Hill 1938, a/F0 = 0.25): extraocular muscle shortens about twice as fast as
  # fast limb muscle (~10 lengths/s; Close & Luff 1974); without it a bursting muscle's belly
  # collapses onto its tendon (docs/model.md)
  max_shortening_rate: 20 1/s
  pretension: {LR: 80 mN, MR: 80 mN, SR: 80 mN, IR: 80 mN}   # Simonsz & Spekreijse 1996 (as seed)
fat:
  # E = 300 Pa: the seed paper's intraconal value and the low end of the measured range 0.3-3 kPa
  # (reference_values.yaml: E ~ 3 G, G = 2 c10 = 290 Pa, Sci Rep 2024; Yoo et al. bovine fat)
  intraconal: {E: 300 Pa, nu: 0.49, density: 1000 kg/m^3, viscosity: 21 Pa s}
  extraconal: {E: 300 Pa, nu: 0.49, density: 1000 kg/m^3, viscosity: 21 Pa s}
  # viscosity: calibrated so that the orbit's rotational damping is the Delft pig-orbit value
  # 0.64e-3 N m s/rad: 15 Pa s (a sphere turning in a viscous medium, eta = c / (8 pi a^3), a = 12 mm)
  # gave 0.45e-3 on the coarse mesh (scripts/measure_damping.py), so fat and contact are scaled x1.42
# calibrated together with mu (same factor, from 300 Pa): a soft layer that lets muscles and fat slide on the globe
contact: {E: 54.5 Pa, nu: 0.49, density: 1000 kg/m^3, viscosity: 7 Pa s}
globe:
  density: 1036 kg/m^3    # 7.5 g globe of the open eye models (upat)
  radius: 12 mm
  # retraction_stiffness (N/m, along the line of sight; default 0) is available but off: with
  # 2000 N/m the recti rest near their reference length and can hold 14 deg (without it they rest
  # 7 % short and their static reach is 13.7 deg), but at primary gaze the horizontal pair can
  # then no longer balance at equal tension (LR 87.6 / MR 72.8 mN on the coarse mesh, outside the
  # +-5 % pretension target). docs/validation.md
# the two oblique cables of the six-muscle models (coarse6, paper6; docs/obliques.md); the four-recti
# models do not read this section. No measured oblique tension at primary gaze is in
# reference_values.yaml: each oblique gets the recti's fraction of F_max, 80 mN of their mean 1.412 N
# = 5.67 % (millard_muscle_params: SO 0.6031 N -> 34 mN, IO 0.5590 N -> 32 mN). The lumped models of
# Robinson (1975, Invest Ophthalmol 14:801) and Miller & Robinson (1984, Comput Biomed Res 17:436)
# also hold the obliques at primary gaze with less force than the recti (their tables not checked). The rest solve holds the pair's mean tension; their
# difference is what sets torsion to zero (equilibrium.py).
obliques:
  pretension: {SO: 34 mN, IO: 32 mN}
dynamics:
  mass_damping: 0 1/s
  rho_inf: 0.8
  dt: 1 ms
# neural drive -> activation, first order (eye_orbit_core/activation.py): the upat eye model's Millard
# muscles, 5 ms / 5 ms (ms.tex Table 2; reference_values.yaml millard_muscle_params). An input filter,
# not part of the FE model (the model hash leaves it out). Off unless asked for (Simulation
# activation_dynamics=True, node parameter activation_dynamics, experiment --activation-dynamics).
activation_dynamics:
  tau_activation: 5 ms
  tau_deactivation: 5 ms

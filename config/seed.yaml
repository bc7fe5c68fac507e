# The seed paper's set-up, exactly as printed (Karami & Eghtesad), to reproduce it and show
# where it departs from physiology (../shared/spec/physics.md section 3).
# Values the paper does not print are marked "substitute" with their source.
parameter_set: seed
description: constants as printed in the seed paper
muscle:
  mu: 17.92 Pa            # printed "17.92 (Pa)"; see physics.md 3.1 for why this cannot hold
  alpha: 15.0             # printed
  beta: 1.0               # printed
  w0: 0.7866              # printed
  kappa: 100.0            # coupled-penalty exponent: bulk ~ mu (2 kappa + 1)/2 ~ 100 mu; |J - 1| ~ ln(2p/mu)/(2 kappa) < 2 % (docs/model.md)
  density: 1870 kg/m^3    # printed (Lockwood-Cooke et al. 1999); ~1.8x skeletal muscle
  viscosity: 0 Pa s       # the paper ignores viscosity
  activation_mapping: identity   # seed: the topic's activation is the law's w_a itself
  pretension: {LR: 80 mN, MR: 80 mN, SR: 80 mN, IR: 80 mN}   # printed (Simonsz & Spekreijse 1996)
fat:
  intraconal: {E: 300 Pa, nu: 0.49, density: 1000 kg/m^3, viscosity: 0 Pa s}   # printed E, density
  # substitute: Schutte 2006 Table 1 is missing from the paper; E_fat_equivalent of reference_values.yaml
  extraconal: {E: 870 Pa, nu: 0.49, density: 1000 kg/m^3, viscosity: 0 Pa s}
# substitute: the paper's "thin low elasticity layers" have no printed modulus; a third of the intraconal fat
contact: {E: 100 Pa, nu: 0.49, density: 1000 kg/m^3, viscosity: 0 Pa s}
globe:
  density: 1270 kg/m^3    # printed (from Robinson 1981): 9.2 g at r = 12 mm
  radius: 12 mm
dynamics:
  mass_damping: 0 1/s     # no damping in the paper
  rho_inf: 0.8            # our choice: generalized-alpha dissipation (the paper's integrator is unnamed)
  dt: 1 ms
activation_dynamics: null   # the paper drives w_a directly (no excitation-to-activation dynamics)

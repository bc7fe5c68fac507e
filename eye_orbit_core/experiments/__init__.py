"""Experiments on the eye model, each a function returning a JSON-ready dict."""

# Offline runs may halve a failing step down to 1/256 of dt (the node stops at 1/16): the seed
# set's ramp on the paper mesh crushes the 100 Pa contact layer under the MR to J ~ 0.02 and needs
# up to 15 sub-steps per 1 ms step there; steps that converge at 1/16 are unchanged by this.
MAX_CUTS = 8

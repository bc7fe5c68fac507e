"""Experiments on the eye model, each a function returning a JSON-ready dict."""

# Offline runs may halve a failing step down to 1/256 of dt (the node stops at 1/16): the seed
# set's ramp on the paper mesh crushes the 100 Pa contact layer under the MR to J ~ 0.02 and needs
# up to 15 sub-steps per 1 ms step there; steps that converge at 1/16 are unchanged by this.
MAX_CUTS = 8


def case_progress(progress, i, n):
    """The progress(k, total=None) of case i of n as a fraction of the whole: case i's own
    counts move the caller's progress from i to i + 1 of n (an open-ended count, such as a rest
    solve's or a planner's, keeps it at i but still reports that work goes on)."""
    if progress is None:
        return None
    return lambda k, total=None: progress(i + (min(k / total, 1.0) if total else 0.0), n)

"""Passive fit of the muscle law: recovers the generating parameters from synthetic data."""
import numpy as np
import pytest

from eye_orbit_core.fitting import fit_passive, passive_force, read_length_tension

TRUE = dict(alpha=15.0, beta=1.0, w0=0.7866, mu=17.92e3)
AREA = 15e-6
START = dict(alpha=8.0, beta=3.0, w0=0.5, mu=5e3)


def synthetic(noise, seed=0, n=41):
    lam = np.linspace(0.9, 1.3, n)
    f = passive_force(lam, **TRUE, area=AREA)
    rng = np.random.default_rng(seed)
    return lam, f * (1 + noise * rng.standard_normal(n))


def test_exact_data_recovers_parameters():
    lam, f = synthetic(0.0)
    fit = fit_passive(lam, f, AREA, initial=START)
    for k, v in TRUE.items():
        assert fit.params[k] == pytest.approx(v, rel=1e-6), k


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noisy_data_recovers_parameters_within_their_errors(seed):
    lam, f = synthetic(0.01, seed)
    fit = fit_passive(lam, f, AREA, initial=START)
    for k, v in TRUE.items():
        # 1 % noise leaves alpha, beta, mu correlated: the truth lies within 3 standard errors
        assert abs(fit.params[k] - v) < 3 * fit.std_errors[k], (k, fit.params[k], fit.std_errors[k])
    # and the fitted curve follows the true one to about the noise level
    true = passive_force(lam, **TRUE, area=AREA)
    assert np.max(np.abs(fit.predict(lam) - true) / np.abs(true).max()) < 0.01


def test_fixed_beta_tightens_the_fit():
    lam, f = synthetic(0.01, 3)
    fit = fit_passive(lam, f, AREA, initial=START, fixed={"beta": 1.0})
    assert fit.params["beta"] == 1.0 and fit.std_errors["beta"] == 0.0
    for k in ("alpha", "w0", "mu"):
        assert fit.params[k] == pytest.approx(TRUE[k], rel=0.1), k


def test_csv_reading_and_errors(tmp_path):
    good = tmp_path / "d.csv"
    good.write_text("stretch,force_N,note\n" + "".join(f"{1 + 0.05 * i},{0.01 * i},x\n" for i in range(6)))
    lam, f = read_length_tension(good)
    assert lam.tolist() == [1 + 0.05 * i for i in range(6)] and f[-1] == pytest.approx(0.05)
    bad = tmp_path / "b.csv"
    bad.write_text("lam,F\n1,2\n")
    with pytest.raises(ValueError, match=r"missing column\(s\) \['force_N', 'stretch'\]"):
        read_length_tension(bad)
    bad.write_text("stretch,force_N\n1,abc\n1,2\n1,2\n1,2\n1,2\n")
    with pytest.raises(ValueError, match="non-numeric"):
        read_length_tension(bad)
    bad.write_text("stretch,force_N\n1,2\n")
    with pytest.raises(ValueError, match="at least 5 points"):
        read_length_tension(bad)
    with pytest.raises(ValueError, match="unknown parameter"):
        fit_passive(lam, f, AREA, fixed={"gamma": 1.0})

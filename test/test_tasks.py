"""Dask task runs: one worker and two give the same results, a killed run resumes, bad input."""
import numpy as np
import pytest

from eye_orbit_core import tasks

pytestmark = pytest.mark.slow  # starts local clusters (a few seconds each)


def settle(seed, n=200):
    """A small deterministic computation standing in for one FE trajectory."""
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((n, n))
    return {"seed": seed, "x": np.linalg.solve(a @ a.T + n * np.eye(n), rng.standard_normal(n))}


def fails_on(seed, bad):
    if seed == bad:
        raise RuntimeError(f"case {seed} cannot be solved")
    return seed * 10


CASES = {f"c{k}": {"seed": k} for k in range(5)}


def test_two_workers_give_what_one_gives(tmp_path):
    one = tasks.run_cases(settle, CASES, tmp_path / "one", workers=1)
    two = tasks.run_cases(settle, CASES, tmp_path / "two", workers=2)
    assert list(one) == list(two) == list(CASES)
    for k in CASES:
        assert np.array_equal(one[k]["x"], two[k]["x"])
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == sorted(f"{k}.pkl" for k in CASES)


def test_a_stopped_run_resumes_with_what_it_stored(tmp_path):
    cases = {f"c{k}": {"seed": k, "bad": 3} for k in range(5)}
    with pytest.raises(RuntimeError, match="case 3"):
        tasks.run_cases(fails_on, cases, tmp_path, workers=1)
    stored = {p.stem for p in tmp_path.glob("*.pkl")}
    assert "c3" not in stored and stored  # the cases that finished are kept
    # the rerun computes only what is missing: the stored cases are read back, not recomputed
    for k in stored:
        tasks._save(tmp_path / f"{k}.pkl", "from the first run")
    seen = []
    out = tasks.run_cases(fails_on, {k: dict(v, bad=-1) for k, v in cases.items()}, tmp_path, workers=1,
                          progress=lambda d, n: seen.append((d, n)))
    assert all(out[k] == "from the first run" for k in stored)
    assert out["c3"] == 30
    assert seen[0] == (len(stored), 5) and seen[-1] == (5, 5)


def test_bad_keys_and_unreachable_scheduler(tmp_path):
    with pytest.raises(ValueError, match="plain file name"):
        tasks.run_cases(settle, {"../x": {"seed": 1}}, tmp_path)
    with pytest.raises(ConnectionError, match="127.0.0.1:9"):
        tasks.connect("tcp://127.0.0.1:9")

"""Shared helpers of the benchmarks: machine description, timing, the ~31k-tet test mesh."""
import os
import platform
import resource
import statistics
import time


def machine():
    """CPU model, cores and library versions, as printed lines."""
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numba
    import numpy
    import scipy
    try:
        from importlib.metadata import version
        sks = version("scikit-sparse")
    except Exception:  # noqa: BLE001 - optional dependency
        sks = "not installed"
    return [f"cpu: {cpu}",
            f"cores available: {len(os.sched_getaffinity(0))} (os.cpu_count {os.cpu_count()}), "
            f"numba threads: {numba.get_num_threads()}",
            f"python {platform.python_version()}, numpy {numpy.__version__}, scipy {scipy.__version__}, "
            f"numba {numba.__version__}, scikit-sparse {sks}"]


def median_time(fn, repeats, clock=time.perf_counter):
    """Median time (s; wall, or `clock`, e.g. time.process_time) of fn() over `repeats` calls,
    after one warm-up call (JIT)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return statistics.median(times)


def peak_rss_mb():
    """Peak resident set size of this process (MB, Linux ru_maxrss is in kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def test_mesh():
    """box(0.04, 0.04, 0.02) with 22 x 22 x 11 cells: 31944 tets, 6348 nodes."""
    from eye_orbit_core.mesh import box
    return box(0.04, 0.04, 0.02, 22, 22, 11)

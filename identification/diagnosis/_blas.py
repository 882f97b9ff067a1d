"""One BLAS thread while a diagnosis runs.

The fits' linear algebra is on tall, thin Jacobians (thousands of residuals by a few dozen
parameters): a threaded OpenBLAS spends far longer synchronising its threads than
computing there, the more so when the candidate fits already occupy every core with
worker processes (measured: one SVD of a 9320 x 26 Jacobian, 0.1-0.3 s with the default
threads on 2 busy cores, 6 ms with one). :func:`single_thread` sets every OpenBLAS loaded
in the process (numpy's and scipy's wheels bundle their own) to one thread and gives the
previous count back; where no OpenBLAS is found it does nothing.
"""
import ctypes
import re
from contextlib import contextmanager

_SET = ("openblas_set_num_threads", "scipy_openblas_set_num_threads",
        "scipy_openblas_set_num_threads64_", "openblas_set_num_threads64_")
_GET = ("openblas_get_num_threads", "scipy_openblas_get_num_threads",
        "scipy_openblas_get_num_threads64_", "openblas_get_num_threads64_")


def _libraries():
    """``(set, get)`` C functions of every OpenBLAS mapped into this process."""
    try:
        with open("/proc/self/maps") as f:
            paths = sorted({m.group(1) for line in f
                            if (m := re.search(r"(/\S*openblas\S*\.so\S*)", line))})
    except OSError:
        return []
    out = []
    for p in paths:
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        s = next((getattr(lib, n) for n in _SET if hasattr(lib, n)), None)
        g = next((getattr(lib, n) for n in _GET if hasattr(lib, n)), None)
        if s is not None and g is not None:
            g.restype = ctypes.c_int
            out.append((s, g))
    return out


def set_threads(n):
    """Set every loaded OpenBLAS to ``n`` threads; returns the previous counts."""
    previous = []
    for s, g in _libraries():
        previous.append((s, int(g())))
        s(ctypes.c_int(int(n)))
    return previous


@contextmanager
def single_thread(n=1):
    """``n`` BLAS threads inside the block (None: unchanged), the previous counts after."""
    previous = [] if n is None else set_threads(n)
    try:
        yield
    finally:
        for s, n in previous:
            s(ctypes.c_int(n))

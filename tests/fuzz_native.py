"""atheris fuzz target for the native boundary: bytes -> arrays of any dtype/shape/values ->
the validated kernels of overseg.ops (and the file readers). Every input must give a result
or InputError; another exception, a crash or a sanitizer report is a finding.

    python tests/fuzz_native.py -runs=20000          # needs `pip install atheris`
    python tests/fuzz_native.py -atheris_runs=2000   # (tests/test_fuzz.py runs a short one)

Coverage guidance covers the Python validation layer (atheris instruments the imports); the
C++ extension is exercised but not instrumented (that would need a clang
``-fsanitize=fuzzer`` build of ``_core``).
"""

from __future__ import annotations

import os
import sys
import tempfile

import atheris
import numpy as np

with atheris.instrument_imports():
    from overseg import io, ops
    from overseg.errors import InputError

DTYPES = [
    np.bool_,
    np.int8,
    np.uint8,
    np.int32,
    np.int64,
    np.uint64,
    np.float16,
    np.float32,
    np.float64,
]
SUFFIXES = [".las", ".laz", ".ply", ".npy", ".npz", ".csv", ".bin"]
TMP = tempfile.mkdtemp(prefix="overseg-fuzz-")


def _array(fdp: atheris.FuzzedDataProvider) -> np.ndarray:
    dtype = np.dtype(DTYPES[fdp.ConsumeIntInRange(0, len(DTYPES) - 1)])
    ndim = fdp.ConsumeIntInRange(0, 3)
    shape = tuple(fdp.ConsumeIntInRange(0, 64 if axis == 0 else 4) for axis in range(ndim))
    size = int(np.prod(shape)) if shape else 1
    raw = fdp.ConsumeBytes(size * dtype.itemsize).ljust(size * dtype.itemsize, b"\0")
    return np.frombuffer(raw, dtype=dtype).reshape(shape)


def _call(fn, *args, **kwargs) -> None:
    try:
        fn(*args, **kwargs)
    except InputError:
        pass


def test_one_input(data: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(data)
    which = fdp.ConsumeIntInRange(0, 6)
    if which == 6:  # the readers
        path = os.path.join(TMP, "f" + SUFFIXES[fdp.ConsumeIntInRange(0, len(SUFFIXES) - 1)])
        with open(path, "wb") as f:
            f.write(fdp.ConsumeBytes(4096))
        _call(io.read, path)
        return
    x, y = _array(fdp), _array(fdp)
    k = fdp.ConsumeIntInRange(-2, 40)
    size = fdp.ConsumeFloat()
    threads = fdp.ConsumeIntInRange(0, 3)
    if which == 0:
        _call(ops.voxelize, x, size, threads=threads)
    elif which == 1:
        _call(ops.knn, x, k, threads=threads)
    elif which == 2:
        _call(ops.knn_graph, x, k, max(k, 1), threads=threads)
    elif which == 3:
        _call(ops.cluster_superpoints, y, x, n_superpoints=max(k, 1), threads=threads)
    elif which == 4:
        _call(ops.oracle_accuracy, x, y, threads=threads)
    else:
        _call(ops.geometric_features, x, y, threads=threads)


if __name__ == "__main__":
    atheris.Setup(sys.argv, test_one_input)
    atheris.Fuzz()
